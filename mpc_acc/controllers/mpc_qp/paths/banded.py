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
An update that fixes ``a_k``, ``u_k`` and ``a_{k+1}`` together (one equation too
many: a singular system, whose solve violates the active rows themselves) drops
the jerk rows that are redundant (:func:`~mpc_acc.controllers.mpc_qp.kernels.untangle`).

An active bound fixes its variable (every bound row acts on one variable with
coefficient 1): the variable's stationarity row of the system without bound rows
(kl = ku = 4, 7 N + 6 unknowns) is replaced by the bound itself, ``x_i = bound``,
and the bound's multiplier is recovered afterwards from that stationarity row,
``lambda_i = -(P x + E'y)_i``. It is the same linear system as the one with a
multiplier unknown per bound row (kl = ku = 7, 10 N + 6 unknowns, an inactive
bound's row reading "its multiplier is zero") after eliminating those rows, so
the candidate is the same up to rounding, at a fifth of the factorisation's cost
(gbtrf: ~14 against ~40-85 us at N = 50); the parametric maps are built on it
too (:meth:`BandedPath.map_factors`). With numba the candidate loop of the
fixing form runs in one compiled call
(:func:`~mpc_acc.controllers.mpc_qp.kernels.candidates`, the same steps with the
interior point's band LU); ``ipm_compiled = false``: LAPACK and numpy. There a
candidate's LU starts again from the first row in which its system differs from
the last one factorised on the same grid and P (a set differs in the rows of the
variables it fixes or frees; the rows before are the same LU), bit for bit the
whole LU: on us06's interior-point steps, whose candidates all fail, 168 -> 132 us.
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg.lapack import dgbtrf, dgbtrs

from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.banded_layout import BandedLayout, banded_layout, chain_positions
from mpc_acc.controllers.mpc_qp.certificate import (
    DUAL_TOL,
    ROW_TOL,
    active_from_dual,
    feasible,
    row_violations,
    soft_inactive,
    wrong_signs,
)
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind
from mpc_acc.controllers.mpc_qp.parametric import Factors
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["BandedLayout", "BandedPath", "banded_layout"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_FACTORS_KEPT = 4  # gbtrf factorisations kept (the most recent systems)


def _assemble(lay: BandedLayout, Px: FloatArray, a_vals: FloatArray) -> FloatArray:
    """The band storage of a layout's system with P's and A's values (both sides), bound rows left zero."""
    ab = np.zeros(lay.shape)
    abf = ab.ravel()  # a view: ab is contiguous
    fl = lay.flat
    n_p = lay.p_src.size
    abf[fl[:n_p]] = Px[lay.p_src]
    abf[fl[n_p:n_p + lay.n_a]] = a_vals
    abf[fl[n_p + lay.n_a:n_p + 2 * lay.n_a]] = a_vals
    return ab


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
    fixing : bool
        Solve a candidate in the fixing form (an active bound replaces its variable's
        stationarity row); False: the system with a multiplier per bound row.
    compiled : bool
        Run the candidates of the fixing form in one compiled call
        (:func:`~mpc_acc.controllers.mpc_qp.kernels.candidates`) when numba is installed.

    Attributes
    ----------
    hits : int
        Steps answered.
    layouts : tuple of BandedLayout
        The systems without and with the bound rows.
    tried : int
        Candidates solved on the last step.
    cycles : int
        Steps given up because an update returned to a set tried before on that step
        (the updates are deterministic: they would cycle).
    fixing : bool
        Whether candidates are solved in the fixing form.
    compiled : bool
        Whether they are solved in the compiled kernel (the same steps as in numpy).
    left : tuple or None
        When the last step was left because a candidate violated a soft or slack row:
        that candidate's active bounds less the wrong-signed ones and its row
        violations below and above (every row); the soft banded path
        (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded_soft`) continues from there.
        None otherwise.
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.BANDED

    def __init__(self, step: StepData, memory: SolutionMemory, max_updates: int, fixing: bool = True,
                 compiled: bool = True) -> None:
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
        self.left: tuple[BoolArray, BoolArray, FloatArray, FloatArray] | None = None
        self.tried = 0
        self.hits = 0
        self.cycles = 0
        self.fixing = fixing and self._fixing_maps(L)
        self.compiled = bool(compiled and self.fixing and kernels.AVAILABLE)
        self._base_key: tuple[float, FloatArray] | None = None
        self._base_ab: FloatArray = np.zeros(0)
        self._base_f: FloatArray = np.zeros(0)
        self._base_vals: FloatArray = np.zeros(0)
        self._soft_start = self._soft.start
        self._chain = chain_positions(L, self.layouts[1].bound_rows)  # for kernels.untangle
        self._a_col = L.A_col  # for the compiled row checks (kernels._rows)
        # The compiled kernel's LU buffers, the set whose factors they hold and its (grid, P).
        self._k_ab: FloatArray = np.zeros(0)
        self._k_piv = np.empty(self.layouts[0].M, dtype=np.int64)
        self._k_factored = np.zeros(self._nb, dtype=bool)
        self._k_tag: tuple[float, FloatArray] | None = None

    def _fixing_maps(self, L: QpLayout) -> bool:
        """Index maps of the fixing form on the system without bound rows; False if a bound row does not fit it."""
        lay = self.layouts[0]
        M, fl = lay.M, lay.flat
        r_all, c_all = lay.entries(fl)
        n_stat = lay.p_src.size + lay.n_a  # the stationarity rows' entries come first
        pos_of_var = np.full(self._n, -1, dtype=np.intp)
        pos_of_var[lay.variables] = lay.var_pos
        A = L.A
        a_col = L.A_col
        values = L.A_vals[L.A_order]
        br = L.bound_rows
        var = np.full(br.size, -1, dtype=np.intp)
        for j, r in enumerate(br.tolist()):
            ent = np.flatnonzero(A.indices == r)
            if ent.size != 1 or values[ent[0]] != 1.0:
                return False
            var[j] = a_col[ent[0]]
        pos = pos_of_var[var]
        if np.any(pos < 0) or np.unique(pos).size != pos.size:
            return False
        owner_of_pos = np.full(M, -1, dtype=np.intp)
        owner_of_pos[pos] = np.arange(br.size)
        ent = np.flatnonzero(owner_of_pos[r_all[:n_stat]] >= 0)
        self._fx_pos = pos  # each bound's variable's KKT position (its stationarity row)
        # The entries of those rows (stationarity side): their bound, flat position and column.
        self._fx_owner = owner_of_pos[r_all[ent]]
        self._fx_flat = fl[ent]
        self._fx_col = c_all[ent]
        self._fx_diag = (lay.kl + lay.ku) * M + pos
        # The same positions in the compiled kernel's column-major band storage.
        self._fx_flat_f = lay.col_major(self._fx_flat)
        self._fx_diag_f = lay.col_major(self._fx_diag)
        return True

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
        a_vals = Ax[lay.a_src]
        ab = _assemble(lay, Px, a_vals)
        if act is not None:
            on = np.zeros(self._m, dtype=bool)
            on[lay.bound_rows] = act
            a_vals = a_vals.copy()
            a_vals[lay.a_bound] *= on[lay.a_bound_row]
            abf = ab.ravel()  # a view: ab is contiguous
            n_p = lay.p_src.size
            abf[lay.flat[n_p + lay.n_a:n_p + 2 * lay.n_a]] = a_vals
            # An inactive bound's row reads "its multiplier = 0" (unit diagonal, zero rhs).
            abf[lay.flat[n_p + 2 * lay.n_a:]] = ~act
        return self._factorise(lay, key, Px, tag, ab)

    def _factorise(self, lay: BandedLayout, key: float, Px: FloatArray, tag: bytes,
                   ab: FloatArray) -> tuple[FloatArray, npt.NDArray[np.int32]] | None:
        """The LU factors (gbtrf) of ``ab`` (overwritten), cached under (grid, P, tag); None if singular."""
        lu, piv, info = dgbtrf(ab, lay.kl, lay.ku, overwrite_ab=1)
        if info != 0:
            return None
        cache = self._factors
        if len(cache) >= _FACTORS_KEPT:
            cache.pop(0)
        cache.append((key, Px, tag, lu, piv))
        return lu, piv

    def fixing_base(self, key: float, Ax: FloatArray, Px: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The system without bound rows of a grid and P, unfactorised, and the bounds' stationarity entries."""
        bk = self._base_key
        if bk is None or bk[0] != key or bk[1] is not Px:
            lay = self.layouts[0]
            ab = _assemble(lay, Px, Ax[lay.a_src])
            self._base_ab = ab
            self._base_f = np.ascontiguousarray(ab.T).ravel()  # column-major, for the compiled kernel
            self._base_vals = ab.ravel()[self._fx_flat].copy()
            self._base_key = (key, Px)
        return self._base_ab, self._base_vals

    def factor_fixing(self, key: float, Ax: FloatArray, Px: FloatArray,
                      act: BoolArray) -> tuple[FloatArray, npt.NDArray[np.int32]] | None:
        """LU factors (gbtrf) of the fixing form of an active set, cached by (grid, P, set)."""
        tag = b"F" + act.tobytes()
        for entry in reversed(self._factors):
            if entry[0] == key and entry[1] is Px and entry[2] == tag:
                return entry[3], entry[4]
        ab = self.fixing_base(key, Ax, Px)[0].copy()
        abf = ab.ravel()
        abf[self._fx_flat[act[self._fx_owner]]] = 0.0  # the fixed variables' stationarity rows ...
        abf[self._fx_diag[act]] = 1.0  # ... read x_i = bound
        return self._factorise(self.layouts[0], key, Px, tag, ab)

    def map_factors(self, key: float, Ax: FloatArray, Px: FloatArray, act: BoolArray) -> Factors | None:
        """The factorised system of an active set for a parametric map (the form the candidates use).

        None if it is singular.
        """
        br = self.layouts[1].bound_rows
        if self.fixing and act.any():
            fac = self.factor_fixing(key, Ax, Px, act)
            if fac is None:
                return None
            lay = self.layouts[0]
            stat = self.fixing_base(key, Ax, Px)[1]
            on = act[self._fx_owner]
            # lambda = -(P x + E'y) over each active bound's stationarity row; zero when inactive.
            S = sp.csr_matrix((-stat[on], (self._fx_owner[on], self._fx_col[on])), shape=(br.size, lay.M))
            return Factors(lay, fac[0], fac[1], br, self._fx_pos, lambda sol: np.asarray(S @ sol, dtype=float))
        bounds = bool(act.any())
        lay = self.layouts[1] if bounds else self.layouts[0]
        fac = self.factor(lay, key, Ax, Px, act if bounds else None)
        if fac is None:
            return None
        pos = lay.bound_pos if bounds else np.zeros(br.size, dtype=np.intp)
        return Factors(lay, fac[0], fac[1], br, pos,
                       lambda sol: sol[pos] if bounds else np.zeros((br.size, sol.shape[1])))

    def _kernel(self, step: StepData, lower: BoolArray, upper: BoolArray) -> tuple[int, int, tuple[FloatArray, ...],
                                                                                  BoolArray]:
        """Run the compiled candidate loop from ``(lower, upper)`` (updated in place).

        Returns ``(code, tried, (x, lam, sol, below, above), wrong)``; see
        :func:`~mpc_acc.controllers.mpc_qp.kernels.candidates`.
        """
        lay = self.layouts[0]
        key, Px = step.T_h, step.Px
        self.fixing_base(key, step.Ax, Px)
        A = step.A
        nb = self._nb
        x, lam, sol = np.empty(self._n), np.empty(nb), np.empty(lay.M)
        below, above, wrong = np.empty(self._m), np.empty(self._m), np.empty(nb, dtype=bool)
        if self._k_ab.size != self._base_f.size:
            self._k_ab = np.empty(self._base_f.size)
        # The factors in the buffers (of the set in _k_factored) serve the first candidate when they
        # are of the same grid and P: its LU starts from the first row its set changes.
        tag = self._k_tag
        reuse = tag is not None and tag[0] == key and tag[1] is Px
        code, tried, valid = kernels.candidates(
            lay.M, lay.kl, lay.ku, lay.shape[0], self._base_f, self._fx_flat_f, self._fx_owner, self._fx_col,
            self._base_vals, self._fx_diag_f, self._fx_pos, lay.eq_pos, lay.eq_rows, lay.var_pos, lay.variables,
            self._a_col, A.indices, A.data, self.layouts[1].bound_rows, self._soft_start, step.lbd, step.ubd,
            lower, upper, 1 + self._max_updates, ROW_TOL, DUAL_TOL, x, lam, sol, below, above, wrong,
            self._k_ab, self._k_piv, reuse, self._k_factored, *self._chain)
        self._k_tag = (key, Px) if valid else None
        return code, tried, (x, lam, sol, below, above), wrong

    def warm_up(self, step: StepData) -> None:
        """Compile, or load from numba's cache, the candidate kernel on a step's QP (nothing is recorded).

        The controller calls it when it is built, so that no step of the loop pays for it.
        """
        if self.compiled:
            nb = self._nb
            self._kernel(step, np.zeros(nb, dtype=bool), np.zeros(nb, dtype=bool))

    def _compiled(self, step: StepData, lower: BoolArray, upper: BoolArray, t0: float) -> Solution | None:
        """The candidate loop of :meth:`try_solve` in one compiled call (the fixing form)."""
        code, tried, (x, lam, sol, below, above), wrong = self._kernel(step, lower, upper)
        self.tried = tried
        if code == 0:
            lay = self.layouts[0]
            y = np.zeros(self._m)
            y[lay.rows] = sol[lay.row_pos]
            y[self.layouts[1].bound_rows] = lam
            return self._accept(step, x, y, lower, upper, t0)
        if code == 3:
            self.cycles += 1
        if code == 1:
            self.left = (lower & ~wrong, upper & ~wrong, below, above)
        self._memory.active = None
        return None

    def _accept(self, step: StepData, x: FloatArray, y: FloatArray, lower: BoolArray, upper: BoolArray,
                t0: float) -> Solution:
        """Record an accepted candidate (deviation primal ``x``, dual ``y`` without the slack rows)."""
        # Slack bounds: active at zero with multiplier -slack_lin (stationarity in
        # the slacks with zero multipliers on the time-gap and set-speed rows).
        y[self._slack_rows] = -step.q[self._slack_vars]
        self.hits += 1
        z = x + step.z_ref
        mem = self._memory
        mem.record(z, y, step.t0, step.uniform)
        mem.active = (lower, upper)
        mem.stable = (step.T_h, step.Px)
        return Solution(SolveStatus.BANDED, True, z, None, None, 0, time.perf_counter() - t0)

    def try_solve(self, step: StepData) -> Solution | None:
        """The step's optimum from the banded system of its active set, or None.

        Works in deviation coordinates (``step.lbd, step.ubd``); records primal, dual and
        active set in the memory when it answers, and forgets the active set when not.
        """
        t0 = time.perf_counter()
        key, Ax, Px, lb, ub = step.T_h, step.Ax, step.Px, step.lbd, step.ubd
        mem = self._memory
        nb = self._nb
        self.left = None
        self.tried = 0
        if mem.soft_active is not None:
            return None  # the soft banded path found the last solution: it continues from its set
        if mem.left_to_ipm(step):
            return None  # its prepared QP: no exact solve found, the interior point answered it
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
        if self.compiled:
            return self._compiled(step, lower.copy(), upper.copy(), t0)
        tol = ROW_TOL
        matvec = step.matvec_A
        visited: set[bytes] = set()
        for tried in range(1, 2 + self._max_updates):
            self.tried = tried
            visited.add(lower.tobytes() + upper.tobytes())
            act = lower | upper
            bounds = bool(act.any())
            fixing = bounds and self.fixing
            lay = self.layouts[1] if bounds and not fixing else self.layouts[0]
            if fixing:
                fac = self.factor_fixing(key, Ax, Px, act)
            else:
                fac = self.factor(lay, key, Ax, Px, act if bounds else None)
            if fac is None:
                break
            rhs = np.zeros(lay.M)
            rhs[lay.eq_pos] = lb[lay.eq_rows]  # the variables' rhs -q is zero: q lives on the slacks
            br = self.layouts[1].bound_rows
            if fixing:
                rhs[self._fx_pos[act]] = np.where(upper, ub[br], lb[br])[act]
            elif bounds:
                rhs[lay.bound_pos] = np.where(upper, ub[br], np.where(lower, lb[br], 0.0))
            sol, info = dgbtrs(fac[0], lay.kl, lay.ku, rhs[:, None], fac[1], overwrite_b=1)
            sol = sol[:, 0]
            if info != 0 or not math.isfinite(float(sol.sum())):
                break
            x = np.zeros(self._n)
            x[lay.variables] = sol[lay.var_pos]
            below, above = row_violations(matvec(x), lb, ub)
            ok = feasible(below, above, tol)
            if fixing:
                # An active bound's multiplier from its variable's stationarity row: P x + E'y + lambda = 0.
                stat = self.fixing_base(key, Ax, Px)[1]
                lam = np.asarray(-np.bincount(self._fx_owner, weights=stat * sol[self._fx_col], minlength=nb),
                                 dtype=np.float64)
                lam[~act] = 0.0
            else:
                lam = np.asarray(sol[lay.bound_pos], dtype=np.float64) if bounds else np.zeros(nb)
            wrong = wrong_signs(lam, lower, upper) if bounds else np.zeros(nb, dtype=bool)
            if ok and not wrong.any():
                y = np.zeros(self._m)
                y[lay.rows] = sol[lay.row_pos]
                if fixing:
                    y[br] = lam
                return self._accept(step, x, y, lower, upper, t0)
            soft = self._soft_on
            if max(float(below[soft].max()), float(above[soft].max())) > tol:
                self.left = (lower & ~wrong, upper & ~wrong, below, above)
                break
            new_lower, new_upper = kernels.updated_set(lower, upper, wrong, br, below, above, tol, *self._chain)
            new = new_lower.tobytes() + new_upper.tobytes()
            if new in visited:  # no change, or back to a set tried before (a cycle)
                if new != lower.tobytes() + upper.tobytes():
                    self.cycles += 1
                break
            lower, upper = new_lower, new_upper
        mem.active = None
        return None
