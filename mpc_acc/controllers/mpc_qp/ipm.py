r"""A primal-dual interior-point method on mpc-qp's stage-ordered banded KKT system.

The QP (deviation coordinates, :class:`~mpc_acc.controllers.mpc_qp.data.StepData`)::

    min  1/2 x'Px + q'x   s.t.   E x = b  (initial state, dynamics),   l <= C x <= u  (every other row)

Each finite bound is a one-sided constraint ``S_j x - h_j = t_j >= 0`` (``S_j =
+C_r`` for a lower bound, ``-C_r`` for an upper one) with multiplier ``z_j >= 0``.
Every inequality row acts on the variables of one stage (a bound; the time-gap
row on ``gap_k, v_k, s_k``; the set-speed row on ``v_k, sigma_k``; a slack), so
the barrier term ``S' (z / t) S`` of the Newton system only adds to its stage's
block of the Hessian. Ordered stage by stage, ``[multipliers of the three rows
that define x_k, gap_k, v_k, a_k, s_k, sigma_k, u_k]``, the Newton (KKT) system
``[[P + S'WS, E'], [E, 0]]`` is banded with kl = ku = 6 at any N: LAPACK's gbtrf
factorises it in time linear in N (9N + 6 unknowns) and gbtrs solves it.

The method is Mehrotra's predictor-corrector (one factorisation and two solves
per iteration) from an infeasible start: the equality and inequality residuals
shrink with the step length and vanish at the first full step. It stops when the
stationarity, row and complementarity residuals are all below :data:`EPS_RES`
and the mean complementarity below :data:`EPS_MU`; or after ``max_iter``
iterations; or before an iteration that would end past the deadline. Every
iteration does the same work on arrays of fixed size, so its cost is nearly
constant (:meth:`BandedIpm.calibrate` measures it) and the iteration cap bounds
a solve's time.

The dual is returned in OSQP's convention (``P x + q + A'y = 0``, ``y < 0`` at
a lower bound, ``y > 0`` at an upper one), so that the warm start and the
active-set guess of the other paths read it as they read OSQP's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg.lapack import dgbtrf, dgbtrs

from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.banded_layout import kkt_positions
from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind

try:  # scipy's compiled kernel, without scipy.sparse's ~5 us of dispatch per product
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - a scipy without the private module
    _csr_matvec = None

__all__ = ["EPS_MU", "EPS_RES", "POLISH_MU", "BandedIpm", "IpmResult", "Polish"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
Polish = Callable[[FloatArray, FloatArray], "tuple[FloatArray, FloatArray] | None"]
"""``polish(x, y) -> (x, y) or None``: the exact solve of the active set a dual holds."""

EPS_RES = 1e-9
"""Residual tolerance: the rows [m, m/s, m/s^2, m/s^3] and the stationarity (relative to one plus
its largest term)."""

EPS_MU = 1e-11
"""Tolerance of the mean complementarity ``t'z / (number of one-sided constraints)``."""

INF_BOUND = 1e20
"""A bound at or beyond this is no bound (OSQP's infinity is 1e30)."""

STEP_TO_BOUNDARY = 0.995
"""Fraction of the step to the boundary of the positive orthant that the corrector takes."""

COLD_FLOOR = 1.0
"""Least slack and multiplier of a cold start."""

POLISH_MU = (1e-5, 1e-8)
"""Mean complementarities at which the active set is handed to the exact polish (when given;
mpc-qp's option ``ipm_polish``, off by default: the attempts cost more time than they save).
Measured in closed loop (interior-point iterations, median / p90 / max, without -> with): leader_brake
7 / 14 / 19 -> 4 / 10 / 16 (all 16 answers polished), us06 at dt = 0.05 11 / 13 / 24 -> 9 / 13 / 21
(181 of 298 polished), leader_brake at decel 8 8 / 12 / 18 -> 8 / 10 / 19 (14 of 39); other
thresholds (1e-3 and 1e-6, 1e-6, 1e-8) within one iteration of these."""

STALL_MU = 1e-3
"""Mean complementarity above which a solve counts as stalled after ``stall`` iterations (a
converging one is below 1e-7 after 20; the stalled warm start of a stress case was at 1e-2)."""

WARM_CENTRE = True
"""Whether mpc-qp's interior point centres its warm starts (option ``ipm_warm_centre``; see
:meth:`BandedIpm.solve`'s ``centre``). Floored alone, a warm start's complementarity products
spread over orders of magnitude (an active row's slack floored to 1 beside its multiplier of
1e2-1e3, an inactive row's slack of tens of metres beside its multiplier floored to 1), and
after a change of active set the method first moves away: its mean complementarity rose
from ~6 to ~40 over 10-12 iterations on the stalled solves. Measured on the 458 warm solves
of us06 (dt 0.1 and 0.05), wltc_3b at dt 0.05, udds and leader_brake at 5, 8 and 10 m/s^2
(each QP solved with no stall rule and a cap of 200): floored alone 11.9 iterations on
average, p99 21, 2 that never converge; centred 12.5, p99 18, max 24, none (cold: 12.5, p99
25, max 28). The worst warm start is what bounds a step: a stalled one costs the 20
iterations of :data:`~mpc_acc.controllers.mpc_qp.paths.ipm.WARM_ITER` before the cold start's
~24."""

WARM_FLOOR = 1.0
"""Least slack and multiplier of a warm start. A point near the boundary stalls the method:
measured on 1,043 QPs that OSQP answered on leader_brake (decel 3, 5, 8), cut_in and us06, the
iterations were (median / p99 / max) 7 / 30 / 99+ with 1e-2, 8 / 20 / 47 with 0.1, 9 / 16 / 24
with 1.0 and 11 / 24 / 30 cold."""


@dataclass(frozen=True)
class IpmResult:
    """What :meth:`BandedIpm.solve` returns.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Primal (deviation coordinates); the last iterate when not converged.
    y : ndarray, shape (m,)
        Dual in OSQP's convention.
    iterations : int
        Iterations run (one factorisation each).
    converged : bool
        Whether every tolerance was met (and the iterate is finite).
    reason : str
        ``"converged"``, ``"polished"``, ``"iteration cap"``, ``"stalled"``, ``"deadline"`` or
        ``"numerical"``.
    residual : float
        The largest scaled residual of the last iterate.
    """

    x: FloatArray
    y: FloatArray
    iterations: int
    converged: bool
    reason: str
    residual: float


class _Csr:
    """CSR arrays of a constant-structure matrix and its product kernel.

    ``rows`` holds the row of each entry (in CSR order): the compiled kernels' product
    (``kernels._coo_mul``) reads the entries with it, not with ``indptr``.
    """

    __slots__ = ("data", "indices", "indptr", "rows", "shape")

    def __init__(self, mat: sp.csr_matrix) -> None:
        mat = sp.csr_matrix(mat)
        mat.sort_indices()
        self.indptr, self.indices = mat.indptr, mat.indices
        self.rows = np.repeat(np.arange(mat.shape[0], dtype=mat.indices.dtype), np.diff(mat.indptr))
        self.data = np.asarray(mat.data, dtype=float)
        self.shape = mat.shape

    def mul(self, v: FloatArray, data: FloatArray | None = None) -> FloatArray:
        """``M @ v`` (with other values ``data`` on the same structure, if given)."""
        out = np.zeros(self.shape[0])
        d = self.data if data is None else data
        if _csr_matvec is None:  # pragma: no cover
            return np.asarray(sp.csr_matrix((d, self.indices, self.indptr), shape=self.shape) @ v, dtype=float)
        _csr_matvec(self.shape[0], self.shape[1], self.indptr, self.indices, d, v, out)
        return out


class _Sides:
    """The one-sided constraints of one pattern of finite bounds (built once per pattern).

    ``S`` (rows ``+-C_r``), ``S'``, the map ``G`` from the barrier weights ``z/t`` to
    the Hessian entries ``S' W S`` (in :attr:`BandedIpm.pairs` order), and the rows
    and signs of the sides.
    """

    __slots__ = ("G", "S", "St", "count", "lower", "row", "sign", "upper")

    def __init__(self, C: sp.csr_matrix, ineq: IntArray, fin_l: BoolArray, fin_u: BoolArray,
                 pair_index: dict[tuple[int, int], int]) -> None:
        self.lower = ineq[fin_l]
        self.upper = ineq[fin_u]
        self.row = np.concatenate([self.lower, self.upper])
        self.sign = np.concatenate([np.ones(self.lower.size), -np.ones(self.upper.size)])
        self.count = self.row.size
        S = sp.diags(self.sign) @ C[self.row]
        S = sp.csr_matrix(S)
        self.S = _Csr(S)
        self.St = _Csr(S.T.tocsr())
        g_r: list[int] = []
        g_c: list[int] = []
        g_v: list[float] = []
        for j in range(self.count):
            cols = S.indices[S.indptr[j]:S.indptr[j + 1]].tolist()
            vals = S.data[S.indptr[j]:S.indptr[j + 1]].tolist()
            for ci, vi in zip(cols, vals, strict=True):
                for cj, vj in zip(cols, vals, strict=True):
                    g_r.append(pair_index[(ci, cj)])
                    g_c.append(j)
                    g_v.append(vi * vj)
        self.G = _Csr(sp.csr_matrix((g_v, (g_r, g_c)), shape=(len(pair_index), self.count)))


class _RiccatiMaps:
    """Where the Newton system sits in the stage form of the compiled Riccati factorisation.

    The Hessian's entries go to per-stage blocks: ``Hx[k]`` (5 x 5, over ``gap_k,
    v_k, a_k, s_k, sigma_k``; stage 0 has no slacks, their diagonal a constant 1)
    and ``Hu[k]`` (the jerk ``u_k``); the equality rows give ``x_0 = b_0`` and
    ``x_{k+1} + F_k x_k + G_k u_k = b_k``. :attr:`ok` is False when the layout does
    not have that structure (a Hessian entry across stages or between the two
    slacks, an equality row on other variables, or a coefficient of ``x_{k+1}``
    other than 1); the band LU then factorises the system.
    """

    __slots__ = ("F_src", "G_src", "N", "hs0", "ok", "one_src", "slot", "vu", "vx")

    def __init__(self, L: QpLayout, pairs: list[tuple[int, int]], E: _Csr, E_src: IntArray) -> None:
        N = L.N
        self.N = N

        def loc(i: int) -> tuple[bool, int, int]:
            """(is a stage variable, stage, local index 0-4) or (False, k, 0) for the jerk u_k."""
            if i < L.nx:
                return True, i // 3, i % 3
            if i < L.isg:
                return False, i - L.iu, 0
            if i < L.isv:
                return True, i - L.isg + 1, 3
            return True, i - L.isv + 1, 4

        ok = True
        slot = np.zeros(len(pairs), dtype=np.intp)
        for e, (i, j) in enumerate(pairs):
            (xi, ki, li), (xj, kj, lj) = loc(i), loc(j)
            if xi and xj and ki == kj and {li, lj} != {3, 4}:
                slot[e] = 25 * ki + 5 * li + lj
            elif not xi and not xj and ki == kj:
                slot[e] = 25 * (N + 1) + ki
            else:
                ok = False
        self.hs0 = np.zeros(25 * (N + 1) + N)
        self.hs0[[18, 24]] = 1.0  # stage 0's absent slacks: a unit diagonal, never coupled
        self.vx = np.full((N + 1, 5), -1, dtype=np.intp)
        for k in range(N + 1):
            self.vx[k, :3] = 3 * k + np.arange(3)
            if k > 0:
                self.vx[k, 3:] = (L.isg + k - 1, L.isv + k - 1)
        self.vu = L.iu + np.arange(N, dtype=np.intp)
        self.F_src = np.full((N, 3, 3), -1, dtype=np.intp)
        self.G_src = np.full((N, 3), -1, dtype=np.intp)
        one: list[int] = []
        ok = ok and E.shape[0] == 3 + 3 * N
        for r in range(E.shape[0]):
            for e in range(E.indptr[r], E.indptr[r + 1]):
                is_x, k, li = loc(int(E.indices[e]))
                src = int(E_src[e])
                kd, c = divmod(r - 3, 3)
                if r < 3:
                    ok = ok and is_x and k == 0 and li == r
                    one.append(src)
                elif is_x and k == kd + 1 and li == c:
                    one.append(src)
                elif is_x and k == kd and li < 3:
                    self.F_src[kd, c, li] = src
                elif not is_x and k == kd:
                    self.G_src[kd, c] = src
                else:
                    ok = False
        self.one_src = np.asarray(one, dtype=np.intp)
        self.slot = slot
        self.ok = ok


class BandedIpm:
    """Mehrotra's predictor-corrector on the banded KKT system of one :class:`QpLayout`.

    Built once (the KKT ordering, the Hessian's pattern and their index maps);
    the matrices' values come from the step's CSC data of P and A, so it solves
    the very QP the other paths and OSQP solve.

    Parameters
    ----------
    layout : QpLayout
        The QP's structure.
    compiled : bool
        Run the iterations in the compiled kernel (:mod:`~mpc_acc.controllers.mpc_qp.kernels`)
        when numba is installed and no polish is asked for; False: always in numpy.
    riccati : bool
        In the compiled kernel, factorise the Newton system by a Riccati recursion over
        the stages (:class:`_RiccatiMaps`) instead of the band LU; False: the band LU.

    Attributes
    ----------
    compiled : bool
        Whether solves without a polish run in the compiled kernel.
    riccati : bool
        Whether the compiled kernel factorises by the Riccati recursion (the layout has the
        stage structure it needs).
    riccati_fallbacks : int
        Solves the Riccati recursion ended as "numerical" and the band LU took over.
    iter_cost_band_s : float
        Measured cost of one band-LU iteration [s] (:meth:`calibrate`): the cap of a
        solve handed from the recursion to the band LU.
    M, kl, ku : int
        Order and bandwidths of the KKT system.
    pairs : list of tuple
        The Hessian's entries ``(i, j)`` (variables), both triangles.
    iter_cost_s : float
        Measured cost of one iteration [s] (:meth:`calibrate`; 0 before: no deadline
        check ahead of an iteration).
    """

    def __init__(self, layout: QpLayout, compiled: bool = True, riccati: bool = True) -> None:
        L = layout
        self.compiled = compiled and kernels.AVAILABLE
        N, n, m = L.N, L.n, L.m
        self.n, self.m = n, m
        is_eq = np.zeros(m, dtype=bool)
        for b in L.blocks.values():
            if b.kind == RowKind.EQUALITY:
                is_eq[b.rows] = True
        self.eq = np.flatnonzero(is_eq)
        self.ineq = np.flatnonzero(~is_eq)
        # KKT unknowns, stage by stage: the rows that define x_k, x_k, the slacks of x_k, u_k.
        seq: list[tuple[bool, int]] = []
        for k in range(N + 1):
            first = 0 if k == 0 else L.r_dyn + 3 * (k - 1)
            seq += [(True, r) for r in range(first, first + 3)]
            seq += [(False, 3 * k + i) for i in range(3)]
            if k > 0:
                seq += [(False, L.isg + k - 1), (False, L.isv + k - 1)]
            if k < N:
                seq += [(False, L.iu + k)]
        M, pos_var, pos_row = kkt_positions(seq, n, m)
        self.M = M
        if np.any(pos_var < 0) or np.any(pos_row[self.eq] < 0):  # pragma: no cover - structural invariant
            raise AssertionError("banded IPM: the KKT ordering misses a variable or an equality row")
        self.var_pos = pos_var
        self.eq_pos = pos_row[self.eq]

        # The Hessian's pattern: P (both triangles) and every pair of columns of an inequality row.
        P, A = L.P, L.A
        p_col = np.repeat(np.arange(n), np.diff(P.indptr))
        p_row = P.indices
        a_col = L.A_col
        a_row = A.indices
        C = sp.csc_matrix((L.A_vals[L.A_order], A.indices, A.indptr), shape=A.shape).tocsr()
        pairs: dict[tuple[int, int], int] = {}
        for i, j in zip(p_row.tolist(), p_col.tolist(), strict=True):
            pairs.setdefault((i, j), len(pairs))
            pairs.setdefault((j, i), len(pairs))
        for r in self.ineq.tolist():
            cols = C.indices[C.indptr[r]:C.indptr[r + 1]].tolist()
            for ci in cols:
                for cj in cols:
                    pairs.setdefault((ci, cj), len(pairs))
        self.pairs = list(pairs)
        self._pair_index = pairs
        self._C = C
        nh = len(pairs)
        pm_r = [pairs[(i, j)] for i, j in zip(p_row.tolist(), p_col.tolist(), strict=True)]
        pm_r2 = [pairs[(j, i)] for i, j in zip(p_row.tolist(), p_col.tolist(), strict=True) if i != j]
        pm_c = list(range(p_row.size)) + [e for e, (i, j) in enumerate(zip(p_row, p_col, strict=True)) if i != j]
        self._Pmap = _Csr(sp.csr_matrix((np.ones(len(pm_c)), (pm_r + pm_r2, pm_c)), shape=(nh, p_row.size)))
        h_rows = pos_var[np.array([i for i, _ in pairs], dtype=np.intp)]
        h_cols = pos_var[np.array([j for _, j in pairs], dtype=np.intp)]
        # The equality rows' entries of A, in both triangles of the KKT system.
        eq_src = np.flatnonzero(is_eq[a_row])
        e_rows = pos_row[a_row[eq_src]]
        e_cols = pos_var[a_col[eq_src]]
        self._eq_src = eq_src
        r_all = np.concatenate([h_rows, e_rows, e_cols])
        c_all = np.concatenate([h_cols, e_cols, e_rows])
        self.kl = kl = int(np.max(r_all - c_all))
        self.ku = ku = int(np.max(c_all - r_all))
        ld = 2 * kl + ku + 1
        self.shape = (ld, M)
        # dgbtrf storage, column-major so that LAPACK works in place: K[i, j] at ab[kl + ku + i - j, j].
        flat = (kl + ku + r_all - c_all) + c_all * ld
        self._flat_h = flat[:nh]
        self._flat_e = flat[nh:]
        # E (equality rows of A) as CSR: the positions of its values in A's CSC data.
        # Their data are 1 + the source position; the structures are multiplied with per-step values.
        E_idx = sp.csc_matrix((eq_src + 1.0, A.indices[eq_src], np.searchsorted(eq_src, A.indptr)),
                              shape=(m, n))[self.eq].tocsr()
        self._E = _Csr(E_idx)
        self._Et = _Csr(E_idx.T.tocsr())
        self._E_src = self._E.data.astype(np.intp) - 1
        self._Et_src = self._Et.data.astype(np.intp) - 1
        # The full symmetric P as CSR, its values gathered from the upper triangle's CSC data.
        src = np.arange(1, p_row.size + 1, dtype=float)
        upper = sp.csr_matrix((src, (p_row, p_col)), shape=(n, n))
        lower = sp.csr_matrix((np.where(p_row != p_col, src, 0.0), (p_col, p_row)), shape=(n, n))
        full = (upper + lower).tocsr()
        full.eliminate_zeros()
        self._Pfull = _Csr(full)
        self._P_src = self._Pfull.data.astype(np.intp) - 1
        self._sides: dict[bytes, _Sides] = {}
        self._P_key: FloatArray | None = None
        self._P_vals: tuple[FloatArray, FloatArray] = (np.zeros(nh), np.zeros(0))
        self._A_key: FloatArray | None = None
        self._A_vals: tuple[FloatArray, FloatArray] = (np.zeros(0), np.zeros(0))
        self._dyn_key: FloatArray | None = None
        self._dyn_ok = False
        self._band_key: FloatArray | None = None
        self._band: FloatArray = np.zeros((0, 0))  # built by _band_base when the band LU first runs
        self._unused = np.zeros(1)  # the kernel's stand-in for an array it does not read (see solve)
        self._ab = np.zeros(self.shape, order="F")
        self._abf = self._ab.reshape(-1, order="F")  # a view (column-major)
        self._ric = _RiccatiMaps(L, self.pairs, self._E, self._E_src)
        self.riccati = bool(self.compiled and riccati and self._ric.ok)
        self.riccati_fallbacks = 0
        self.iter_cost_band_s = 0.0
        self.iter_cost_s = 0.0

    # ------------------------------------------------------------ per-step values

    def _p_values(self, Px: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(P's part of the Hessian entries, values of the full symmetric P); cached by identity."""
        if self._P_key is not Px:
            self._P_vals = (self._Pmap.mul(Px), Px[self._P_src])
            self._P_key = Px
        return self._P_vals

    def _a_values(self, Ax: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(values of E, of E') for the numpy loop; cached by identity."""
        if self._A_key is not Ax:
            self._A_vals = (Ax[self._E_src], Ax[self._Et_src])
            self._A_key = Ax
        return self._A_vals

    def _dynamics_ok(self, Ax: FloatArray) -> bool:
        """Whether every coefficient of ``x_{k+1}`` and ``x_0`` in A is 1 (the Riccati form); cached by identity."""
        if self._dyn_key is not Ax:
            self._dyn_ok = bool((Ax[self._ric.one_src] == 1.0).all())
            self._dyn_key = Ax
        return self._dyn_ok

    def _band_base(self, Ax: FloatArray) -> FloatArray:
        """The band storage of E's entries (column-major, flat), for the band LU only; cached by identity.

        The Riccati recursion does not read it: built only when the band LU runs (the
        numpy loop, ``riccati=False``, or a solve the recursion hands over).
        """
        if self._band_key is not Ax:
            ab0 = np.zeros(self.shape, order="F")
            vals = Ax[self._eq_src]
            f = ab0.reshape(-1, order="F")
            f[self._flat_e] = np.concatenate([vals, vals])
            self._band = ab0
            self._band_key = Ax
        return self._band

    def sides(self, lb: FloatArray, ub: FloatArray) -> _Sides:
        """The one-sided constraints of the finite bounds (cached by their pattern)."""
        fin_l = lb[self.ineq] > -INF_BOUND
        fin_u = ub[self.ineq] < INF_BOUND
        key = fin_l.tobytes() + fin_u.tobytes()
        s = self._sides.get(key)
        if s is None:
            if len(self._sides) >= 8:
                self._sides.clear()
            s = self._sides[key] = _Sides(self._C, self.ineq, fin_l, fin_u, self._pair_index)
        return s

    # ------------------------------------------------------------ the method

    def solve(self, Px: FloatArray, Ax: FloatArray, q: FloatArray, lb: FloatArray, ub: FloatArray,
              warm: tuple[FloatArray, FloatArray] | None = None, max_iter: int = 50,
              deadline: float = math.inf, polish: Polish | None = None, stall: int = 0,
              floor: float | None = None, centre: bool = False) -> IpmResult:
        """Solve ``min 1/2 x'Px + q'x, lb <= A x <= ub`` on the layout's structure.

        Parameters
        ----------
        Px : ndarray
            CSC values of the upper triangle of P (the layout's pattern).
        Ax : ndarray
            CSC values of A (the layout's pattern).
        q : ndarray, shape (n,)
            Linear cost.
        lb, ub : ndarray, shape (m,)
            Row bounds: equal on the equality rows; beyond :data:`INF_BOUND`: none.
        warm : tuple of ndarray, optional
            ``(x, y)``, a primal and an OSQP-convention dual to start from (slacks and
            multipliers are kept at least :data:`WARM_FLOOR` from zero).
        max_iter : int
            Iteration cap.
        deadline : float
            A ``time.perf_counter()`` value: no iteration starts that would end after it
            at the measured cost :attr:`iter_cost_s`.
        polish : callable, optional
            ``polish(x, y) -> (x, y) or None``: an exact solve of the active set that
            the dual ``y`` holds (a one-sided constraint counts as active when its
            multiplier exceeds its slack). It is tried when the mean complementarity
            first falls below each of :data:`POLISH_MU`; an answer ends the method
            (reason ``"polished"``): the exact optimum, found iterations earlier.
        stall : int
            If > 0: after this many iterations with the mean complementarity still
            above :data:`STALL_MU` the method gives up (reason ``"stalled"``), so that
            a caller can start again from elsewhere (0: never).
        floor : float, optional
            The least slack and multiplier of the start (default :data:`WARM_FLOOR`
            warm, :data:`COLD_FLOOR` cold). With ``0`` and ``max_iter = 0`` the call
            is :meth:`certify`'s test of the warm start as it is.
        centre : bool
            With a warm start: keep its primal and equality multipliers, and set each
            inequality multiplier to ``mu0 / t_i`` (``t_i`` its floored slack, ``mu0``
            the mean of the floored start's products ``t_i z_i``), so that every
            product starts at their mean (see :data:`WARM_CENTRE`). Ignored cold.

        Returns
        -------
        IpmResult
        """
        n, m = self.n, self.m
        kl, ku = self.kl, self.ku
        sd = self.sides(lb, ub)
        S, St, G = sd.S, sd.St, sd.G
        ns = sd.count
        eq = self.eq
        Hp, Pv = self._p_values(Px)
        Pf, E, Et = self._Pfull, self._E, self._Et
        var_pos, eq_pos = self.var_pos, self.eq_pos
        if self.compiled and polish is None:
            # The same iterations in one compiled call, from the QP's own data (the kernel gathers
            # the values of E and of the dynamics, the bounds and the start itself). No clock
            # inside: the iterations that fit before the deadline at the measured cost of a
            # compiled iteration are its cap.
            cap, by_clock = max_iter, False
            if self.iter_cost_s and deadline < math.inf:
                fit = max(0, int((deadline - time.perf_counter()) / self.iter_cost_s))
                if fit < cap:
                    cap, by_clock = fit, True
            rm = self._ric
            ric = self.riccati and self._dynamics_ok(Ax)
            is_warm = warm is not None
            # Without a warm start, and for the band storage in the Riccati iterations, the kernel
            # reads nothing: a stand-in.
            xw, yw = ((np.ascontiguousarray(warm[0], dtype=float), np.ascontiguousarray(warm[1], dtype=float))
                      if warm is not None else (self._unused, self._unused))
            floor = (WARM_FLOOR if is_warm else COLD_FLOOR) if floor is None else floor

            def run(ric: bool, cap: int) -> tuple[int, str, float, FloatArray, FloatArray]:
                return kernels.solve_qp_kernel(
                    self.M, kl, ku, self.shape[0], self._unused if ric else self._band_base(Ax).reshape(-1, order="F"),
                    self._flat_h, Hp, G.rows, G.indices, G.data, S.rows, S.indices, S.data, St.rows,
                    St.indices, St.data, Pf.rows, Pf.indices, Pv, E.rows, E.indices, self._E_src, Et.rows,
                    Et.indices, self._Et_src, Ax, q, lb, ub, eq, sd.lower, sd.upper, sd.row, sd.sign, var_pos,
                    eq_pos, xw, yw, is_warm, floor, centre, cap, stall, EPS_RES, EPS_MU, STALL_MU, STEP_TO_BOUNDARY,
                    ric, rm.N, rm.slot, rm.hs0, rm.vx, rm.vu, rm.F_src, rm.G_src)

            it_k, reason_k, res_k, x, w = run(ric, cap)
            if ric and reason_k == "numerical":
                # The Riccati recursion lost its accuracy (a pivot r <= 0, or a step not finite):
                # measured on 1 of 2000 stress cases, where barrier weights of ~1e10 cancel in its
                # subtraction. The band LU with pivoting starts again from the same point.
                self.riccati_fallbacks += 1
                left = cap - it_k
                if self.iter_cost_band_s and deadline < math.inf:
                    left = min(left, max(0, int((deadline - time.perf_counter()) / self.iter_cost_band_s)))
                if left > 0:
                    it2, reason_k, res_k, x, w = run(False, left)
                    it_k += it2
            if by_clock and reason_k == "iteration cap":
                reason_k = "deadline"
            return _finished(x, w, it_k, reason_k, res_k)

        h = np.concatenate([lb[sd.lower], -ub[sd.upper]])
        b = lb[eq]
        Ev, Etv = self._a_values(Ax)
        meq = eq.size
        ab, abf, flat_h = self._ab, self._abf, self._flat_h
        if warm is not None:
            x = np.array(warm[0], dtype=float)
            y = np.array(warm[1][eq], dtype=float)
            floor = WARM_FLOOR if floor is None else floor
            z0 = np.maximum(-sd.sign * warm[1][sd.row], floor)
        else:
            x = np.zeros(n)
            y = np.zeros(meq)
            floor = COLD_FLOOR if floor is None else floor
            z0 = np.full(ns, floor)
        ab0 = self._band_base(Ax)
        # Slacks and multipliers in one buffer (and their steps in another): the ratio test
        # and the update are then one operation each. (The compiled kernel starts them itself.)
        tz = np.empty(2 * ns)
        dtz = np.empty(2 * ns)
        t, z = tz[:ns], tz[ns:]
        dt, dz = dtz[:ns], dtz[ns:]
        z[:] = z0
        Sx = S.mul(x)
        t[:] = np.maximum(Sx - h, floor)
        if centre and warm is not None and ns:
            mu0 = float(t @ z) / ns
            np.divide(mu0, t, out=z)

        def residuals() -> tuple[FloatArray, FloatArray, FloatArray, float]:
            # With the stationarity's scale: 1 + its largest term (the multipliers of hard rows
            # reach 1e4 behind a hard-braking leader, where an absolute 1e-9 is below rounding).
            terms = (Pf.mul(x, Pv), Et.mul(y, Etv), St.mul(z))
            scale = 1.0 + max(float(np.abs(v).max()) for v in (*terms, q))
            return terms[0] + q + terms[1] - terms[2], E.mul(x, Ev) - b, S.mul(x) - h - t, scale

        rd, re, ri, scale_d = residuals()
        rhs = np.zeros(self.M)
        cost = self.iter_cost_s
        it = 0
        reason = "iteration cap"
        res = math.inf
        exact = False  # whether the residuals are recomputed every iteration
        polish_at = list(POLISH_MU) if polish is not None else []
        while True:
            mu = float(t @ z) / ns if ns else 0.0
            if polish_at and mu <= polish_at[0] and polish is not None:
                while polish_at and mu <= polish_at[0]:
                    polish_at.pop(0)
                guess = np.asarray(np.bincount(sd.row, weights=np.where(z > t, -sd.sign * z, 0.0), minlength=m),
                                   dtype=np.float64)
                guess[eq] = y
                done = polish(x, guess)
                if done is not None:
                    return IpmResult(done[0], done[1], it, True, "polished", 0.0)
            if mu <= EPS_MU or exact:
                # The residuals below are updated by (1 - step) each iteration, which is exact
                # up to the rounding of the linear solves: recompute them before stopping.
                rd, re, ri, scale_d = residuals()
                res = max(float(np.abs(rd).max()) / scale_d, float(np.abs(re).max()),
                          float(np.abs(ri).max()) if ns else 0.0, mu * (EPS_RES / EPS_MU))
                if res <= EPS_RES:
                    reason = "converged"
                    break
                exact = True  # not there yet: from now on, the exact residuals every iteration
            if it >= max_iter:
                reason = "iteration cap"
                break
            if stall and it >= stall and mu > STALL_MU:
                reason = "stalled"
                break
            if cost and time.perf_counter() + cost > deadline:
                reason = "deadline"
                break
            it += 1
            W = z / t
            np.copyto(ab, ab0)
            abf[flat_h] = Hp + G.mul(W)
            lu, piv, info = dgbtrf(ab, kl, ku, overwrite_ab=1)
            if info != 0:
                reason = "numerical"
                break
            rhs[eq_pos] = -re
            nrd = -rd
            Wri = W * ri
            # Predictor (affine): complementarity target 0, i.e. dz = -z - W dt.
            rhs[var_pos] = nrd - St.mul(Wri + z)
            sol, _ = dgbtrs(lu, kl, ku, rhs, piv)
            np.add(S.mul(sol[var_pos]), ri, out=dt)
            np.multiply(W, dt, out=dz)
            np.subtract(-z, dz, out=dz)
            aa = _step(tz, dtz)
            mu_aff = float((t + aa * dt) @ (z + aa * dz)) / ns
            sigma = (mu_aff / mu) ** 3 if mu > 0.0 else 0.0
            # Corrector: target sigma mu, with the predictor's second-order term; rct = rc / t.
            rct = (sigma * mu - dt * dz) / t - z
            rhs[var_pos] = nrd - St.mul(Wri - rct)
            sol, _ = dgbtrs(lu, kl, ku, rhs, piv)
            dx = sol[var_pos]
            np.add(S.mul(dx), ri, out=dt)
            np.multiply(W, dt, out=dz)
            np.subtract(rct, dz, out=dz)
            # One step length for primal and dual: in a QP the stationarity residual couples
            # them (P dx), and separate lengths can stall the method.
            a = STEP_TO_BOUNDARY * _step(tz, dtz, cap=1.0 / STEP_TO_BOUNDARY)
            if not math.isfinite(a) or not math.isfinite(float(dx.sum())):
                reason = "numerical"
                break
            x += a * dx
            y += a * sol[eq_pos]
            tz += a * dtz
            # Every residual is linear in the iterate and the Newton step zeroes it: one step of
            # length a scales each by (1 - a).
            keep = 1.0 - a
            rd *= keep
            re *= keep
            ri *= keep
        return self._result(sd, x, y, z, it, reason, res)

    def certify(self, Px: FloatArray, Ax: FloatArray, q: FloatArray, lb: FloatArray, ub: FloatArray,
                warm: tuple[FloatArray, FloatArray]) -> IpmResult | None:
        """``warm`` as it is, when it meets the method's own stopping test on this QP, else None.

        The test of :meth:`solve` before its first iteration: the slacks ``max(S x - h, 0)``
        and the multipliers of ``warm``'s dual, without the start's floors; the mean
        complementarity at most :data:`EPS_MU` and every scaled residual at most
        :data:`EPS_RES`. What passes is an answer :meth:`solve` would have stopped at (reason
        ``"converged"``, no iteration): the prepared interior-point answer of a predicted QP
        that the observation then matched (advanced-step MPC's case), at the cost of one
        residual evaluation instead of a warm solve's 6-8 iterations.
        """
        r = self.solve(Px, Ax, q, lb, ub, warm, max_iter=0, floor=0.0)
        return r if r.converged else None

    def _result(self, sd: _Sides, x: FloatArray, y: FloatArray, z: FloatArray, it: int, reason: str,
                res: float) -> IpmResult:
        """The numpy loop's result, with the dual in OSQP's convention."""
        w = np.asarray(np.bincount(sd.row, weights=-sd.sign * z, minlength=self.m), dtype=np.float64)
        w[self.eq] = y
        return _finished(x, w, it, reason, res)

    def warm_up(self, Px: FloatArray, Ax: FloatArray, q: FloatArray, lb: FloatArray, ub: FloatArray) -> None:
        """Compile, or load from numba's cache, the compiled loop on a QP of this layout (one iteration).

        What :meth:`calibrate` does on the way, for a solver with no time budget to
        measure: the first solve of a process otherwise compiles or loads the kernel
        (0.5-1 s loaded, 10-20 s compiled) inside the step that needs it. Nothing of
        the solve is kept.
        """
        kept = self.riccati_fallbacks
        self.solve(Px, Ax, q, lb, ub, max_iter=1)
        self.riccati_fallbacks = kept

    def calibrate(self, Px: FloatArray, Ax: FloatArray, q: FloatArray, lb: FloatArray, ub: FloatArray,
                  repeats: int = 7, margin: float = 1.25) -> float:
        """Measure the cost of one iteration on a QP of this layout and keep it (:attr:`iter_cost_s`).

        One solve first builds the caches of this pattern of bounds (not timed); then
        ``repeats`` cold solves are timed, and ``margin`` times the least per-iteration
        time is kept: the work of an iteration is fixed, so the least time is its cost
        on this machine and the rest is other load (a busy machine at construction must
        not shrink every later cap). The clock check before each iteration holds the
        deadline whatever the load later, to within one iteration, which the share of
        the step budget left to the rest of the step covers. Returns the cost [s].
        """
        self.iter_cost_s = self.iter_cost_band_s = 0.0

        def least() -> float:
            self.solve(Px, Ax, q, lb, ub, max_iter=50)
            per: list[float] = []
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                r = self.solve(Px, Ax, q, lb, ub, max_iter=50)
                per.append((time.perf_counter() - t0) / max(1, r.iterations))
            return margin * min(per)

        cost = least()
        if self.riccati:  # the band LU's iterations too, for a solve handed to it (costlier)
            self.riccati = False
            try:
                self.iter_cost_band_s = least()
            finally:
                self.riccati = True
        self.iter_cost_s = cost
        self.iter_cost_band_s = max(self.iter_cost_band_s, cost)
        return self.iter_cost_s


def _finished(x: FloatArray, w: FloatArray, it: int, reason: str, res: float) -> IpmResult:
    """A solve's result (primal ``x``, dual ``w`` in OSQP's convention); converged but not finite: "numerical"."""
    ok = reason == "converged" and math.isfinite(float(x.sum()))
    return IpmResult(x, w, it, ok, reason if ok or reason != "converged" else "numerical", res)


def _step(v: FloatArray, dv: FloatArray, cap: float = 1.0) -> float:
    """The largest ``a <= cap`` with ``v + a dv >= 0`` (``v > 0``)."""
    r = float((dv / v).min()) if v.size else 0.0
    if r >= 0.0:
        return cap
    return min(cap, -1.0 / r)
