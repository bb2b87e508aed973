"""The banded exact solve with the soft rows: active sets that hold a time-gap or set-speed row.

The banded path (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded`) fixes the
slacks at zero and takes the soft rows as inactive; a step on which a time-gap
row (a follower too close behind a braking leader) or a set-speed row (faster
than the set speed) binds is beyond it. This path solves the KKT system of a
guessed active set of *every* inequality row, with the slacks among the
unknowns (:class:`~mpc_acc.controllers.mpc_qp.banded_layout.SoftBandedLayout`):
still banded (kl = ku = 6), factorised by LAPACK's gbtrf in time linear in N
and kept while the grid, P and the active set stay the same.

The guess is this path's own last active set when it found the last solution
(the banded path then leaves the step to it), else the banded path's last
candidate updated with the soft rows when one of them made that path leave the
step, else the active set of the last dual
(:func:`~mpc_acc.controllers.mpc_qp.certificate.active_from_dual`); advanced by
one stage when one step has passed on a uniform grid, as the warm start is. A
candidate is accepted only if every row of the QP is within
:data:`~mpc_acc.controllers.mpc_qp.certificate.ROW_TOL` and every active row's
multiplier has the optimal sign: stationarity, the active rows and the zero
multipliers of the inactive ones hold by construction, so it then satisfies the
KKT conditions of the convex QP, i.e. it is its solution (the active rows held
to ``eps |y|``, see :data:`REGULARISATION`). Otherwise primal-dual active-set
updates follow (violated rows enter, wrong-signed ones leave) within the budget
the banded path left of ``1 + banded_iter`` candidates, one factorisation each
at most (at least :data:`MIN_TRIES`; at most :data:`STEP_TRIES` on a step whose QP
the preparation solved ahead); a conflicting set (:data:`CONFLICT`) ends the step
at once.

With numba the whole search runs in one compiled call
(:func:`~mpc_acc.controllers.mpc_qp.kernels.soft_search`, the same steps with
the interior point's band LU, each candidate's LU started again from the first
row its set changes since the last one factorised, bit for bit the whole LU; the
last LU is kept between searches on the same grid and P, so the step after a
preparation the path answered factorises nothing for the same set; ``ipm_compiled
= false``: LAPACK and numpy, the factorisations then kept while the grid, P and
the set stay the same).
"""

from __future__ import annotations

import math
import time
from typing import ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dgbtrf, dgbtrs

from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.banded_layout import banded_layout, chain_positions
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
from mpc_acc.controllers.mpc_qp.layout import RowKind
from mpc_acc.controllers.mpc_qp.paths.banded import BandedPath
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["BandedSoftPath", "SoftFactors"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Pivots = npt.NDArray[np.int32]

_FACTORS_KEPT = 4  # gbtrf factorisations kept (the most recent systems)

CONFLICT = 1e8
"""A multiplier beyond this (``1e-4 / REGULARISATION``) means the active rows cannot all
hold: the regularised system then holds them to a compromise and sets the multipliers to
the conflict over eps (1e10-1e12). When a soft row is among them with its slack held at
zero (a violated soft row entered as a hard one while the other rows already fix the plan),
freeing that slack resolves it. Other conflicts (e.g. an update that adds acceleration rows
contradicting active jerk rows behind a leader braking harder than a_min) the updates
rarely recover from (measured with the updates left to go on: 10 of 170 such steps on
us06, leader_brake at 4, 5 and 8 m/s^2, cut_in and udds), so the step is left to the
next path at once."""

POLISH_TRIES = 2
"""Candidates of a polish (:meth:`BandedSoftPath.polish`): the interior point's set and one update."""

MIN_TRIES = 2
"""Candidates this path tries at least, whatever the banded path used of the budget."""

STEP_TRIES = 2
"""Candidates this path tries at most on a step whose command waits for it, when the preparation
solved that step's predicted QP ahead (``SolutionMemory.solved_ahead``; the preparation's own
search keeps the whole budget). That search started from the prepared active set, and each candidate costs a
band LU of the whole soft system (~90 us at N = 50): a search that needs more rarely ends in an
answer, so the interior point, whose cost is bounded, takes the step over sooner. Measured on
us06 at dt = 0.1 and 0.05 (the steps' own searches, before this cap): 359 answers, 352 of them at
the first candidate, 2 at the second, 5 after 3-6; 16 searches gave up, 12 of them after 6-7
candidates (440-540 us), the interior point then adding 300-600 us. Without a preparation
(``prepare = false``) the step's search is the only one and keeps the whole budget: there, on
us06's first 150 s, a cap of 2 turned 69 of 105 answers into interior-point and banded steps."""

REGULARISATION = 1e-12
"""``-eps`` on the diagonal of the active rows' multipliers: the guess read off a dual may
hold rows that are linearly dependent (behind a braking leader the acceleration bound is
reached exactly at the end of a ramp at the jerk limit, so the acceleration row and the
jerk rows of the ramp fix the same value), which would make the system singular. An
active row is then held to ``eps |y|`` (~1e-9 at most), far within ROW_TOL, and the
multipliers are split between the dependent rows; stationarity holds as without it."""


class SoftFactors:
    """The gbtrf factors of one active set's system, with what recovers the fixing rows' multipliers.

    Attributes
    ----------
    lu, piv : ndarray
        LAPACK gbtrf's factors and pivots.
    stat_vals : ndarray
        The values of the stationarity entries of the fixed variables' rows
        (``SoftBandedLayout.stat_ent``), to recover their multipliers.
    coef : ndarray
        The fixing rows' coefficients on their variables.
    """

    __slots__ = ("coef", "lu", "piv", "stat_vals")

    def __init__(self, lu: FloatArray, piv: Pivots, stat_vals: FloatArray, coef: FloatArray) -> None:
        self.lu, self.piv, self.stat_vals, self.coef = lu, piv, stat_vals, coef


class _Base(NamedTuple):
    """The system of one grid and P with no candidate row active, and its values the updates need."""

    key: float
    Px: FloatArray
    ab: FloatArray
    cons_vals: FloatArray
    """Values of the multiplier rows' constraint-side entries."""
    stat_vals: FloatArray
    """Values of the fixed variables' stationarity entries (``SoftBandedLayout.stat_ent``)."""
    stat_scale: FloatArray
    """``eps / c`` for each of those entries."""
    coef: FloatArray
    """The fixing rows' coefficients."""


class BandedSoftPath:
    """The banded exact solve of a guessed active set of every inequality row (``options.banded_soft``).

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (the active-set guess; this path records its answers there).
    max_updates : int
        Primal-dual active-set updates after a rejected candidate (``banded_iter``).
    banded : BandedPath, optional
        The banded path before this one in the chain: a step it left because of a
        soft row is continued from its last candidate, within the same budget.

    Attributes
    ----------
    hits : int
        Steps answered.
    factorisations : int
        gbtrf factorisations made (a cached one is not counted again).
    layout : SoftBandedLayout
        The system's index maps.
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.BANDED_SOFT

    def __init__(self, step: StepData, memory: SolutionMemory, max_updates: int,
                 banded: BandedPath | None = None, compiled: bool = True) -> None:
        L = step.layout
        self._memory = memory
        self._banded = banded
        self._max_updates = max_updates
        self.layout = lay = banded_layout(L, True, soft=True)
        self._n, self._m = L.n, L.m
        self._cand = lay.cand_rows
        self._chain = chain_positions(step.layout, lay.cand_rows)  # for kernels.untangle
        self._a_col = L.A_col  # for the compiled row checks (kernels._rows)
        self._nc = lay.cand_rows.size
        # The one-stage shift of the warm start on the candidate rows (contiguous, last in the QP).
        self._shift = L.perm_y[lay.cand_rows] - lay.cand_rows[0]
        self._slack_idx = np.flatnonzero(lay.cand_rows >= L.r_slack)
        self._nb = L.bound_rows.size  # the bound rows come first among the candidates
        self._soft_rows = L.kind_rows(RowKind.SOFT)
        # Each soft row and the bound of its slack (both as positions in cand_rows).
        cand_of_row = np.full(L.m, -1, dtype=np.intp)
        cand_of_row[lay.cand_rows] = np.arange(self._nc)
        fix_of_var = np.full(L.n, -1, dtype=np.intp)
        fix_of_var[lay.fix_var] = lay.fix_rows
        Ar = L.A.tocsr()
        soft_rows = np.arange(L.kind_rows(RowKind.SOFT).start, L.kind_rows(RowKind.SOFT).stop)
        cols = [Ar.indices[Ar.indptr[r]:Ar.indptr[r + 1]] for r in soft_rows]
        self._soft_idx = cand_of_row[soft_rows]
        self._slack_of_soft = cand_of_row[np.array([fix_of_var[c[c >= L.isg][0]] for c in cols], dtype=np.intp)]
        n_p, n_a = lay.p_src.size, lay.n_a
        mult_of_row = np.full(L.m, -1, dtype=np.intp)
        mult_of_row[lay.bound_rows] = np.arange(lay.bound_rows.size)
        self._cons_mult = mult_of_row[lay.a_bound_row]  # which multiplier row each entry belongs to
        self._cons_flat = lay.flat[n_p + n_a + lay.a_bound]  # flat positions of their constraint-side entries
        self._mdiag_flat = lay.flat[n_p + 2 * n_a:]
        self._stat_flat = lay.flat[lay.stat_ent]
        self._base_last: _Base | None = None
        self._base_f: FloatArray = np.zeros(0)
        # The compiled search's LU buffers, the set whose factors they hold and the base they are
        # of: a search on that same base starts from them (no LU at all for that same set).
        self._k_ab: FloatArray = np.zeros(0)
        self._k_piv = np.empty(lay.M, dtype=np.int64)
        self._k_fset = np.zeros(self._nc, dtype=bool)
        self._k_base: _Base | None = None
        # The flat positions in the compiled kernel's column-major band storage.
        self._cons_flat_f = lay.col_major(self._cons_flat)
        self._mdiag_flat_f = lay.col_major(self._mdiag_flat)
        self._stat_flat_f = lay.col_major(self._stat_flat)
        self._fix_diag_f = lay.col_major(lay.fix_diag)
        # The first row of the system each candidate row's entries reach (its active and inactive
        # forms differ there and below): the compiled search's LU starts again from the first
        # row a set changes.
        minrow = np.full(self._nc, lay.M, dtype=np.intp)
        np.minimum.at(minrow, lay.mult_idx[self._cons_mult], lay.entries(self._cons_flat)[0])
        np.minimum.at(minrow, lay.mult_idx, lay.entries(self._mdiag_flat)[0])
        np.minimum.at(minrow, lay.fix_idx[lay.stat_fix], lay.entries(self._stat_flat)[0])
        np.minimum.at(minrow, lay.fix_idx, lay.entries(lay.fix_diag)[0])
        self._minrow = minrow
        self.compiled = bool(compiled and kernels.AVAILABLE)
        # (grid key, Px, active set, factors) of the systems last used.
        self._factors: list[tuple[float, FloatArray, bytes, SoftFactors]] = []
        self.hits = 0
        self.factorisations = 0

    def _base(self, key: float, Ax: FloatArray, Px: FloatArray) -> _Base:
        """The system of a grid and P with no candidate row active (cached with the factors)."""
        base = self._base_last
        if base is not None and base.key == key and base.Px is Px:
            return base
        lay = self.layout
        ab = np.zeros(lay.shape)
        abf = ab.ravel()  # a view: ab is contiguous
        fl = lay.flat
        n_p, n_a = lay.p_src.size, lay.n_a
        vals = np.concatenate([Px[lay.p_src], Ax[lay.a_src], Ax[lay.a_src]])
        abf[fl[:n_p + 2 * n_a]] = vals
        # An inactive multiplier's row reads "it is zero" (unit diagonal, zero rhs).
        abf[self._cons_flat] = 0.0
        abf[self._mdiag_flat] = 1.0
        coef = Ax[lay.fix_coef]
        base = _Base(key, Px, ab, vals[n_p + n_a:][lay.a_bound], vals[lay.stat_ent],
                     REGULARISATION / coef[lay.stat_fix], coef)
        self._base_last = base
        self._base_f = np.ascontiguousarray(ab.T).ravel()  # column-major, for the compiled kernel
        return base

    def factor(self, key: float, Ax: FloatArray, Px: FloatArray, lower: BoolArray,
               upper: BoolArray) -> SoftFactors | None:
        """The gbtrf factors of the system of an active set (``cand_rows`` order), cached by (grid, P, set)."""
        act = lower | upper
        tag = act.tobytes()
        cache = self._factors
        for entry in reversed(cache):  # the most recent first
            if entry[0] == key and entry[1] is Px and entry[2] == tag:
                return entry[3]
        lay = self.layout
        base = self._base(key, Ax, Px)
        ab = base.ab.copy()
        abf = ab.ravel()
        # An active multiplier's row is its row of A, with the regularisation -eps on the diagonal.
        m_on = act[lay.mult_idx]
        sel = m_on[self._cons_mult]
        abf[self._cons_flat[sel]] = base.cons_vals[sel]
        abf[self._mdiag_flat[m_on]] = -REGULARISATION
        # An active fixing row takes its variable's stationarity row's place: with the
        # multiplier eliminated from [[P, c e_i], [c e_i', -eps]], it reads
        # c x_i + (eps / c) (stationarity row) = bound - (eps / c) q_i.
        f_on = act[lay.fix_idx]
        sel = f_on[lay.stat_fix]
        abf[self._stat_flat[sel]] *= base.stat_scale[sel]
        abf[lay.fix_diag[f_on]] += base.coef[f_on]
        lu, piv, info = dgbtrf(ab, lay.kl, lay.ku, overwrite_ab=1)
        self.factorisations += 1
        if info != 0:
            return None
        fac = SoftFactors(lu, piv, base.stat_vals, base.coef)
        if len(cache) >= _FACTORS_KEPT:
            cache.pop(0)
        cache.append((key, Px, tag, fac))
        return fac

    def _guess(self, step: StepData, lb_c: FloatArray,
               ub_c: FloatArray) -> tuple[list[tuple[BoolArray, BoolArray]], int] | None:
        """The starting active sets (tried in order before any update) and the candidates to try, or None.

        In this order: this path's own last set, when it found the last solution;
        the banded path's last candidate updated, when a soft row made that path
        leave the step (the same primal-dual update, now with the soft rows); the
        set of the last dual. The own set and the dual's are advanced by one stage,
        as the warm start is, when both grids are uniform and one step has elapsed
        (the stage where a bound starts or stops binding moves by one a step). A
        step the banded path gave up on bound rows alone is left unless that shift
        makes the guess another one than the banded path's. The candidates are
        what the banded path left of ``1 + banded_iter``, at least :data:`MIN_TRIES`
        (or ``1 + banded_iter`` if fewer).
        """
        mem = self._memory
        banded = self._banded
        tried = banded.tried if banded is not None else 0
        most = 1 + self._max_updates
        budget = max(min(MIN_TRIES, most), most - tried)
        dt = step.dt
        shift = mem.uniform and step.h == dt and abs(step.t0 - mem.t0 - dt) < 1e-6 * dt
        if mem.soft_active is not None:
            lower, upper = mem.soft_active
        elif banded is not None and banded.left is not None:
            lo_b, up_b, below, above = banded.left
            nb = lo_b.size
            lower = below[self._cand] > ROW_TOL
            upper = above[self._cand] > ROW_TOL
            lower[:nb] |= lo_b
            upper[:nb] |= up_b
            lower[self._slack_idx] = True  # the banded candidate's slacks sit at their bound zero
            shift = False  # a candidate of this step
        else:
            y = mem.dual
            if y is None:
                lower = np.zeros(self._nc, dtype=bool)
                lower[self._slack_idx] = True
                upper = np.zeros(self._nc, dtype=bool)
            elif banded is not None and tried > 0 and not shift:
                return None  # the banded path's own guess and updates, which it gave up on
            else:
                lower, upper = active_from_dual(y[self._cand])
        guesses = [(lower, upper)]
        if shift:
            if mem.soft_active is not None and mem.active is not None:
                # Its own set without a binding soft row: the unshifted one first. A degenerate
                # standstill (every other v >= 0 row active, the pattern drifting with a
                # shift) then keeps its set from step to step, as the banded path does, so
                # that the parametric path learns its map; a moving front takes the shifted
                # set second.
                guesses.append((lower[self._shift], upper[self._shift]))
            else:
                guesses = [(lower[self._shift], upper[self._shift])]
        # A bound at infinity is never active (a guess from a dual of other bounds).
        fin_l, fin_u = np.isfinite(lb_c), np.isfinite(ub_c)
        return [(lo & fin_l, up & fin_u) for lo, up in guesses], budget

    def _accept(self, step: StepData, lower: BoolArray, upper: BoolArray, x: FloatArray, lam: FloatArray,
                sol: FloatArray, t0: float, count: bool) -> Solution:
        """Record an accepted candidate (deviation primal ``x``, multipliers ``lam`` of the candidate rows)."""
        lay = self.layout
        mem = self._memory
        y = np.zeros(self._m)
        y[lay.rows] = sol[lay.row_pos]
        y[self._cand] = lam
        self.hits += count
        z = x + step.z_ref
        mem.record(z, y, step.t0, step.uniform)
        # This path continues from its set (advanced by a stage: the stage where a
        # bound starts binding moves by one a step, which the banded path's unshifted
        # guess misses). Without a binding soft row (none whose multiplier exceeds
        # ACTIVE_TOL, so the slacks are at zero) the answer is the banded system's
        # too: the parametric path may learn its map from it.
        nb = self._nb
        mem.active = (lower[:nb], upper[:nb]) if soft_inactive(y[self._soft_rows]) else None
        mem.soft_active = (lower, upper)
        mem.stable = (step.T_h, step.Px)
        return Solution(SolveStatus.BANDED_SOFT, True, z, None, None, 0, time.perf_counter() - t0)

    def try_solve(self, step: StepData) -> Solution | None:
        """The step's optimum from the banded system of its active set, or None.

        Works in deviation coordinates (``step.lbd, step.ubd``); records primal, dual
        and active set in the memory when it answers, and forgets the active set when
        not.
        """
        t0 = time.perf_counter()
        if self._memory.left_to_ipm(step):
            self._memory.soft_active = None
            return None  # its prepared QP: no exact solve found, the interior point answered it
        cand = self._cand
        guess = self._guess(step, step.lbd[cand], step.ubd[cand])
        if guess is None:
            self._memory.soft_active = None
            return None
        guesses, budget = guess
        if budget > STEP_TRIES and self._memory.solved_ahead(step):
            budget = STEP_TRIES
        return self._search(step, guesses, budget, t0, count=True)

    def polish(self, step: StepData, y: FloatArray, budget: int = POLISH_TRIES) -> Solution | None:
        """The exact optimum for the active set that dual ``y`` holds (as the interior point sees it), or None.

        The same acceptance as :meth:`try_solve` (every row within ROW_TOL, every
        active multiplier of the optimal sign), at most ``budget`` factorisations, no
        shift; it records the answer in the memory like :meth:`try_solve` but does not
        count it among this path's hits (the interior point found the set).
        """
        cand = self._cand
        lower, upper = active_from_dual(y[cand])
        fin_l, fin_u = np.isfinite(step.lbd[cand]), np.isfinite(step.ubd[cand])
        return self._search(step, [(lower & fin_l, upper & fin_u)], budget, time.perf_counter(), count=False)

    def _kernel(self, step: StepData, guesses: list[tuple[BoolArray, BoolArray]],
                budget: int) -> tuple[int, BoolArray, BoolArray, FloatArray, FloatArray, FloatArray]:
        """Run the compiled search; returns ``(code, lower, upper, x, lam, sol)`` (code 0: accepted)."""
        key, Ax, Px, lb, ub, q = step.T_h, step.Ax, step.Px, step.lbd, step.ubd, step.q
        lay = self.layout
        base = self._base(key, Ax, Px)
        cand = self._cand
        nc = self._nc
        gs = np.empty((len(guesses), 2, nc), dtype=bool)
        for i, (lo, up) in enumerate(guesses):
            gs[i, 0], gs[i, 1] = lo, up
        lower, upper = np.empty(nc, dtype=bool), np.empty(nc, dtype=bool)
        x, lam, sol = np.empty(self._n), np.empty(nc), np.empty(lay.M)
        A = step.A
        if self._k_ab.size != self._base_f.size:
            self._k_ab = np.empty(self._base_f.size)
        reuse = self._k_base is base
        code, made, valid = kernels.soft_search(
            lay.M, lay.kl, lay.ku, lay.shape[0], self._base_f, self._cons_flat_f, self._cons_mult, base.cons_vals,
            self._mdiag_flat_f, self._stat_flat_f, lay.stat_fix, base.stat_scale, base.stat_vals, lay.stat_col,
            self._fix_diag_f, base.coef, lay.mult_idx, lay.fix_idx, lay.bound_pos, lay.fix_pos, lay.var_pos,
            lay.eq_pos, lay.eq_rows, q, q[lay.fix_var], self._a_col, A.indices, A.data, cand, lb, ub, lb[cand],
            ub[cand], self._soft_idx, self._slack_of_soft, gs, budget, REGULARISATION, CONFLICT, ROW_TOL,
            DUAL_TOL, lower, upper, x, lam, sol, self._k_ab, self._k_piv, self._k_fset, reuse, self._minrow,
            *self._chain)
        self._k_base = base if valid else None
        self.factorisations += made
        return code, lower, upper, x, lam, sol

    def warm_up(self, step: StepData) -> None:
        """Compile, or load from numba's cache, the search kernel on a step's QP (nothing is recorded)."""
        if self.compiled:
            nc = self._nc
            lower = np.zeros(nc, dtype=bool)
            lower[self._slack_idx] = True
            made = self.factorisations
            self._kernel(step, [(lower, np.zeros(nc, dtype=bool))], 1)
            self.factorisations = made  # not one of the controller's

    def _search(self, step: StepData, guesses: list[tuple[BoolArray, BoolArray]], budget: int, t0: float,
                count: bool) -> Solution | None:
        """Try the guesses in order, then primal-dual updates, within ``budget`` candidates."""
        if self.compiled:
            code, lower, upper, x, lam, sol = self._kernel(step, guesses, budget)
            if code == 0:
                return self._accept(step, lower, upper, x, lam, sol, t0, count)
            self._memory.soft_active = None
            return None
        key, Ax, Px, lb, ub, q = step.T_h, step.Ax, step.Px, step.lbd, step.ubd, step.q
        lay = self.layout
        mem = self._memory
        cand = self._cand
        lb_c, ub_c = lb[cand], ub[cand]
        lower, upper = guesses.pop(0)
        tol = ROW_TOL
        base = np.zeros(lay.M)
        base[lay.var_pos] = -q
        base[lay.eq_pos] = lb[lay.eq_rows]
        mi, fi = lay.mult_idx, lay.fix_idx
        q_fix = q[lay.fix_var]
        for _ in range(budget):
            fac = self.factor(key, Ax, Px, lower, upper)
            if fac is None:
                if not guesses:
                    break
                lower, upper = guesses.pop(0)
                continue
            bound = np.where(upper, ub_c, np.where(lower, lb_c, 0.0))
            rhs = base.copy()
            rhs[lay.bound_pos] = bound[mi]
            fixed = lower[fi] | upper[fi]
            rhs[lay.fix_pos[fixed]] = bound[fi][fixed] + REGULARISATION * rhs[lay.fix_pos[fixed]] / fac.coef[fixed]
            sol, info = dgbtrs(fac.lu, lay.kl, lay.ku, rhs[:, None], fac.piv, overwrite_b=1)
            sol = sol[:, 0]
            if info != 0 or not math.isfinite(float(sol.sum())):
                break
            x = sol[lay.var_pos]
            # Multipliers of the fixing rows, from their variables' stationarity rows.
            g = np.bincount(lay.stat_fix, weights=fac.stat_vals * sol[lay.stat_col], minlength=fi.size)
            lam = np.zeros(self._nc)
            lam[mi] = sol[lay.bound_pos]
            lam[fi] = np.where(fixed, (-q_fix - g) / fac.coef, 0.0)
            if not float(np.abs(lam).max()) <= CONFLICT:
                # Rows that cannot all hold. A soft row held hard (its slack at zero) that the
                # other rows contradict is resolved by freeing its slack; any other conflict
                # ends the step (see CONFLICT).
                held = self._slack_of_soft[(lower | upper)[self._soft_idx]]
                held = held[lower[held] & (np.abs(lam[held]) > CONFLICT)]
                if held.size:
                    lower = lower.copy()
                    lower[held] = False
                elif guesses:
                    lower, upper = guesses.pop(0)
                else:
                    break
                continue
            below, above = row_violations(step.matvec_A(x), lb, ub)
            wrong = wrong_signs(lam, lower, upper)
            if feasible(below, above, tol) and not wrong.any():
                return self._accept(step, lower, upper, x, lam, sol, t0, count)
            if guesses:
                lower, upper = guesses.pop(0)
                continue
            new_lower, new_upper = kernels.updated_set(lower, upper, wrong, cand, below, above, tol, *self._chain)
            if np.array_equal(new_lower, lower) and np.array_equal(new_upper, upper):
                break
            lower, upper = new_lower, new_upper
        mem.soft_active = None
        return None
