"""The per-step values of mpc-qp's QP: grid, leader prediction, target, bounds, P and A values.

One :class:`StepData` lives as long as the controller; :meth:`StepData.begin`
starts a step and the solve chain builds the rest in stages
(:class:`~mpc_acc.controllers.mpc_qp.solution.Stage`), each once and only when a
path needs it:

``GRID``
    horizon ``T_h``, stage lengths ``hs`` and end times ``tk``, the headway
    slope's speed ``vq``, the untracked stages ``n_track``;
``BOUNDS``
    leader prediction, the target trajectory ``z_ref`` and the row bounds;
``MATRICES``
    the P and A values of the grid and the bounds in deviation coordinates
    ``lbd, ubd`` (the QP is solved for ``y = z - z_ref``).

The QP is solved for the deviation from the target trajectory ``z_ref`` (gap
``S(v_l, v_l)``, ``v = v_l``, ``a = a_l``, no jerk, no slack). ``z_ref``
minimises every tracking term, so the state part of the linear cost vanishes;
without the shift q and the duals scale with the ~100 m gap and OSQP's relative
tolerances become metres (measured: 0.5..0.9 m plan errors for all backends at
N = 50).

Everything derived from the grid alone (stage lengths, A values, P values) is
cached by the grid's key: after an arrival the horizon is always ``N dt``, so it
is computed once and a step of steady following only writes bounds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from mpc_acc.approach.headway import Headway
from mpc_acc.controllers.base import ControllerConfig
from mpc_acc.controllers.common.horizon import (
    speed_floor,
    stage_lengths,
    stage_times,
    terminal_stiffness,
    untracked_stages,
)
from mpc_acc.controllers.common.prediction import STOP_TOL, leader_prediction
from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.layout import QpLayout
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.controllers.mpc_qp.stage import Stage

__all__ = ["StepData"]

FloatArray = npt.NDArray[np.float64]

try:  # scipy's compiled CSC mat-vec kernel (private, stable for years); see StepData.matvec_A
    from scipy.sparse._sparsetools import csc_matvec as _csc_matvec
except ImportError:  # pragma: no cover
    _csc_matvec = None

_GRID, _BOUNDS, _MATRICES = Stage.GRID, Stage.BOUNDS, Stage.MATRICES
_CACHE_GRIDS = 8  # grids kept (the shrinking approach horizon makes one per step)
_CACHE_P = 16  # P value vectors kept
T_QUANTUM = 1e-9
"""An arrival horizon's length is rounded to this [s]: it keys the grid and every cache built on it,
and the step prepared for ``t + dt`` must find the one the observation at ``(k + 1) dt`` asks for
(the two differ by a rounding: on us06 at dt = 0.05, 768 steps rebuilt their grid for that)."""


class StepData:
    """The QP of the current step and the caches of its grid-dependent values.

    Parameters
    ----------
    layout : QpLayout
        The QP's structure.
    config : ControllerConfig
        The controller's settings.
    options : MpcQpOptions
        Its options.
    tg_plan : float
        Planned time gap of the time-gap rows [s].
    fast_path : bool
        Whether the closed-form path is in the chain (it then takes the approach
        steps whose arrival is the horizon end; see :attr:`fast_ok`).

    Attributes
    ----------
    lower, upper : ndarray, shape (m,)
        Row bounds of this step (absolute coordinates).
    q : ndarray, shape (n,)
        Linear cost (on the slacks only).
    z_ref : ndarray, shape (n,)
        Target trajectory of this step.
    A : scipy.sparse.csc_matrix
        Constraints with this step's grid values (once ``MATRICES`` is built).
    stage : Stage
        How much of this step is built.
    t0, v0, a0, gap0, v_l, a_l, leader, t_rem, v_set
        The step's observation, leader flag, remaining time to arrival and set speed
        (``gap0`` is 0 without a leader: the gap is then free).
    T_h, hs, tk, reach, h, t_end, uniform
        Horizon, stage lengths and end times, acceleration reach of the jerk limit at
        the stage ends, last stage length and end time, whether every stage is one ``dt``.
    vq : float
        Speed of the headway slope (-1 in cruise, NaN: per stage).
    n_track : int
        Stages before the arrival (untracked).
    fast_ok : bool
        The closed form applies: an approach whose arrival is the horizon end.
    param_key : tuple or None
        The parametric path's key of this step, when it applies.
    xl, vl, al : ndarray
        Leader prediction (``BOUNDS``).
    Px, Ax : ndarray
        CSC values of P and A (``MATRICES``).
    lbd, ubd : ndarray
        Bounds in deviation coordinates (``MATRICES``).
    """

    def __init__(self, layout: QpLayout, config: ControllerConfig, options: MpcQpOptions, tg_plan: float,
                 fast_path: bool) -> None:
        self.layout = layout
        self.config = config
        self.options = options
        self.N = N = layout.N
        self.dt = float(config.dt)
        self.tg_plan = tg_plan
        self.fast_enabled = fast_path
        lim = config.limits
        self.a_min, self.a_max = lim.a_min, lim.a_max
        self.jl_const = lim.jerk_is_constant
        self.needs_prev = not self.jl_const
        """Whether :meth:`begin` reads the last plan (the speed-dependent jerk limit's planned speeds)."""
        self.jl0 = float(lim.jerk_values[0])
        self.headway = Headway.from_config(config)
        self.headway_params = self.headway.params
        L = layout
        self._acc, self._jerk, self._tg, self._vset = (L.rows("accel"), L.rows("jerk"), L.rows("time_gap"),
                                                       L.rows("v_set"))
        self._vmin = L.rows("v_min")
        self._gap_dyn = slice(L.r_dyn, L.r_dyn + 3 * N, 3)
        self.P_vals = L.P_vals.copy()
        self.A_vals = L.A_vals.copy()
        self.A = L.A.copy()
        self.lower, self.upper = L.default_bounds()
        self.q = np.zeros(L.n)
        self.z_ref = np.zeros(L.n)
        self.q[L.isg:] = options.slack_lin
        self.P_vals[L.P_s] = 2.0 * options.slack_quad
        self.upper[self._vset] = config.v_set
        if self.jl_const:
            self.lower[self._jerk] = -self.jl0
            self.upper[self._jerk] = self.jl0
        self._grid_cache: dict[float, tuple[FloatArray, FloatArray, FloatArray, float, float]] = {}
        self._Ax_cache: dict[float, FloatArray] = {}
        self.P_cache: dict[tuple[float, int, float], FloatArray] = {}
        """P values by ``(T_h, n_track, vq)`` (compared by identity downstream: a hit is the same array)."""
        T0 = N * self.dt
        self._NT = T0  # N dt: the shortest horizon
        self._regulate_inside, self._slope_step = options.regulate_inside, options.slope_speed_step
        self._dyn_cols = tuple(np.ascontiguousarray(L.dyn_entries[:, j]) for j in range(6))
        self._set_h_values(self._stage_lengths(T0))
        self.A.data[:] = self.A_vals[L.A_order]
        self.A_key = T0
        """Grid key (``T_h``) of the values in :attr:`A`."""
        self.bounds_key: tuple[bool, float] | None = None
        """``(leader, v_set)`` the soft rows' bounds hold."""
        self.acc_plain = False
        self.v_plain = True
        """Whether the speed rows hold the plain ``v >= 0`` (not the relaxed reachable speed)."""
        """Whether the acceleration rows hold the plain limits (not the relaxed reach)."""
        self.stage = Stage.MATRICES
        self.deadline = math.inf
        """``time.perf_counter()`` value by which the step's solve must end (``step_budget``; inf: none)."""
        # The speed floor's loop over the stages compiled (30-40 us in Python on the steps that
        # brake near a stop, where its quick test does not decide), loaded now, not in the loop.
        self._ends = kernels.kernels().stage_end_speeds if options.ipm_compiled and kernels.AVAILABLE else None
        if self._ends is not None:
            self._ends(0.0, -1.0, np.ones(2), np.ones(2), 1.0, np.empty(2))
        # The leader prediction and the rows it sets compiled (numpy's ~10 calls were ~15 us of the
        # steps that build their bounds), loaded now as well.
        self._t_accel = float(options.leader_accel_time)
        self._r_dyn = L.r_dyn
        self._leader_rows = kernels.kernels().leader_rows if options.ipm_compiled and kernels.AVAILABLE else None
        if self._leader_rows is not None:
            self._leader_rows(1.0, -1.0, np.ones(2), 1.0, STOP_TOL, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros(9),
                              np.zeros(7), np.zeros(7), 3)
        self.param_key: tuple[float, int, float, int, float] | None = None
        self.Px: FloatArray = self.P_vals[L.P_order]
        self.Ax: FloatArray = self.A.data.copy()

    # ------------------------------------------------------------ stages

    def begin(self, t0: float, v0: float, a0: float, gap0: float, v_l: float, a_l: float, leader: bool,
              t_rem: float, v_set: float, prev: Any) -> None:
        """Start a step: the grid (``Stage.GRID``); ``prev`` is the last good plan or None."""
        N, NT = self.N, self._NT
        if leader:
            # max(0.0, t_rem), then max(t_rem, N dt) (horizon_length), in the builtins' order
            # (also for -0.0 and NaN), written out: this runs every step.
            t_rem = float(t_rem)
            if not t_rem > 0.0:
                t_rem = 0.0
            if t_rem < NT and self._regulate_inside:
                # The arrival lies inside the fixed N dt horizon: regulate on every stage
                # (t_rem = 0) rather than tracking from the arrival on, whose weights (and so
                # P) would change every step of the last N dt of each approach.
                t_rem = 0.0
            elif t_rem > NT:
                t_rem = round(t_rem / T_QUANTUM) * T_QUANTUM  # the horizon: a cache key (T_QUANTUM)
            T_h = NT if NT > t_rem else t_rem
        else:
            t_rem = 0.0
            T_h = NT
        g = self._grid_cache.get(T_h)
        hs, tk, reach, h, t_end = g if g is not None else self.grid(T_h)
        # The headway S(v, v_l) of Eq. 12 is quadratic in v. The target point of every
        # tracked stage is exact, (v_l, S(v_l, v_l)) in z_ref, and the penalty is on the
        # deviation from the tangent there, gap - S - c (v - v_l). Its slope c =
        # tau_d + v_q / d uses one speed v_q for the whole horizon: the current leader speed
        # rounded to slope_speed_step, so that P (whose refactorisation costs ~30 us) only
        # changes when v_q moves a step; 0 uses each stage's predicted leader speed.
        step = self._slope_step
        if not leader:
            vq = -1.0
        elif step > 0.0:
            vq = round((0.0 if 0.0 > v_l else v_l) / step) * step  # max(v_l, 0.0), written out
        else:
            vq = math.nan  # per stage
        n_track = untracked_stages(tk, t_rem) if leader and t_rem > 0.0 else 0
        self.t0, self.v0, self.a0, self.gap0, self.v_l, self.a_l = t0, v0, a0, gap0, v_l, a_l
        self.leader, self.t_rem, self.v_set, self.prev = leader, t_rem, v_set, prev
        self.T_h, self.hs, self.tk, self.reach, self.h, self.t_end, self.uniform = T_h, hs, tk, reach, h, t_end, \
            h == self.dt
        self.vq, self.n_track = vq, n_track
        self.fast_ok = leader and n_track == N - 1 and self.fast_enabled
        self.param_key = None
        self.stage = _GRID

    def advance(self, stage: Stage) -> None:
        """Build the step up to ``stage``."""
        if self.stage < _BOUNDS <= stage:
            self._bounds()
        if self.stage < _MATRICES <= stage:
            self._matrices()

    def _bounds(self) -> None:
        """Leader prediction, target trajectory and row bounds (``Stage.BOUNDS``)."""
        N, leader = self.N, self.leader
        gap0, v0, a0, hs, tk = self.gap0, self.v0, self.a0, self.hs, self.tk
        zr = self.z_ref
        lb, ub = self.lower, self.upper
        rows = self._leader_rows
        if leader and rows is not None:
            # The prediction and the rows below in one compiled call (the same values bit for bit).
            hw = self.headway
            xl, vl, al = rows(self.v_l, self.a_l, tk, self._t_accel, STOP_TOL, hw.P, hw.tau_d, hw.quad, gap0, v0, a0,
                              zr, lb, ub, self._r_dyn)
        else:
            if leader:
                xl, vl, al = leader_prediction(self.v_l, self.a_l, tk, self._t_accel)
            else:
                xl, vl, al = np.zeros(N + 1), np.full(N + 1, self.v_set), np.zeros(N + 1)
                gap0 = self.gap0 = 0.0  # no leader: the gap state is unconstrained and untracked
            nx = 3 * (N + 1)
            zr[1:nx:3] = vl
            zr[2:nx:3] = al
            if leader:
                zr[3:nx:3] = self.headway.equilibrium(vl[1:])
            else:
                zr[3:nx:3] = 0.0
            zr[0] = gap0
            lb[0:3] = ub[0:3] = (gap0, v0, a0)
            gd = self._gap_dyn
            lb[gd] = ub[gd] = xl[1:] - xl[:-1]
        if self.bounds_key != (leader, self.v_set):
            lb[self._tg] = 0.0 if leader else -np.inf
            ub[self._vset] = self.v_set
            self.bounds_key = (leader, self.v_set)
        reach = self.reach
        jla: FloatArray | None = None
        if not self.jl_const:  # a constant jerk limit is written once (__init__)
            # Jerk limit at the largest planned speed of each stage (previous plan's speeds,
            # else the current speed held).
            prev = self.prev
            vbar = np.interp(self.t0 + tk, prev.t0 + prev.t, prev.v) if prev is not None else np.full(N + 1, v0)
            jla = np.asarray(self.config.limits.jerk_limit(np.maximum(vbar[:-1], vbar[1:])), dtype=float)
            reach = self.reach = np.cumsum(jla * hs)
            lb[self._jerk] = -jla
            ub[self._jerk] = jla
        # Acceleration bounds, relaxed to the reachable set when a0 is already outside
        # (inside, a0 + reach >= a_min and a0 - reach <= a_max: the plain limits).
        inside = self.a_min <= a0 <= self.a_max
        if not (inside and self.acc_plain):
            lb[self._acc] = np.minimum(self.a_min, a0 + reach)
            ub[self._acc] = np.maximum(self.a_max, a0 - reach)
            self.acc_plain = inside
        # Speed rows v_k >= 0, relaxed to the fastest speed reachable at each stage end when even
        # that is negative: braking hard near a stop, the jerk limit cannot undo the deceleration
        # in time and the QP would have no solution (the plant stops at zero speed anyway).
        floor = self.speed_floor(jla)
        if floor is not None:
            lb[self._vmin] = floor
            self.v_plain = False
        elif not self.v_plain:
            lb[self._vmin] = 0.0
            self.v_plain = True
        self.xl, self.vl, self.al = xl, vl, al
        self.stage = Stage.BOUNDS

    def speed_floor(self, jerk_limits: FloatArray | None = None) -> FloatArray | None:
        """The relaxed lower bounds of the speed rows, or None when ``v_k >= 0`` is feasible.

        The fastest speeds any plan can reach at the stage ends come from the largest
        jerk the limits allow (``jerk_limits`` per stage, default the constant limit),
        the acceleration rising to ``a_max``. When one of them is negative (braking hard
        near a stop) ``v_k >= 0`` has no solution and the bounds become ``min(0, v_k)``,
        which that plan meets; otherwise the plain bounds stay. Needs the grid only.
        """
        return speed_floor(self.v0, self.a0, self.hs, self.a_max, self.jl0 if jerk_limits is None else jerk_limits,
                           self.dt if self.uniform else None, self._ends)

    def _matrices(self) -> None:
        """P and A values and the bounds in deviation coordinates (``Stage.MATRICES``)."""
        T_h, hs, vq = self.T_h, self.hs, self.vq
        key = (T_h, self.n_track, vq)
        Px = self.P_cache.get(key) if vq == vq else None
        if Px is None:
            hw = self.headway
            c: FloatArray | float = hw.slope(self.vl[1:]) if vq != vq else hw.slope(vq)
            Px = self._P_values(hs, T_h, self.n_track, self.leader, c)
            if vq == vq:
                if len(self.P_cache) > _CACHE_P:
                    self.P_cache.clear()
                self.P_cache[key] = Px
        Ax = self._Ax_cache.get(T_h)
        if Ax is None:
            if len(self._Ax_cache) > _CACHE_GRIDS:
                self._Ax_cache.clear()
            self._set_h_values(hs)
            Ax = self._Ax_cache[T_h] = self.A_vals[self.layout.A_order]
        if self.A_key != T_h:
            self.A.data[:] = Ax
            self.A_key = T_h
        Azr = self.matvec_A(self.z_ref)
        self.Px, self.Ax = Px, Ax
        self.lbd = self.lower - Azr
        self.ubd = self.upper - Azr
        self.stage = Stage.MATRICES

    # ------------------------------------------------------------ values

    def _stage_lengths(self, T_h: float) -> FloatArray:
        return stage_lengths(T_h, self.N, self.dt, self.options.uniform_stages)

    def grid(self, T_h: float) -> tuple[FloatArray, FloatArray, FloatArray, float, float]:
        """Stage lengths, stage-end times, jerk reach, last stage length and end time of the grid over ``T_h``.

        Cached by ``T_h``.
        """
        g = self._grid_cache.get(T_h)
        if g is None:
            if len(self._grid_cache) > _CACHE_GRIDS:
                self._grid_cache.clear()
            hs = self._stage_lengths(T_h)
            tk = stage_times(hs)
            # Acceleration the jerk limit can change by up to each stage end (constant
            # jerk limit only; a speed-dependent one is evaluated per step).
            reach = self.jl0 * tk[1:] if self.jl_const else np.zeros(self.N)
            g = (hs, tk, reach, float(hs[-1]), float(tk[-1]))
            self._grid_cache[T_h] = g
        return g

    def _set_h_values(self, hs: FloatArray) -> None:
        """Write the stage-length-dependent dynamics coefficients into the A values."""
        h2, h3 = hs * hs / 2.0, hs**3 / 6.0
        c0, c1, c2, c3, c4, c5 = self._dyn_cols  # the columns of dyn_entries (no (N, 6) block built)
        A = self.A_vals
        A[c0] = hs
        A[c1] = h2
        A[c2] = h3
        A[c3] = A[c5] = -hs
        A[c4] = -h2

    def _P_values(self, hs: FloatArray, T_h: float, n_track: int, leader: bool,
                  c: FloatArray | float) -> FloatArray:
        """CSC values of P for a grid, the number of untracked stages and the headway slope."""
        o, N, L = self.options, self.N, self.layout
        if leader:
            # The first n_track stages (before the arrival) untracked: zero weights.
            ws, wv, wa = o.w_gap * hs, o.w_v * hs, o.w_a * hs
            untracked = max(n_track, 0)
            ws[:untracked] = wv[:untracked] = wa[:untracked] = 0.0
            # Terminal weights: terminal_gain times the minimum-jerk stiffness of the horizon
            # (common.horizon.terminal_stiffness). Once the arrival lies inside the horizon
            # the stage weights already regulate to the target; the full terminal gain would
            # then demand the target at the horizon end whatever the limits allow, and OSQP
            # needs 1e4+ iterations on such conflicts (measured: leader braking at -3 m/s^2
            # from 27 m at 20 m/s).
            K = o.terminal_gain if n_track == N - 1 else o.terminal_gain_reg
            kg, kv, ka = terminal_stiffness(T_h, K)
            ws[-1] += kg
            wv[-1] += kv
            wa[-1] += ka
        else:
            ws = np.zeros(N)
            wv = o.w_cruise_v * hs
            wa = o.w_cruise_a * hs
            c = 0.0
        Pv = self.P_vals
        Pv[L.P_u] = 2.0 * o.w_u * hs
        Pv[L.P_aa] = 2.0 * wa
        Pv[L.P_gg] = 2.0 * ws
        Pv[L.P_gv] = -2.0 * ws * c
        Pv[L.P_vv] = 2.0 * (ws * c * c + wv)
        return Pv[L.P_order]

    def matvec_A(self, x: FloatArray) -> FloatArray:
        """``A @ x`` with the current values (scipy's kernel, without its ~6 us of dispatch)."""
        A = self.A
        if _csc_matvec is None:  # pragma: no cover - older/newer scipy layout
            return np.asarray(A @ x, dtype=float)
        m, n = self.layout.m, self.layout.n
        out = np.zeros(m)
        _csc_matvec(m, n, A.indptr, A.indices, A.data, x, out)
        return out

    def P_matrix(self, Px: FloatArray | None = None) -> sp.csc_matrix:
        """The upper triangle of P with values ``Px`` (default: the last step's), as CSC."""
        P = self.layout.P
        return sp.csc_matrix((self.Px if Px is None else Px, P.indices, P.indptr), shape=P.shape)

    @property
    def P(self) -> sp.csc_matrix:
        """The full symmetric P of the last step that built its matrices (``MATRICES``)."""
        U = self.P_matrix()
        return (U + sp.triu(U, 1, format="csc").T).tocsc()
