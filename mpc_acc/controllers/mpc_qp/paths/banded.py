"""The banded exact solve: the KKT system of a guessed active set, ordered stage by stage.

The guess is the active set of the bound rows (acceleration, speed, jerk) of the
last solution; every other inequality is taken as inactive and the slacks as
zero. Ordered stage by stage the KKT system is banded (:func:`banded_layout`):
LAPACK's gbtrf factorises it in time linear in N, and the factors are kept while
the grid, P and the active set stay the same, so a step of steady following
costs two banded triangular solves. A candidate is accepted only if it satisfies
every row of the QP and the active bounds' multipliers have the optimal sign
(:mod:`~mpc_acc.controllers.mpc_qp.certificate`); with the slack bounds'
multipliers ``-slack_lin <= 0`` and zero ones elsewhere it then satisfies the KKT
conditions of the convex QP, i.e. it is its solution. Otherwise up to
``banded_iter`` primal-dual active-set updates follow (violated bounds enter,
wrong-signed ones leave); a violated soft row leaves the step to the other paths.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dgbtrf, dgbtrs

from mpc_acc.controllers.mpc_qp.certificate import (
    ROW_TOL,
    active_from_dual,
    feasible,
    row_violations,
    soft_inactive,
    wrong_signs,
)
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["BandedLayout", "BandedPath", "banded_layout"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_FACTORS_KEPT = 4  # gbtrf factorisations kept (the most recent systems)


@dataclass(frozen=True)
class BandedLayout:
    """Index maps of a stage-ordered banded KKT system (see :func:`banded_layout`).

    ``flat`` are the positions in the flattened dgbsv array of the entries taken, in
    this order, from ``Px[p_src]``, ``Ax[a_src]`` (stationarity side), ``Ax[a_src]``
    (constraint side, entries ``a_bound`` of the rows ``a_bound_row`` masked by the
    active set) and the unit diagonals of the inactive ``bound_rows``.
    """

    M: int
    kl: int
    ku: int
    shape: tuple[int, int]
    flat: IntArray
    p_src: IntArray
    a_src: IntArray
    n_a: int
    a_bound: IntArray
    a_bound_row: IntArray
    bound_rows: IntArray
    bound_pos: IntArray
    variables: IntArray
    var_pos: IntArray
    rows: IntArray
    row_pos: IntArray
    eq_rows: IntArray
    eq_pos: IntArray


def banded_layout(layout: QpLayout, bounds: bool) -> BandedLayout:
    """Layout of the banded KKT system, with or without the bound rows.

    Unknowns, stage by stage: the multipliers of the three rows that define ``x_k``
    (initial state for ``k = 0``, else the dynamics of stage ``k - 1``), ``x_k``, (the
    multipliers of the bound rows on ``x_k``,) ``u_k`` (and the multipliers of the
    bound rows on ``u_k``). In this order every row couples only neighbouring stages,
    so the matrix is banded: kl = ku = 4 (7 with the bound rows) at any N. The slacks
    are fixed at zero and not part of it. The values come straight from the CSC data
    of P and A given to OSQP, so it is the same QP by construction. The bound rows are
    the layout's ``bound`` blocks, placed by their ``attach``.
    """
    L = layout
    N, n, m, r_dyn = L.N, L.n, L.m, L.r_dyn
    on_state = [b for b in L.bound_blocks if b.attach == "state"]
    on_input = [b for b in L.bound_blocks if b.attach == "input"]
    seq: list[tuple[bool, int]] = []  # (is a row, index)
    for k in range(N + 1):
        first = 0 if k == 0 else r_dyn + 3 * (k - 1)
        seq += [(True, r) for r in range(first, first + 3)]
        seq += [(False, 3 * k + i) for i in range(3)]
        if k > 0 and bounds:
            seq += [(True, b.start + k - 1) for b in on_state]
        if k < N:
            seq += [(False, L.iu + k)]
            if bounds:
                seq += [(True, b.start + k) for b in on_input]
    M = len(seq)
    pos_var = np.full(n, -1, dtype=np.intp)
    pos_row = np.full(m, -1, dtype=np.intp)
    for p, (is_row, i) in enumerate(seq):
        (pos_row if is_row else pos_var)[i] = p
    bound_rows = L.bound_rows if bounds else np.zeros(0, dtype=np.intp)
    # (KKT row, KKT column) of every entry and where its value comes from.
    P, A = L.P, L.A
    p_col = np.repeat(np.arange(n), np.diff(P.indptr))
    p_row = P.indices
    p_src = np.flatnonzero((pos_var[p_row] >= 0) & (pos_var[p_col] >= 0))
    off = p_src[p_row[p_src] != p_col[p_src]]
    a_col = np.repeat(np.arange(n), np.diff(A.indptr))
    a_row = A.indices
    a_src = np.flatnonzero(pos_row[a_row] >= 0)
    if np.any(pos_var[a_col[a_src]] < 0):  # pragma: no cover - structural invariant
        raise AssertionError("banded KKT: a constraint row of the system involves a slack")
    bpos = pos_row[bound_rows]
    r_all = np.concatenate([pos_var[p_row[p_src]], pos_var[p_col[off]],
                            pos_var[a_col[a_src]], pos_row[a_row[a_src]], bpos])
    c_all = np.concatenate([pos_var[p_col[p_src]], pos_var[p_row[off]],
                            pos_row[a_row[a_src]], pos_var[a_col[a_src]], bpos])
    kl = int(np.max(r_all - c_all))
    ku = int(np.max(c_all - r_all))
    # The bound rows' constraint-side entries, switched off while a bound is inactive.
    is_bound = np.zeros(m, dtype=bool)
    is_bound[bound_rows] = True
    a_bound = np.flatnonzero(is_bound[a_row[a_src]])
    rows = np.flatnonzero(pos_row >= 0)
    eq_rows = np.setdiff1d(rows, bound_rows)
    variables = np.flatnonzero(pos_var >= 0)
    return BandedLayout(
        M=M, kl=kl, ku=ku, shape=(2 * kl + ku + 1, M),
        # dgbsv storage: K[i, j] at ab[kl + ku + i - j, j] of a (2 kl + ku + 1, M) array.
        flat=(kl + ku + r_all - c_all) * M + c_all,
        p_src=np.concatenate([p_src, off]), a_src=a_src, n_a=a_src.size,
        a_bound=a_bound, a_bound_row=a_row[a_src][a_bound], bound_rows=bound_rows, bound_pos=bpos,
        variables=variables, var_pos=pos_var[variables], rows=rows, row_pos=pos_row[rows],
        eq_rows=eq_rows, eq_pos=pos_row[eq_rows],
    )


class BandedPath:
    """The banded exact solve of the guessed active set (``options.banded``).

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (the active-set guess; this path records its answers there).
    max_updates : int
        Primal-dual active-set updates after a rejected candidate (``banded_iter``).

    Attributes
    ----------
    hits : int
        Steps answered.
    layouts : tuple of BandedLayout
        The systems without and with the bound rows.
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.BANDED

    def __init__(self, step: StepData, memory: SolutionMemory, max_updates: int) -> None:
        L = step.layout
        self._memory = memory
        self._max_updates = max_updates
        self.layouts = (banded_layout(L, False), banded_layout(L, True))
        self._n, self._m, self._nb = L.n, L.m, L.bound_rows.size
        self._soft = L.kind_rows(RowKind.SOFT)
        self._soft_on = slice(self._soft.start, L.m)  # soft and slack rows: a violation ends the path
        self._slack_rows, self._slack_vars = slice(L.r_slack, L.m), slice(L.isg, L.n)
        # gbtrf factors of the banded KKT systems last used: (grid key, Px, active set, LU, pivots).
        self._factors: list[tuple[float, FloatArray, bytes, FloatArray, npt.NDArray[np.int32]]] = []
        self.hits = 0

    def representable(self, y: FloatArray) -> bool:
        """Whether the active set of dual ``y`` has no soft row (this path's systems can hold it)."""
        return soft_inactive(y[self._soft])

    def factor(self, lay: BandedLayout, key: float, Ax: FloatArray, Px: FloatArray,
               act: BoolArray | None) -> tuple[FloatArray, npt.NDArray[np.int32]] | None:
        """LU factors (LAPACK gbtrf) of the banded KKT system of an active set, cached by (grid, P, set)."""
        tag = act.tobytes() if act is not None else b""
        cache = self._factors
        for entry in reversed(cache):  # the most recent first
            if entry[0] == key and entry[1] is Px and entry[2] == tag:
                return entry[3], entry[4]
        ab = np.zeros(lay.shape)
        abf = ab.ravel()  # a view: ab is contiguous
        fl = lay.flat
        n_p = lay.p_src.size
        abf[fl[:n_p]] = Px[lay.p_src]
        a_vals = Ax[lay.a_src]
        abf[fl[n_p:n_p + lay.n_a]] = a_vals
        if act is not None:
            on = np.zeros(self._m, dtype=bool)
            on[lay.bound_rows] = act
            a_vals = a_vals.copy()
            a_vals[lay.a_bound] *= on[lay.a_bound_row]
            # An inactive bound's row reads "its multiplier = 0" (unit diagonal, zero rhs).
            abf[fl[n_p + 2 * lay.n_a:]] = ~act
        abf[fl[n_p + lay.n_a:n_p + 2 * lay.n_a]] = a_vals
        lu, piv, info = dgbtrf(ab, lay.kl, lay.ku, overwrite_ab=1)
        if info != 0:
            return None
        if len(cache) >= _FACTORS_KEPT:
            cache.pop(0)
        cache.append((key, Px, tag, lu, piv))
        return lu, piv

    def try_solve(self, step: StepData) -> Solution | None:
        """The step's optimum from the banded system of its active set, or None.

        Works in deviation coordinates (``step.lbd, step.ubd``); records primal, dual and
        active set in the memory when it answers, and forgets the active set when not.
        """
        t0 = time.perf_counter()
        key, Ax, Px, lb, ub = step.T_h, step.Ax, step.Px, step.lbd, step.ubd
        mem = self._memory
        nb = self._nb
        if mem.active is not None:  # the last solution came from here: its active set
            lower, upper = mem.active
        else:
            yp = mem.dual
            if yp is None:
                lower = upper = np.zeros(nb, dtype=bool)
            else:
                # An active soft row (the time-gap or set-speed rows) is outside this system.
                if not self.representable(yp):
                    mem.active = None
                    return None
                lower, upper = active_from_dual(yp[self.layouts[1].bound_rows])
        tol = ROW_TOL
        matvec = step.matvec_A
        for _ in range(1 + self._max_updates):
            act = lower | upper
            bounds = bool(act.any())
            lay = self.layouts[1] if bounds else self.layouts[0]
            fac = self.factor(lay, key, Ax, Px, act if bounds else None)
            if fac is None:
                break
            rhs = np.zeros(lay.M)
            rhs[lay.eq_pos] = lb[lay.eq_rows]  # the variables' rhs -q is zero: q lives on the slacks
            if bounds:
                br = lay.bound_rows
                rhs[lay.bound_pos] = np.where(upper, ub[br], np.where(lower, lb[br], 0.0))
            sol, info = dgbtrs(fac[0], lay.kl, lay.ku, rhs[:, None], fac[1], overwrite_b=1)
            sol = sol[:, 0]
            if info != 0 or not math.isfinite(float(sol.sum())):
                break
            x = np.zeros(self._n)
            x[lay.variables] = sol[lay.var_pos]
            below, above = row_violations(matvec(x), lb, ub)
            ok = feasible(below, above, tol)
            wrong = wrong_signs(sol[lay.bound_pos], lower, upper) if bounds else np.zeros(nb, dtype=bool)
            if ok and not wrong.any():
                y = np.zeros(self._m)
                y[lay.rows] = sol[lay.row_pos]
                # Slack bounds: active at zero with multiplier -slack_lin (stationarity in
                # the slacks with zero multipliers on the time-gap and set-speed rows).
                y[self._slack_rows] = -step.q[self._slack_vars]
                self.hits += 1
                z = x + step.z_ref
                mem.record(z, y, step.t0, step.uniform)
                mem.active = (lower, upper)
                mem.stable = (key, Px)
                return Solution(SolveStatus.BANDED, True, z, None, None, 0, time.perf_counter() - t0)
            soft = self._soft_on
            if max(float(below[soft].max()), float(above[soft].max())) > tol:
                break
            br = self.layouts[1].bound_rows
            new_lower = (lower & ~wrong) | (below[br] > tol)
            new_upper = (upper & ~wrong) | (above[br] > tol)
            if np.array_equal(new_lower, lower) and np.array_equal(new_upper, upper):
                break
            lower, upper = new_lower, new_upper
        mem.active = None
        return None
