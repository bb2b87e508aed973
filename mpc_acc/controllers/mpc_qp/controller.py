r"""Minimum-jerk MPC as a sparse QP (OSQP direct, or any qpsolvers backend).

Every control step the controller replans the follower's motion over a
time-scaled horizon and commands the first planned jerk.

Formulation
-----------
Variables are the stage states ``(gap_k, v_k, a_k)``, ``k = 0..N``, the jerks
``u_k`` held over stage ``k`` (``k = 0..N-1``) and two slack vectors (time gap,
set speed) for ``k = 1..N``. The dynamics are equality rows of the exact
zero-order-hold triple integrator over a stage of length ``h``::

    v+ = v + a h + u h^2/2,   a+ = a + u h,
    gap+ = gap + (x_l,k+1 - x_l,k) - (v h + a h^2/2 + u h^3/6)

with the leader predicted at constant acceleration from the observation,
stopping at zero speed and accelerating for at most ``leader_accel_time``
(exact piecewise kinematics; an unbounded ``a_l > 0`` over a 50 s horizon
predicts 180 m/s and OSQP then fails to converge, measured on us06).

The horizon spans ``T_h = max(T_rem, N dt)``: the first stage is one control
step ``dt`` (so ``u_0`` is exactly what is applied) and the other ``N - 1``
stages share ``T_h - dt`` equally (``uniform_stages = 1``: ``N`` equal stages),
where ``T_rem`` is the remaining time to the planned arrival
(``tf = p L / dv`` fixed at engagement, or recomputed every step with
``config.arrival == "replan"``). Only matrix *values* depend on ``h``, so
OSQP is set up once; each step updates the bounds, updates P or A only when
their values changed (never in steady following behind a constant-speed
leader: the grid is then fixed at ``N`` steps of ``dt``), and warm-starts
primal and dual from the last solution, advanced by one stage on that grid.

Cost: ``sum_k w_u u_k^2 h`` (the minimum-jerk cost) plus tracking of the
target following state ``gap = S(v, v_l)``, ``v = v_l``, ``a = a_l`` at the
stage ends with ``t_k >= T_rem`` (stage weights times ``h``) and at the
terminal stage (large weights while the arrival is the horizon end,
``terminal_gain``; small once it lies inside, ``terminal_gain_reg``). The
headway ``S`` of Eq. 12 is quadratic in ``v``; the target point of each
tracked stage is exact, ``(v_l, S(v_l, v_l))``, and the penalty is on the
deviation from the tangent there, with one slope for the horizon from the
leader speed rounded to ``slope_speed_step`` (so P rarely changes).

Constraints: ``a_min <= a_k <= a_max`` (relaxed to what the jerk limit can
reach when the current acceleration is already outside), ``|u_k| <=
jerk_limit(v)`` at the largest planned speed of the stage, ``v_k >= 0``
(hard); ``gap_k - (time_gap + time_gap_margin) v_k >= -s_k`` and
``v_k <= v_set + sigma_k`` (soft, linear + quadratic penalties). The margin
keeps the realised time gap at or above the profile's despite the soft
constraint and replanning (without it: 0.9986 s on sine_leader).

No reaching time
    When ``dv <= 0`` (leader not slower) or ``L <= 0`` (already inside the
    target headway) no reaching time exists; the controller then plans with
    ``T_rem = 0``: pure regulation to the target state with the stage weights
    on every stage. This is defined and NaN-free.

Free cruise
    Without a leader (``gap`` infinite or beyond ``config.detection_range``)
    every stage tracks ``v_set`` and ``a = 0``.

Missing leader
    A NaN gap (or non-finite leader speed/acceleration with a finite gap) is
    "sensor gave nothing": the last valid leader is predicted forward (its
    constant-acceleration-to-stop model, with the follower's odometry) for up
    to ``hold_steps`` steps; after that the controller cruises without
    accelerating (set speed capped at the speed when the leader was lost)
    until the sensor reports again.

Fallback
    When the solver fails, raises or returns non-finite values the command
    comes from the previous plan shifted by the elapsed time (if it is less
    than ``N`` steps old), else from a bounded braking law. ``failures`` and
    ``fallbacks`` count these events; :meth:`MpcQpController.step` never
    raises for a solver problem and never returns NaN.

Solve order
    Every answer is the QP's optimum, whichever path gives it: the closed form of
    the approach (``fast_path``, certified analytically), else, in steady
    following, the parametric form of a recurring banded solve (``parametric``:
    one 9-column mat-vec, :mod:`~mpc_acc.controllers.mpc_qp.parametric`), else the
    banded exact solve of the guessed active set (``banded``), else the cached
    general KKT factorisation (``kkt_cache``), else OSQP (polished; re-solved
    tighter when polishing fails). The first four are exact to rounding and
    accept a candidate only when it satisfies the QP's optimality conditions.

Options (``config.options``)
----------------------------
``w_u`` (1), ``w_gap``/``w_v``/``w_a`` stage weights (1, 1, 1, times the stage
length), ``terminal_gain`` (1e4: terminal weights are this times the
minimum-jerk stiffness 720/T^5, 192/T^3, 9/T of the horizon T, while the
arrival is the horizon end), ``terminal_gain_reg`` (10: the same once the
arrival lies inside the horizon), ``w_cruise_v``/``w_cruise_a`` (1, 1),
``slack_lin``/``slack_quad`` (1, 1), ``time_gap_margin`` (0.05 s added to the
profile's time gap in the plan; none for a profile without time gap),
``slope_speed_step`` (1 m/s; 0: slope from each stage's leader speed),
``leader_accel_time`` (3 s), ``regulate_inside`` (1: once the arrival is
within the ``N dt`` horizon, regulate on every stage instead of tracking from
the arrival on; keeps P fixed, leaves the quintic by ~0.02 m/s in the last
``N dt``; 0 follows the quintic to 0.001 m/s), ``kkt_cache`` (1: exact solve
with the cached KKT factorisation of the last active set while P and A stay
the same and it remains optimal; OSQP otherwise), ``banded`` (1: first an exact
solve of the KKT system of the last active set of the acceleration, speed and jerk
bounds, ordered stage by stage so that it is banded; LAPACK's gbtrf factorises it in
time linear in N, the factors are kept while the grid, P and the active set stay the
same (a step of steady following is then two banded triangular solves), and up to
``banded_iter`` (6) primal-dual active-set updates follow a rejected candidate; accepted
only if it is the QP's optimum; counted by ``banded_hits``), ``parametric`` (1: when the
same banded system (grid, P, bounds, active set) has answered two steps in a row and the
leader prediction is linear in the observation (no stop inside the horizon), its solution,
constraint rows, dual and optimality conditions are kept as a matrix times the nine
numbers ``(1, gap0, v0, a0, v_l, a_l, v_l^2, v_l a_l, a_l^2)``; a step is then one
mat-vec and one maximum, accepted only if every optimality check holds; counted by
``param_hits``; needs ``banded`` and a jerk limit that does not depend on speed, whose
bounds would otherwise move every step), ``fast_path`` (1: during
an approach, when the arrival is the horizon end, the closed-form optimum of the
terminal regulator, :mod:`~mpc_acc.controllers.mpc_qp.fastpath`, is used without any solver
whenever its certificate shows that no inequality binds; it is then the QP's optimum;
counted by ``closed_form_hits``; OSQP backend only, so that the qpsolvers backends
always solve the QP), ``t_arrival_max`` (60 s,
cap on ``T_rem``), ``reengage_dv`` (0.5 m/s: an approach, first or after an
arrival, needs this relative speed; smaller residuals are left to the
regulation), ``hold_steps`` (5), ``uniform_stages`` (0: the first stage is
one control step ``dt``, the other N-1 share the rest of the horizon).

OSQP: ``eps`` (1e-2, ADMM tolerance of the warm-started instance before
polishing; polishing makes the result exact for the detected active set),
``polish`` (1), ``polish_refine_iter`` (3, OSQP's default: one pass left
3e-4 in the initial-state rows of polished regulation QPs at N = 10, 2e-2 m/s^3 in
the first jerk; three leave 4e-5 m in the OSQP-only approach plans, which the
closed form and the banded solve answer exactly by default), ``eps_retry`` (1e-6, re-solve
when polishing fails; the eps-accurate point is kept should that not converge and
not reduce the residuals),
``osqp_scaling`` (1 Ruiz pass for the fast instance; the robust one, used for
cold starts and when the fast one fails, has 10 and eps <= 1e-3),
``max_iter`` (20000), ``rho`` (0.1), ``sigma`` (1e-6), ``alpha`` (1.6),
``adaptive_rho`` (1), ``adaptive_rho_interval`` (0: OSQP's automatic),
``check_termination`` (5). ``shield`` is left to ``make_controller``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg.lapack import dgbtrf as _dgbtrf
from scipy.linalg.lapack import dgbtrs as _dgbtrs

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import braking_jerk, clip_jerk
from mpc_acc.controllers.mpc_qp import parametric
from mpc_acc.controllers.mpc_qp.fastpath import certify, terminal_regulator, terminal_weights
from mpc_acc.errors import ParameterError

__all__ = ["MpcQpController", "Plan", "leader_prediction"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

try:  # scipy's compiled CSC mat-vec kernel (private, stable for years); see _matvec_A
    from scipy.sparse._sparsetools import csc_matvec as _csc_matvec
except ImportError:  # pragma: no cover
    _csc_matvec = None

_BANDED = "solved (banded KKT)"
_PARAMETRIC = "solved (parametric KKT)"

# Options of other layers that may share ``config.options``: the safety shield of
# make_controller and the driver-model parameters every scenario file supplies.
_FOREIGN_OPTIONS = frozenset({"shield", "gm", "helly", "idm"})

# Fallback braking law when the profile has no finite limit ("none").

# OSQP settings of the cold qpsolvers backend (``solver = "osqp-qpsolvers"``); see _solve_qpsolvers.
_QPSOLVERS_OSQP: dict[str, Any] = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 1_000_000, "polishing": True,
                                   "polish_refine_iter": 10, "sigma": 1e-9, "scaling": 1}

_DEFAULTS: dict[str, float] = {
    "w_u": 1.0,
    "w_gap": 1.0,
    "w_v": 1.0,
    "w_a": 1.0,
    "terminal_gain": 1e4,
    "terminal_gain_reg": 10.0,
    "w_cruise_v": 1.0,
    "w_cruise_a": 1.0,
    "slack_lin": 1.0,
    "slack_quad": 1.0,
    "t_arrival_max": 60.0,
    "reengage_dv": 0.5,
    "hold_steps": 5,
    "time_gap_margin": 0.05,
    "slope_speed_step": 1.0,
    "leader_accel_time": 3.0,
    "eps": 1e-2,
    "eps_retry": 1e-6,
    "osqp_scaling": 1,
    "max_iter": 20000,
    "polish": 1.0,
    "uniform_stages": 0.0,
    "rho": 0.1,
    "sigma": 1e-6,
    "alpha": 1.6,
    "adaptive_rho": 1.0,
    "adaptive_rho_interval": 0.0,
    "check_termination": 5.0,
    "polish_refine_iter": 3.0,
    "kkt_cache": 1.0,
    "banded": 1.0,
    "banded_iter": 6.0,
    "fast_path": 1.0,
    "parametric": 1.0,
    "regulate_inside": 1.0,
}


@dataclass(frozen=True)
class Plan:
    """One open-loop plan of the QP.

    Attributes
    ----------
    t : ndarray, shape (N+1,)
        Stage-end times relative to the observation [s].
    gap, v, a : ndarray, shape (N+1,)
        Planned gap [m], speed [m/s] and acceleration [m/s^2].
    jerk : ndarray, shape (N,)
        Planned jerk per stage [m/s^3].
    v_l, a_l : ndarray, shape (N+1,)
        Predicted leader speed and acceleration.
    h : ndarray, shape (N,)
        Stage lengths [s].
    t0 : float
        Absolute time of the observation [s].
    t_rem : float
        Remaining time to the planned arrival used by this plan [s].
    mode : str
        ``"follow"`` or ``"cruise"``.
    status : str
        Solver status text.
    ok : bool
        Whether the solver succeeded and the solution is finite.
    iterations : int or None
        Solver iterations (summed over instances and retries) when known.
    solve_time_s : float
        Time spent in the solver calls [s].
    headway_params : tuple of float
        ``(P, tau_d, d, d_l)`` of Eq. 12, for :attr:`headway`.
    """

    t: FloatArray
    gap: FloatArray
    v: FloatArray
    a: FloatArray
    jerk: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    h: FloatArray
    t0: float
    t_rem: float
    mode: str
    status: str
    ok: bool
    iterations: int | None
    solve_time_s: float
    headway_params: tuple[float, float, float, float]

    @property
    def headway(self) -> FloatArray:
        """Exact Eq. 12 headway ``S(v_k, v_l,k)`` at the planned speeds [m], shape (N+1,)."""
        P, tau_d, d, d_l = self.headway_params
        v, vl = self.v, self.v_l
        return P + tau_d * v + v * v / (2.0 * d) - vl * vl / (2.0 * d_l)


def leader_prediction(
    v_l: float, a_l: float, t: FloatArray, t_accel: float = math.inf
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leader displacement, speed and acceleration at times ``t``.

    Constant acceleration ``a_l`` from speed ``v_l``; a braking leader stops
    at zero speed and stays there; an accelerating one keeps accelerating for
    at most ``t_accel`` and then holds its speed.

    Parameters
    ----------
    v_l, a_l : float
        Leader speed [m/s] and acceleration [m/s^2] now.
    t : ndarray
        Times from now [s], non-negative.
    t_accel : float, optional
        Longest predicted acceleration phase [s] (``a_l > 0`` only).

    Returns
    -------
    x, v, a : ndarray
        Displacement from now [m], speed [m/s], acceleration [m/s^2].
    """
    v0 = max(v_l, 0.0)
    if a_l == 0.0:
        return v0 * t, np.full_like(t, v0), np.zeros_like(t)
    t_end = float(t.max()) if t.size else 0.0
    if (a_l > 0.0 and t_end < t_accel) or (a_l < 0.0 and t_end < v0 / -a_l - 1e-9):
        # No change of phase within t: plain constant acceleration.
        return v0 * t + 0.5 * a_l * t * t, v0 + a_l * t, np.full_like(t, a_l)
    if a_l > 0.0:
        ta = np.minimum(t, t_accel)
        moving = t < t_accel
        return (v0 * t + a_l * ta * (t - 0.5 * ta), v0 + a_l * ta, np.where(moving, a_l, 0.0))
    t_stop = v0 / -a_l
    ts = np.minimum(t, t_stop)
    # A time within 1 ns of the stop counts as stopped (here and in the test above): stage-end
    # times are cumulative sums of the stage lengths, and at 10 Hz the stop falls on a stage
    # end every step of the leader's last N dt of braking. Whether the sum rounded below
    # t_stop (target a = a_l at v = 0) or not (a = 0) changed the first jerk by 1.2 m/s^3
    # (stop_and_go, N = 10, t = 14 s).
    moving = t < t_stop - 1e-9
    x = v0 * ts + 0.5 * a_l * ts * ts
    v = np.where(moving, v0 + a_l * ts, 0.0)
    a = np.where(moving, a_l, 0.0)
    return x, v, a


class _Triplets:
    """Builder of a sparse matrix whose structure is fixed and values change.

    Entries are appended as (row, col, value); :meth:`finish` sorts them into
    CSC order once, and :meth:`data` maps the (possibly updated) value vector
    to the CSC data array. Explicit zeros are kept so that the sparsity
    pattern never changes (OSQP's ``update(Px=, Ax=)`` needs that).
    """

    def __init__(self) -> None:
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.vals: list[float] = []

    def add(self, r: int, c: int, v: float = 0.0) -> int:
        self.rows.append(r)
        self.cols.append(c)
        self.vals.append(v)
        return len(self.vals) - 1

    def finish(self, shape: tuple[int, int]) -> tuple[sp.csc_matrix, IntArray, FloatArray]:
        rows = np.asarray(self.rows, dtype=np.intp)
        cols = np.asarray(self.cols, dtype=np.intp)
        order = np.lexsort((rows, cols))
        indptr = np.zeros(shape[1] + 1, dtype=np.intp)
        np.add.at(indptr, cols + 1, 1)
        indptr = np.cumsum(indptr)
        vals = np.asarray(self.vals, dtype=float)
        mat = sp.csc_matrix((vals[order], rows[order], indptr), shape=shape)
        return mat, order, vals


@dataclass(frozen=True)
class _Banded:
    """Layout of a stage-ordered banded KKT system (see ``MpcQpController._banded_layout``).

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


def _lazy_solution(store: str) -> Any:
    """A property for the last solution's primal or dual, built on first use after a parametric step."""

    def get(self: MpcQpController) -> FloatArray | None:
        self._materialise()
        return getattr(self, store)

    def put(self: MpcQpController, value: FloatArray | None) -> None:
        self._materialise()
        setattr(self, store, value)

    return property(get, put)


class MpcQpController(Controller):
    """Receding-horizon minimum-jerk ACC solved as a sparse QP.

    Parameters
    ----------
    config : ControllerConfig
        ``config.solver`` is ``"osqp"`` (OSQP used directly, set up once) or a
        :data:`qpsolvers.available_solvers` name (``"clarabel"``, ``"daqp"``,
        ``"proxqp"``, ...); ``"osqp-qpsolvers"`` is OSQP through qpsolvers.
        See the module docstring for ``config.options``.

    Raises
    ------
    ParameterError
        If the solver is unknown or not installed, or an option is invalid.

    Attributes
    ----------
    failures : int
        Steps on which the solver failed (status, exception, non-finite).
    fallbacks : int
        Steps whose command came from a fallback.
    closed_form_hits : int
        Plans given by the closed-form fast path (no solver call).
    kkt_hits : int
        Solves answered by the cached KKT factorisation (no OSQP call).
    banded_hits : int
        Solves answered by the banded KKT solve (no OSQP call).
    param_hits : int
        Solves answered by the parametric form of a recurring banded solve.
    """

    name = "mpc-qp"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self.failures = 0
        self.fallbacks = 0
        opts = dict(_DEFAULTS)
        # Those belong to make_controller's safety wrapper and the driver models.
        own = {k: v for k, v in config.options.items() if k not in _FOREIGN_OPTIONS}
        unknown = sorted(set(own) - set(_DEFAULTS))
        if unknown:
            raise ParameterError(
                f"controller.options {unknown} unknown for mpc-qp (allowed: {', '.join(sorted(_DEFAULTS))})"
            )
        for key, val in own.items():
            if isinstance(val, bool):
                val = float(val)
            if not isinstance(val, (int, float)) or not math.isfinite(val) or val < 0.0:
                raise ParameterError(f"controller.options.{key} = {val!r} out of range (allowed: finite >= 0)")
            opts[key] = float(val)
        self._opt = opts
        self._backend, self._qp_name = self._resolve_solver(config.solver)
        lim = config.limits
        self._tg = float(lim.time_gap)
        # The planned time gap: the profile's plus a margin, so that the soft constraint's
        # few-centimetre sloppiness (and the replanning drift) never breaches the profile.
        # A profile without a time gap ("none") gets no margin either.
        self._tg_plan = self._tg + opts["time_gap_margin"] if self._tg > 0.0 else 0.0
        self._jl_const = lim.jerk_is_constant
        self._S_params = (float(config.P), float(config.tau_d), float(config.d), float(config.d_l))
        self._S_quad = 0.5 / float(config.d) - 0.5 / float(config.d_l)  # v_l^2 coefficient of S(v_l, v_l)
        self._jl0 = float(lim.jerk_values[0])
        self._build()
        self.reset_state()

    # ------------------------------------------------------------------ setup

    @staticmethod
    def _resolve_solver(name: str) -> tuple[str, str]:
        """Map ``config.solver`` to (backend kind, qpsolvers name)."""
        import qpsolvers

        avail = list(qpsolvers.available_solvers)
        if name == "osqp":
            try:
                import osqp  # noqa: F401
            except ImportError:  # pragma: no cover - osqp is a dependency
                raise ParameterError(
                    f"controller.solver = 'osqp' is not installed (available via qpsolvers: {avail})"
                ) from None
            return "osqp", "osqp"
        qp_name = "osqp" if name == "osqp-qpsolvers" else name
        if qp_name not in avail:
            raise ParameterError(
                f"controller.solver = {name!r} unknown or not installed "
                f"(allowed: 'osqp', 'osqp-qpsolvers' or one of qpsolvers.available_solvers = {avail})"
            )
        return "qpsolvers", qp_name

    def _build(self) -> None:
        """Build the fixed sparsity of P and A and set OSQP up once."""
        N = self.config.horizon
        self._N = N
        nx = 3 * (N + 1)
        iu = nx
        isg = iu + N
        isv = isg + N
        n = isv + N
        self._n = n
        self._iu, self._isg, self._isv = iu, isg, isv
        k1 = range(1, N + 1)
        self._ig_idx = 3 * np.arange(N + 1)
        self._iv_idx = self._ig_idx + 1
        self._ia_idx = self._ig_idx + 2

        # Cost (upper triangle). Per stage k = 1..N: (g,g), (g,v), (v,v), (a,a).
        Pt = _Triplets()
        self._P_u = np.array([Pt.add(iu + k, iu + k) for k in range(N)])
        self._P_gg = np.array([Pt.add(3 * k, 3 * k) for k in k1])
        self._P_gv = np.array([Pt.add(3 * k, 3 * k + 1) for k in k1])
        self._P_vv = np.array([Pt.add(3 * k + 1, 3 * k + 1) for k in k1])
        self._P_aa = np.array([Pt.add(3 * k + 2, 3 * k + 2) for k in k1])
        self._P_s = np.array([Pt.add(isg + j, isg + j) for j in range(2 * N)])
        self._P, self._P_order, self._P_vals = Pt.finish((n, n))

        # Constraints.
        At = _Triplets()
        r = 0
        for i in range(3):  # initial state
            At.add(r + i, i, 1.0)
        r += 3
        self._r_dyn = r
        dyn_h: list[int] = []  # entries proportional to h, h^2/2, h^3/6 etc.
        for k in range(N):
            g0, v0, a0, g1, v1, a1, u = 3 * k, 3 * k + 1, 3 * k + 2, 3 * k + 3, 3 * k + 4, 3 * k + 5, iu + k
            At.add(r, g1, 1.0)
            At.add(r, g0, -1.0)
            dyn_h += [At.add(r, v0), At.add(r, a0), At.add(r, u)]
            At.add(r + 1, v1, 1.0)
            At.add(r + 1, v0, -1.0)
            dyn_h += [At.add(r + 1, a0), At.add(r + 1, u)]
            At.add(r + 2, a1, 1.0)
            At.add(r + 2, a0, -1.0)
            dyn_h += [At.add(r + 2, u)]
            r += 3
        self._A_dyn = np.array(dyn_h, dtype=np.intp).reshape(N, 6)
        self._r_acc = r
        for k in k1:
            At.add(r, 3 * k + 2, 1.0)
            r += 1
        self._r_vpos = r
        for k in k1:
            At.add(r, 3 * k + 1, 1.0)
            r += 1
        self._r_jerk = r
        for k in range(N):
            At.add(r, iu + k, 1.0)
            r += 1
        self._r_tg = r
        for j, k in enumerate(k1):
            At.add(r, 3 * k, 1.0)
            At.add(r, 3 * k + 1, -self._tg_plan)
            At.add(r, isg + j, 1.0)
            r += 1
        self._r_vset = r
        for j, k in enumerate(k1):
            At.add(r, 3 * k + 1, 1.0)
            At.add(r, isv + j, -1.0)
            r += 1
        self._r_slack = r
        for j in range(2 * N):
            At.add(r, isg + j, 1.0)
            r += 1
        self._m = r
        self._A, self._A_order, self._A_vals = At.finish((r, n))
        self._banded_setup()

        # One-stage shift of a plan on the uniform grid (every stage one dt): the warm start
        # of the next step is the last solution advanced by one stage (last stage repeated),
        # primal and dual. Without it each step starts from a plan one dt out of phase and
        # OSQP needs ~2x the iterations (measured on sine_leader).
        def shift(block: int, start: int, count: int) -> IntArray:
            idx = np.arange(count)
            nxt = np.minimum(idx + 1, count - 1)
            return (start + (nxt[:, None] * block + np.arange(block)[None, :])).ravel()

        self._perm_x = np.concatenate([
            shift(3, 0, N + 1), shift(1, iu, N), shift(1, isg, N), shift(1, isv, N)])
        self._perm_y = np.concatenate([
            np.arange(3), shift(3, self._r_dyn, N), *(shift(1, r0, N) for r0 in (
                self._r_acc, self._r_vpos, self._r_jerk, self._r_tg, self._r_vset, self._r_slack,
                self._r_slack + N))])
        assert self._perm_x.size == n and self._perm_y.size == r

        self._l = np.zeros(r)
        self._u = np.zeros(r)
        self._q = np.zeros(n)
        self._zr = np.zeros(n)
        self._zy_lazy: tuple[parametric.ParametricMap, FloatArray, FloatArray] | None = None
        self._zp_store: FloatArray | None = None
        self._yp_store: FloatArray | None = None
        self._zp_t0 = math.nan  # observation time and grid kind of _z_prev
        self._zp_uniform = False
        self._grid_cache: dict[float, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._Ax_cache: dict[float, FloatArray] = {}
        self._P_cache: dict[tuple[float, int, float], FloatArray] = {}
        # Cached KKT factorisation: (A key, Px, rows, lower, upper, LU) and the (A key, Px)
        # of the last solve; see _kkt_try.
        self._kkt: tuple[Any, ...] | None = None
        self._kkt_stable: tuple[float, FloatArray] | None = None
        self.kkt_hits = 0
        self.banded_hits = 0
        # gbtrf factors of the banded KKT systems last used: (grid key, Px, active set, LU, pivots).
        self._bfac: list[tuple[float, FloatArray, bytes, FloatArray, Any]] = []
        # Active bounds (lower, upper) of the last solution when the banded path found it.
        self._bset: tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]] | None = None
        self._bset_empty = (np.zeros(3 * N, dtype=bool), np.zeros(3 * N, dtype=bool))
        self.closed_form_hits = 0
        # Parametric maps of recurring banded solves (parametric.py), the most recent last,
        # and the (key, P, active set) of the last banded solve that could have one.
        # A speed-dependent jerk limit moves the jerk bounds every step: no map then.
        self._param_on = bool(self._backend == "osqp" and self._opt["banded"] and self._opt["parametric"]
                              and self._jl_const)
        self._pmaps: list[parametric.ParametricMap] = []
        self._param_seen: tuple[Any, ...] | None = None
        self.param_hits = 0
        # Two OSQP instances, both set up here once: a fast one (one Ruiz pass, used for
        # warm-started steps) and a robust one (OSQP's default 10 passes, used for cold
        # starts and as a retry). Measured cold first plan: ~400-1300 iterations with 10
        # passes, 1000-8000 with one; warm steps: 15 iterations either way, but the per-step
        # matrix update (re-scaling + refactorisation) costs ~90 us with 10 passes.
        self._solvers: list[Any] = []
        self._A_set: list[float] = []  # grid key (T_h) of the A values each instance holds
        self._P_set: list[FloatArray] = []  # P values each instance holds
        self._eps_set: list[float] = []  # ADMM tolerance of each polishing instance
        T0 = self._N * self.config.dt
        self._set_h_values(self._stage_lengths(T0))
        self._A.data[:] = self._A_vals[self._A_order]
        self._A_key = T0
        self._set_default_bounds()
        self._bounds_key: tuple[bool, float] | None = None  # (leader, v_set) the soft rows' bounds hold
        self._acc_plain = False  # the acceleration rows hold the plain limits
        self._osqp_inf = 1e30
        if self._backend == "osqp":
            import osqp

            P = sp.csc_matrix((self._P_vals[self._P_order], self._P.indices, self._P.indptr), shape=self._P.shape)
            A = sp.csc_matrix((self._A_vals[self._A_order], self._A.indices, self._A.indptr), shape=self._A.shape)
            o = self._opt
            # (Ruiz passes, eps, polishing) of the fast and the robust instance.
            for scaling, eps, polish in ((int(o["osqp_scaling"]), o["eps"], bool(o["polish"])),
                                         (10, min(o["eps"], 1e-3), True)):
                solver = osqp.OSQP()
                solver.setup(
                    P, self._q, A, self._l, self._u,
                    # Loose ADMM tolerance + polishing: polishing solves the KKT system of
                    # the detected active set exactly, so a polished solution is exact
                    # (~1e-10) after ~15 warm-started iterations; when polishing fails the
                    # step is re-solved at eps_retry. Termination is checked every 5
                    # iterations (default 25) because warm steps converge in ~15.
                    eps_abs=eps, eps_rel=eps, max_iter=int(o["max_iter"]), polishing=polish,
                    warm_starting=True, verbose=False, check_termination=int(self._opt["check_termination"]),
                    scaling=scaling, rho=self._opt["rho"], sigma=self._opt["sigma"], alpha=self._opt["alpha"],
                    adaptive_rho=bool(self._opt["adaptive_rho"]),
                    adaptive_rho_interval=int(self._opt["adaptive_rho_interval"]),
                    polish_refine_iter=int(o["polish_refine_iter"]),
                )
                self._solvers.append(solver)
                self._eps_set.append(eps if polish else 0.0)  # 0: no polishing, no retry
                self._A_set.append(T0)
                self._P_set.append(P.data.copy())
                self._osqp_inf = float(solver.constant("OSQP_INFTY"))

    def _set_h_values(self, hs: FloatArray) -> None:
        """Write the stage-length-dependent dynamics coefficients into the A values."""
        h2, h3 = hs * hs / 2.0, hs**3 / 6.0
        self._A_vals[self._A_dyn] = np.column_stack([hs, h2, h3, -hs, -h2, -hs])

    def _stage_lengths(self, T_h: float) -> FloatArray:
        """Stage lengths over a horizon ``T_h >= N dt``.

        The first stage is one control step, the others share the rest equally, so the
        commanded ``u_0`` is exactly the jerk the plan assumes over the applied step. With
        N equal stages of ``T_h / N`` the stage-mean jerk ``u_0`` is applied over only the
        first ``dt`` and the closed loop leads the quintic by ``(h - dt) / 2`` (measured on
        the paper's approach: 0.43 m gap, 0.034 m/s speed error against 0.01 m and
        0.001 m/s with this grid). ``uniform_stages = 1`` restores equal stages.
        """
        N, dt = self._N, self.config.dt
        if self._opt["uniform_stages"]:
            return np.full(N, T_h / N)
        hs = np.full(N, (T_h - dt) / (N - 1))
        hs[0] = dt
        return hs

    def _set_default_bounds(self) -> None:
        """Bounds that do not depend on the step."""
        N = self._N
        self._l[self._r_vpos:self._r_vpos + N] = 0.0
        self._u[self._r_vpos:self._r_vpos + N] = np.inf
        self._l[self._r_slack:self._r_slack + 2 * N] = 0.0
        self._u[self._r_slack:self._r_slack + 2 * N] = np.inf
        self._u[self._r_tg:self._r_tg + N] = np.inf
        self._l[self._r_vset:self._r_vset + N] = -np.inf
        self._u[self._r_vset:self._r_vset + N] = self.config.v_set
        self._q[self._isg:] = self._opt["slack_lin"]
        if self._jl_const:
            self._l[self._r_jerk:self._r_jerk + N] = -self._jl0
            self._u[self._r_jerk:self._r_jerk + N] = self._jl0
        self._P_vals[self._P_s] = 2.0 * self._opt["slack_quad"]

    # -------------------------------------------------------------- interface

    def reset_state(self) -> None:
        """Forget the approach, the last plan and the held leader."""
        self._t_arr: float | None = None
        self._last_plan: Plan | None = None
        self._last_plan_step = 0
        self._step_no = 0
        self._odo = 0.0
        self._last_obs: Observation | None = None
        self._leader_ref: tuple[float, float, float, float, float] | None = None  # t, gap, v_l, a_l, odo
        self._missing = 0
        self._lost_speed: float | None = None

    def reset(self, obs: Observation) -> None:
        """Start a new run from the first observation (counters start again at zero)."""
        self.reset_state()
        self._last_obs = obs
        self.failures = 0
        self.fallbacks = 0

    def _jerk_limit(self, v: FloatArray) -> FloatArray:
        if self._jl_const:
            return np.full_like(v, self._jl0)
        return np.asarray(self.config.limits.jerk_limit(v), dtype=float)

    def _reaching_time(self, v: float, gap: float, v_l: float) -> float:
        """``p L / dv`` capped at ``t_arrival_max``, or 0 when undefined (dv <= 0 or L <= 0)."""
        dv = v - v_l
        L = gap - self.config.headway(v_l, v_l)
        if dv > 0.0 and L > 0.0:
            return min(self.config.p * L / dv, self._opt["t_arrival_max"])
        return 0.0

    def plan(self, obs: Observation, t_rem: float | None = None) -> Plan:
        """Build and solve the open-loop QP for one observation.

        Does not change the controller's closed-loop state (approach, last
        plan, counters); only the solver's warm start is affected.

        Parameters
        ----------
        obs : Observation
            The observation; a leader beyond ``detection_range`` or with a
            non-finite gap means free cruise.
        t_rem : float, optional
            Remaining time to arrival [s]; by default ``p L / dv`` as at
            engagement (0 when no reaching time exists).

        Returns
        -------
        Plan
        """
        leader = obs.has_leader and obs.gap <= self.config.detection_range
        if leader and t_rem is None:
            t_rem = self._reaching_time(obs.v, obs.gap, obs.v_l)
        return self._plan(obs.t, obs.v, obs.a, obs.gap, obs.v_l, obs.a_l, leader, t_rem or 0.0,
                          self.config.v_set, None)

    # ------------------------------------------------------------------ core

    def _grid(self, T_h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Stage lengths, stage-end times and jerk reach of the grid over ``T_h``.

        Cached by ``T_h``: after an arrival the horizon is always ``N dt``, so the
        grid and everything derived from it are computed once.
        """
        g = self._grid_cache.get(T_h)
        if g is None:
            if len(self._grid_cache) > 8:  # the shrinking approach horizon makes one per step
                self._grid_cache.clear()
            hs = self._stage_lengths(T_h)
            tk = np.zeros(self._N + 1)
            np.add.accumulate(hs, out=tk[1:])
            # Acceleration the jerk limit can change by up to each stage end (constant
            # jerk limit only; a speed-dependent one is evaluated per step).
            reach = self._jl0 * tk[1:] if self._jl_const else np.zeros(self._N)
            g = (hs, tk, reach)
            self._grid_cache[T_h] = g
        return g

    def _grid_A(self, T_h: float, hs: FloatArray) -> FloatArray:
        """CSC values of A on the grid over ``T_h`` (cached like :meth:`_grid`)."""
        Ax = self._Ax_cache.get(T_h)
        if Ax is None:
            if len(self._Ax_cache) > 8:
                self._Ax_cache.clear()
            self._set_h_values(hs)
            Ax = self._A_vals[self._A_order]
            self._Ax_cache[T_h] = Ax
        return Ax

    def _P_values(self, hs: FloatArray, T_h: float, n_track: int, leader: bool, c: FloatArray | float) -> FloatArray:
        """CSC values of P for a grid, the number of untracked stages and the headway slope."""
        o, N = self._opt, self._N
        if leader:
            track = np.arange(N) >= n_track
            ws = np.where(track, o["w_gap"] * hs, 0.0)
            wv = np.where(track, o["w_v"] * hs, 0.0)
            wa = np.where(track, o["w_a"] * hs, 0.0)
            # Terminal weights: terminal_gain times the stiffness of the minimum-jerk cost
            # against a terminal error over the horizon (diagonal of the inverse Gramian:
            # 720/T^5, 192/T^3, 9/T). The terminal error is then ~1/terminal_gain of what
            # jerk-free coasting would leave, whatever T is, and the QP stays well scaled
            # (fixed weights would be 1e9 times too stiff at T = 44 s and slow ADMM down).
            # Once the arrival lies inside the horizon the stage weights already regulate
            # to the target; the full terminal gain would then demand the target at the
            # horizon end whatever the limits allow, and OSQP needs 1e4+ iterations on such
            # conflicts (measured: leader braking at -3 m/s^2 from 27 m at 20 m/s).
            K = o["terminal_gain"] if n_track == N - 1 else o["terminal_gain_reg"]
            ws[-1] += K * 720.0 / T_h**5
            wv[-1] += K * 192.0 / T_h**3
            wa[-1] += K * 9.0 / T_h
        else:
            ws = np.zeros(N)
            wv = o["w_cruise_v"] * hs
            wa = o["w_cruise_a"] * hs
            c = 0.0
        Pv = self._P_vals
        Pv[self._P_u] = 2.0 * o["w_u"] * hs
        Pv[self._P_aa] = 2.0 * wa
        Pv[self._P_gg] = 2.0 * ws
        Pv[self._P_gv] = -2.0 * ws * c
        Pv[self._P_vv] = 2.0 * (ws * c * c + wv)
        return Pv[self._P_order]

    def _plan(
        self, t0: float, v0: float, a0: float, gap0: float, v_l: float, a_l: float,
        leader: bool, t_rem: float, v_set: float, prev: Plan | None,
    ) -> Plan:
        cfg, o, N = self.config, self._opt, self._N
        t_rem = max(0.0, float(t_rem)) if leader else 0.0
        dt = cfg.dt
        if t_rem < N * dt and o["regulate_inside"]:
            # The arrival lies inside the fixed N dt horizon: regulate on every stage
            # (t_rem = 0) rather than tracking from the arrival on, whose weights (and so
            # P) would change every step of the last N dt of each approach.
            t_rem = 0.0
        T_h = max(t_rem, N * dt) if leader else N * dt
        hs, tk, reach = self._grid(T_h)

        # The headway S(v, v_l) of Eq. 12 is quadratic in v. The target point of every
        # tracked stage is exact, (v_l, S(v_l, v_l)) in z_ref below, and the penalty is on
        # the deviation from the tangent there, gap - S - c (v - v_l). Its slope c =
        # tau_d + v_q / d uses one speed v_q for the whole horizon: the current leader speed
        # rounded to slope_speed_step, so that P (whose refactorisation costs ~30 us) only
        # changes when v_q moves a step; 0 uses each stage's predicted leader speed.
        step = o["slope_speed_step"]
        if not leader:
            vq = -1.0
        elif step > 0.0:
            vq = round(max(v_l, 0.0) / step) * step
        else:
            vq = math.nan  # per stage
        n_track = int(np.count_nonzero(tk[1:] < t_rem - 1e-9)) if leader and t_rem > 0.0 else 0
        lim = cfg.limits
        fast_ok = leader and n_track == N - 1 and o["fast_path"] and self._backend == "osqp"
        # Steady following: the banded solve of a recurring (grid, P, bounds, active set) in
        # parametric form, one mat-vec (see parametric.py); its preconditions are that the
        # bounds below would be left as they are and the prediction is linear in the data.
        reg: int | None = None
        if (leader and not fast_ok and self._param_on and vq == vq and self._bounds_key == (True, v_set)
                and self._acc_plain and lim.a_min <= a0 <= lim.a_max):
            reg = parametric.regime(max(v_l, 0.0), a_l, float(tk[-1]), o["leader_accel_time"])
            if reg is not None:
                hit = self._param_try((T_h, n_track, vq, reg, v_set), t0, gap0, v0, a0, v_l, a_l, hs, tk, t_rem)
                if hit is not None:
                    return hit
        h = float(hs[-1])
        if leader:
            xl, vl, al = leader_prediction(v_l, a_l, tk, o["leader_accel_time"])
        else:
            xl, vl, al = np.zeros(N + 1), np.full(N + 1, v_set), np.zeros(N + 1)
            gap0 = 0.0  # no leader: the gap state is unconstrained and untracked
        # The QP is solved for the deviation y = z - z_ref from the target trajectory
        # z_ref (gap = S(v_l), v = v_l, a = a_l, u = 0, no slack). z_ref minimises every
        # tracking term, so the state part of the linear cost vanishes; without the shift q
        # and the duals scale with the ~100 m gap and OSQP's relative tolerances become
        # metres (measured: 0.5..0.9 m plan errors for all backends at N = 50).
        zr = self._zr
        nx = 3 * (N + 1)
        zr[1:nx:3] = vl
        zr[2:nx:3] = al
        if leader:
            vl1 = vl[1:]
            zr[3:nx:3] = cfg.P + vl1 * (cfg.tau_d + vl1 * self._S_quad)
        else:
            zr[3:nx:3] = 0.0
        zr[0] = gap0

        # Bounds.
        lb, ub = self._l, self._u
        lb[0:3] = ub[0:3] = (gap0, v0, a0)
        r = self._r_dyn
        lb[r:r + 3 * N:3] = ub[r:r + 3 * N:3] = xl[1:] - xl[:-1]
        if self._bounds_key != (leader, v_set):
            lb[self._r_tg:self._r_tg + N] = 0.0 if leader else -np.inf
            ub[self._r_vset:self._r_vset + N] = v_set
            self._bounds_key = (leader, v_set)
        if not self._jl_const:  # a constant jerk limit is written once (_set_default_bounds)
            # Jerk limit at the largest planned speed of each stage (previous plan's speeds,
            # else the current speed held).
            vbar = np.interp(t0 + tk, prev.t0 + prev.t, prev.v) if prev is not None else np.full(N + 1, v0)
            jla = self._jerk_limit(np.maximum(vbar[:-1], vbar[1:]))
            reach = np.cumsum(jla * hs)
            lb[self._r_jerk:self._r_jerk + N] = -jla
            ub[self._r_jerk:self._r_jerk + N] = jla
        # Acceleration bounds, relaxed to the reachable set when a0 is already outside
        # (inside, a0 + reach >= a_min and a0 - reach <= a_max: the plain limits).
        inside = lim.a_min <= a0 <= lim.a_max
        if not (inside and self._acc_plain):
            lb[self._r_acc:self._r_acc + N] = np.minimum(lim.a_min, a0 + reach)
            ub[self._r_acc:self._r_acc + N] = np.maximum(lim.a_max, a0 - reach)
            self._acc_plain = inside
        if fast_ok:
            fast = self._closed_form(hs, tk, T_h, gap0, v0, a0, xl, vl, al, vq, lb, ub, v_set, t0, t_rem)
            if fast is not None:
                return fast
        key = (T_h, n_track, vq)
        Px = self._P_cache.get(key) if vq == vq else None
        if Px is None:
            c = cfg.tau_d + (vl[1:] if vq != vq else vq) / cfg.d
            Px = self._P_values(hs, T_h, n_track, leader, c)
            if vq == vq:
                if len(self._P_cache) > 16:
                    self._P_cache.clear()
                self._P_cache[key] = Px

        Ax = self._grid_A(T_h, hs)
        if self._A_key != T_h:
            self._A.data[:] = Ax
            self._A_key = T_h
        Azr = self._matvec_A(zr)
        lbd = lb - Azr
        ubd = ub - Azr

        def warm_start() -> tuple[FloatArray, FloatArray]:
            # The last solution in the new deviation coordinates, advanced by one stage
            # when both grids are uniform and exactly one step has elapsed (only built
            # when OSQP is called).
            zp, yp = self._z_prev, self._y_prev
            if zp is None or yp is None:
                return np.zeros(self._n), np.zeros(self._m)
            if self._zp_uniform and h == dt and abs(t0 - self._zp_t0 - dt) < 1e-6 * dt:
                return zp[self._perm_x] - zr, yp[self._perm_y]
            return zp - zr, yp

        if self._backend == "osqp":
            y, status, ok, it, elapsed = self._solve_osqp(T_h, Ax, Px, lbd, ubd, warm_start)
            if reg is not None and ok and status == _BANDED:
                self._param_note((T_h, n_track, vq, reg, v_set), Px, tk)
        else:
            y, status, ok, it, elapsed = self._solve_qpsolvers(Px, lbd, ubd)
        z: FloatArray | None = None
        if ok and y is not None:
            z = y + zr
            self._z_prev, self._zp_t0, self._zp_uniform = z, t0, h == dt
            gap, v, a = z[0:nx:3], z[1:nx:3], z[2:nx:3]
            jerk = z[self._iu:self._iu + N]
        else:
            nanv = np.full(N + 1, np.nan)
            gap, v, a, jerk = nanv, nanv, nanv, np.full(N, np.nan)
        return Plan(
            t=tk, gap=gap, v=v, a=a, jerk=jerk, v_l=vl, a_l=al, h=hs, t0=t0,
            t_rem=t_rem, mode="follow" if leader else "cruise", status=status, ok=ok,
            iterations=it, solve_time_s=elapsed, headway_params=self._S_params,
        )

    def _closed_form(
        self, hs: FloatArray, tk: FloatArray, T_h: float, gap0: float, v0: float, a0: float,
        xl: FloatArray, vl: FloatArray, al: FloatArray, vq: float, lb: FloatArray, ub: FloatArray,
        v_set: float, t0: float, t_rem: float,
    ) -> Plan | None:
        """The approach plan in closed form when no inequality binds (None otherwise).

        While the arrival is the horizon end only the last stage is tracked and, without
        active inequalities, the QP is a terminal regulator whose optimum is the stage
        mean of a quadratic jerk polynomial (:func:`~mpc_acc.controllers.mpc_qp.fastpath.terminal_regulator`,
        the piecewise-constant-jerk counterpart of Eq. 14). If that plan satisfies every
        row of the QP (:func:`~mpc_acc.controllers.mpc_qp.fastpath.certify`: acceleration, jerk,
        ``v >= 0``, time gap and set speed at the stage ends, where the piecewise-linear
        acceleration takes its extremes) it is the QP's unique optimum, and no solver is
        called. Counted by ``closed_form_hits``.
        """
        cfg, o, N = self.config, self._opt, self._N
        t1 = time.perf_counter()
        c = cfg.tau_d + (float(vl[N]) if vq != vq else vq) / cfg.d
        w = terminal_weights(float(hs[-1]), T_h, o["w_gap"], o["w_v"], o["w_a"], o["terminal_gain"])
        target = (float(self._zr[3 * N]), float(vl[N]), float(al[N]))
        gap, v, a, u = terminal_regulator(hs, gap0, v0, a0, xl[1:] - xl[:-1], target, w, o["w_u"], c, tk)
        ra, rj = self._r_acc, self._r_jerk
        if not certify(gap, v, a, u, lb[ra:ra + N], ub[ra:ra + N], ub[rj:rj + N], self._tg_plan, v_set):
            return None
        nx = 3 * (N + 1)
        z = np.zeros(self._n)
        z[0:nx:3], z[1:nx:3], z[2:nx:3] = gap, v, a
        z[self._iu:self._iu + N] = u
        self._z_prev, self._zp_t0, self._zp_uniform = z, t0, float(hs[-1]) == cfg.dt
        # Dual for the next step: no bound active (the banded guess), slack bounds at their
        # multiplier -slack_lin; the dynamics multipliers are left at zero (OSQP warm start).
        y = np.zeros(self._m)
        y[self._r_slack:] = -self._q[self._isg:]
        self._y_prev = y
        self._bset = self._bset_empty
        self._kkt_stable = None
        self.closed_form_hits += 1
        return Plan(
            t=tk, gap=gap, v=v, a=a, jerk=u, v_l=vl, a_l=al, h=hs, t0=t0, t_rem=t_rem, mode="follow",
            status="solved (closed form)", ok=True, iterations=0, solve_time_s=time.perf_counter() - t1,
            headway_params=self._S_params,
        )

    def _param_try(
        self, key: tuple[float, int, float, int, float], t0: float, gap0: float, v0: float, a0: float,
        v_l: float, a_l: float, hs: FloatArray, tk: FloatArray, t_rem: float,
    ) -> Plan | None:
        """The plan from a parametric map of ``key`` that certifies it (else None).

        The maps of ``key`` (one per active set seen) are tried most recent first.
        """
        Px = self._P_cache.get(key[:3])
        t1 = time.perf_counter()
        th: FloatArray | None = None
        for pm in reversed(self._pmaps):
            if pm.key != key or pm.Px is not Px:
                continue
            if th is None:
                th, th_norm = parametric.theta(gap0, v0, a0, max(v_l, 0.0), a_l)
            out = pm.evaluate(th, th_norm)
            if out is not None:
                break
        else:
            return None
        zs, vl, al = pm.plan(out)
        self.param_hits += 1
        # The whole primal and the dual are only built if a later step needs a warm start.
        self._zy_lazy = (pm, out, th)
        self._bset, self._kkt_stable = pm.active, (key[0], pm.Px)
        self._zp_t0, self._zp_uniform = t0, float(hs[-1]) == self.config.dt
        nx, N = 3 * (self._N + 1), self._N
        return Plan(
            t=tk, gap=zs[0:nx:3], v=zs[1:nx:3], a=zs[2:nx:3], jerk=zs[self._iu:self._iu + N], v_l=vl, a_l=al,
            h=hs, t0=t0, t_rem=t_rem, mode="follow", status=_PARAMETRIC, ok=True, iterations=0,
            solve_time_s=time.perf_counter() - t1, headway_params=self._S_params,
        )

    def _materialise(self) -> None:
        """Build the primal and dual of the last (parametric) solution when first needed."""
        if self._zy_lazy is not None:
            pm, out, th = self._zy_lazy
            self._zy_lazy = None
            self._zp_store, self._yp_store = pm.primal(out), pm.dual(th)

    _z_prev = _lazy_solution("_zp_store")
    _y_prev = _lazy_solution("_yp_store")

    def _param_note(self, key: tuple[float, int, float, int, float], Px: FloatArray, tk: FloatArray) -> None:
        """After an eligible banded solve: build its parametric map when the same system recurs."""
        assert self._bset is not None
        lower, upper = self._bset
        seen = (key, Px, lower.tobytes() + upper.tobytes())
        prev, self._param_seen = self._param_seen, seen
        if prev is None or prev[0] != seen[0] or prev[1] is not Px or prev[2] != seen[2]:
            return
        if any(pm.key == key and pm.Px is Px and pm.active[0].tobytes() + pm.active[1].tobytes() == seen[2]
               for pm in self._pmaps):
            return  # built already (its certificate failed on this step's data)
        act = lower | upper
        bounds = bool(act.any())
        lay = self._bd[1] if bounds else self._bd[0]
        fac = self._banded_factor(lay, key[0], self._A.data, Px, act if bounds else None)
        if fac is None:
            return
        basis = parametric.prediction_basis(leader_prediction, tk, self._opt["leader_accel_time"], key[3])
        cfg = self.config
        pm = parametric.build(
            key=key, Px=Px, active=(lower, upper), A=self._A, lay=lay, lu=fac[0], piv=fac[1], solve=_dgbtrs,
            lb=self._l, ub=self._u, q=self._q, basis=basis, N=self._N, r_dyn=self._r_dyn, iu=self._iu,
            isg=self._isg, r_slack=self._r_slack, headway=(float(cfg.P), float(cfg.tau_d), self._S_quad),
        )
        if pm is None:
            return
        if len(self._pmaps) >= 4:
            self._pmaps.pop(0)
        self._pmaps.append(pm)

    def _matvec_A(self, x: FloatArray) -> FloatArray:
        """``A @ x`` with the current values (scipy's kernel, without its ~6 us of dispatch)."""
        A = self._A
        if _csc_matvec is None:  # pragma: no cover - older/newer scipy layout
            return np.asarray(A @ x, dtype=float)
        out = np.zeros(self._m)
        _csc_matvec(self._m, self._n, A.indptr, A.indices, A.data, x, out)
        return out

    def _osqp_solve(self, which: int) -> tuple[int, str, int, int, FloatArray, FloatArray]:
        """Run OSQP instance ``which`` on its current data.

        Returns (status_val, status, iterations, status_polish, x, y). The compiled
        solver object is called directly: the Python wrapper's ``solve`` copies every
        info field into a namespace and ``update`` re-reads constants (~15 us a step).
        """
        core = self._solvers[which]._solver
        core.solve()
        info = core.info
        sol = core.solution
        return (int(info.status_val), str(info.status), int(info.iter), int(info.status_polish),
                np.array(sol.x, dtype=float), np.array(sol.y, dtype=float))

    def _kkt_try(
        self, key: float, Px: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> tuple[FloatArray, FloatArray] | None:
        """Exact solve on the cached active set; None unless it is still optimal.

        The factorisation of the KKT system of the last active set is kept as long as P
        and A do not change; the candidate is accepted only if it is primal feasible
        (1e-7) and the active rows' multipliers have the optimal sign (1e-9): it is then the
        QP's solution, exact to rounding, at the cost of two triangular solves.
        """
        k = self._kkt
        if k is None or k[0] != key or k[1] is not Px:
            return None
        _, _, rows, lower, upper, lu = k
        rhs = np.concatenate((-self._q, np.where(upper, ub[rows], lb[rows])))
        sol = lu.solve(rhs)
        x = sol[: self._n]
        lam = sol[self._n:]
        Axv = self._matvec_A(x)
        with np.errstate(invalid="ignore"):
            if not (np.all(Axv >= lb - 1e-7) and np.all(Axv <= ub + 1e-7)):
                return None
        if np.any(lam[lower] > 1e-9) or np.any(lam[upper] < -1e-9) or not math.isfinite(float(sol.sum())):
            return None
        y = np.zeros(self._m)
        y[rows] = lam
        return x, y

    def _kkt_build(self, key: float, Px: FloatArray, lb: FloatArray, ub: FloatArray, y: FloatArray) -> None:
        """Factorise the KKT system of the active set of dual ``y``.

        ``y`` is OSQP's dual: exact when polished, else eps_retry-accurate (polishing
        "fails" when the ADMM point is already as accurate, e.g. at an exact equilibrium),
        hence the 1e-6 threshold. A wrong guess is harmless: _kkt_try rejects it.
        """
        from scipy.sparse.linalg import splu

        eq = lb == ub
        lower = ~eq & (y < -1e-6)
        upper = ~eq & (y > 1e-6)
        rows = np.flatnonzero(eq | lower | upper)
        Pu = sp.csc_matrix((Px, self._P.indices, self._P.indptr), shape=self._P.shape)
        Pf = Pu + sp.triu(Pu, 1, format="csc").T
        AS = sp.csr_matrix(self._A)[rows]
        # A tiny negative (2,2) block keeps the factorisation defined should two active
        # rows be dependent; its effect (1e-12 times the multipliers) is far below 1e-9.
        K = sp.bmat([[Pf, AS.T], [AS, -1e-12 * sp.eye(rows.size)]], format="csc")
        try:
            lu = splu(K)
        except RuntimeError:  # singular: leave it to OSQP
            self._kkt = None
            return
        self._kkt = (key, Px, rows, lower[rows], upper[rows], lu)

    def _banded_setup(self) -> None:
        """Index maps of the stage-ordered banded KKT systems (see :meth:`_banded_try`)."""
        self._bd = (self._banded_layout(False), self._banded_layout(True))

    def _banded_layout(self, bounds: bool) -> _Banded:
        """Layout of the banded KKT system, with or without the bound rows.

        Unknowns, stage by stage: the multipliers of the three rows that define ``x_k``
        (initial state for ``k = 0``, else the dynamics of stage ``k - 1``), ``x_k``, (the
        multipliers of its acceleration and speed bounds,) ``u_k`` (and the multiplier of
        its jerk bound). In this order every row couples only neighbouring stages, so the
        matrix is banded: kl = ku = 4 (7 with the bound rows) at any N. The slacks are
        fixed at zero and not part of it. The values come straight from the CSC data of
        P and A given to OSQP, so it is the same QP by construction.
        """
        N, r_dyn = self._N, self._r_dyn
        seq: list[tuple[bool, int]] = []  # (is a row, index)
        for k in range(N + 1):
            first = 0 if k == 0 else r_dyn + 3 * (k - 1)
            seq += [(True, r) for r in range(first, first + 3)]
            seq += [(False, 3 * k + i) for i in range(3)]
            if k > 0 and bounds:
                seq += [(True, self._r_acc + k - 1), (True, self._r_vpos + k - 1)]
            if k < N:
                seq += [(False, self._iu + k)]
                if bounds:
                    seq += [(True, self._r_jerk + k)]
        M = len(seq)
        pos_var = np.full(self._n, -1, dtype=np.intp)
        pos_row = np.full(self._m, -1, dtype=np.intp)
        for p, (is_row, i) in enumerate(seq):
            (pos_row if is_row else pos_var)[i] = p
        bound_rows = (np.concatenate([np.arange(r0, r0 + N) for r0 in (self._r_acc, self._r_vpos, self._r_jerk)])
                      if bounds else np.zeros(0, dtype=np.intp))
        # (KKT row, KKT column) of every entry and where its value comes from.
        P, A = self._P, self._A
        p_col = np.repeat(np.arange(self._n), np.diff(P.indptr))
        p_row = P.indices
        p_src = np.flatnonzero((pos_var[p_row] >= 0) & (pos_var[p_col] >= 0))
        off = p_src[p_row[p_src] != p_col[p_src]]
        a_col = np.repeat(np.arange(self._n), np.diff(A.indptr))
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
        is_bound = np.zeros(self._m, dtype=bool)
        is_bound[bound_rows] = True
        a_bound = np.flatnonzero(is_bound[a_row[a_src]])
        rows = np.flatnonzero(pos_row >= 0)
        eq_rows = np.setdiff1d(rows, bound_rows)
        variables = np.flatnonzero(pos_var >= 0)
        return _Banded(
            M=M, kl=kl, ku=ku, shape=(2 * kl + ku + 1, M),
            # dgbsv storage: K[i, j] at ab[kl + ku + i - j, j] of a (2 kl + ku + 1, M) array.
            flat=(kl + ku + r_all - c_all) * M + c_all,
            p_src=np.concatenate([p_src, off]), a_src=a_src, n_a=a_src.size,
            a_bound=a_bound, a_bound_row=a_row[a_src][a_bound], bound_rows=bound_rows, bound_pos=bpos,
            variables=variables, var_pos=pos_var[variables], rows=rows, row_pos=pos_row[rows],
            eq_rows=eq_rows, eq_pos=pos_row[eq_rows],
        )

    def _banded_try(
        self, key: float, Ax: FloatArray, Px: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> tuple[FloatArray, FloatArray, tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]] | None:
        """Exact solve of the equality-constrained QP of a guessed active set; None unless optimal.

        Returns the primal, the dual and the active bounds (lower, upper) it was solved for.

        The guess is the active set of the acceleration, speed and jerk bounds in the last
        dual (empty at first, and usually in an approach); every other inequality is taken
        as inactive and the slacks as zero. The stage-ordered KKT system is banded (see
        :meth:`_banded_layout`): LAPACK's gbtrf factorises it in time linear in N and the
        factors are kept while the grid, P and the active set stay the same, so a step of
        steady following costs two banded triangular solves. A candidate is accepted only
        if it satisfies every row of the QP (1e-7) and the active bounds' multipliers have
        the optimal sign (1e-9); with the slack bounds' multipliers ``-slack_lin <= 0`` and
        zero ones elsewhere it then satisfies the KKT conditions of the convex QP, i.e. it
        is its solution. Otherwise up to ``banded_iter`` primal-dual active-set updates
        follow (violated bounds enter, wrong-signed ones leave); a violated time-gap or
        set-speed row leaves the step to the other paths.
        """
        yp = self._y_prev
        nb = 3 * self._N
        if self._bset is not None:  # the last solution came from here: its active set
            lower, upper = self._bset
        elif yp is None:
            lower = upper = np.zeros(nb, dtype=bool)
        else:
            # An active soft row (the time-gap or set-speed rows) is outside this system.
            if not self._banded_representable(yp):
                return None
            yb = yp[self._bd[1].bound_rows]
            lower, upper = yb < -1e-6, yb > 1e-6
        tol = 1e-7
        for _ in range(1 + int(self._opt["banded_iter"])):
            act = lower | upper
            bounds = bool(act.any())
            lay = self._bd[1] if bounds else self._bd[0]
            fac = self._banded_factor(lay, key, Ax, Px, act if bounds else None)
            if fac is None:
                return None
            rhs = np.zeros(lay.M)
            rhs[lay.eq_pos] = lb[lay.eq_rows]  # the variables' rhs -q is zero: q lives on the slacks
            if bounds:
                br = lay.bound_rows
                rhs[lay.bound_pos] = np.where(upper, ub[br], np.where(lower, lb[br], 0.0))
            sol, info = _dgbtrs(fac[0], lay.kl, lay.ku, rhs[:, None], fac[1], overwrite_b=1)
            sol = sol[:, 0]
            if info != 0 or not math.isfinite(float(sol.sum())):
                return None
            x = np.zeros(self._n)
            x[lay.variables] = sol[lay.var_pos]
            Axv = self._matvec_A(x)
            below = lb - Axv
            above = Axv - ub
            feasible = float(below.max()) <= tol and float(above.max()) <= tol
            if bounds:
                lam = sol[lay.bound_pos]
                wrong = (lower & (lam > 1e-9)) | (upper & (lam < -1e-9))
            else:
                wrong = np.zeros(nb, dtype=bool)
            if feasible and not wrong.any():
                y = np.zeros(self._m)
                y[lay.rows] = sol[lay.row_pos]
                # Slack bounds: active at zero with multiplier -slack_lin (stationarity in
                # the slacks with zero multipliers on the time-gap and set-speed rows).
                y[self._r_slack:] = -self._q[self._isg:]
                return x, y, (lower, upper)
            soft_v = max(float(below[self._r_tg:].max()), float(above[self._r_tg:].max()))
            if soft_v > tol:
                return None
            br = self._bd[1].bound_rows
            new_lower = (lower & ~wrong) | (below[br] > tol)
            new_upper = (upper & ~wrong) | (above[br] > tol)
            if np.array_equal(new_lower, lower) and np.array_equal(new_upper, upper):
                return None
            lower, upper = new_lower, new_upper
        return None

    def _banded_representable(self, y: FloatArray) -> bool:
        """Whether the active set of dual ``y`` has no soft (time-gap, set-speed) row: the banded path's."""
        soft = y[self._r_tg:self._r_slack]
        return not (float(soft.max()) > 1e-6 or float(soft.min()) < -1e-6)

    def _banded_factor(
        self, lay: _Banded, key: float, Ax: FloatArray, Px: FloatArray, act: npt.NDArray[np.bool_] | None
    ) -> tuple[FloatArray, npt.NDArray[np.int32]] | None:
        """LU factors (LAPACK gbtrf) of the banded KKT system of an active set, cached by (grid, P, set)."""
        tag = act.tobytes() if act is not None else b""
        cache = self._bfac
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
        lu, piv, info = _dgbtrf(ab, lay.kl, lay.ku, overwrite_ab=1)
        if info != 0:
            return None
        if len(cache) >= 4:
            cache.pop(0)
        cache.append((key, Px, tag, lu, piv))
        return lu, piv

    def _solve_osqp(
        self, key: float, Ax: FloatArray, Px: FloatArray, lb: FloatArray, ub: FloatArray,
        warm_start: Callable[[], tuple[FloatArray, FloatArray]],
    ) -> tuple[FloatArray | None, str, bool, int | None, float]:
        """Exact banded or cached-KKT solve when valid, else OSQP (fast instance, then the robust one)."""
        t0 = time.perf_counter()
        if self._opt["banded"]:
            hit = self._banded_try(key, Ax, Px, lb, ub)
            if hit is not None:
                self.banded_hits += 1
                self._y_prev = hit[1]
                self._bset = hit[2]
                self._kkt_stable = (key, Px)
                return hit[0], _BANDED, True, 0, time.perf_counter() - t0
        self._bset = None
        if self._opt["kkt_cache"] and self._z_prev is not None:
            cached = self._kkt_try(key, Px, lb, ub)
            if cached is not None:
                self.kkt_hits += 1
                self._y_prev = cached[1]
                self._kkt_stable = (key, Px)
                return cached[0], "solved (cached KKT)", True, 0, time.perf_counter() - t0
        order = (1,) if self._z_prev is None else (0, 1)
        x_ws, y_ws = warm_start()
        it = 0
        elapsed = 0.0
        x: FloatArray | None = None
        status, ok = "unsolved", False
        inf = self._osqp_inf
        lb = np.maximum(lb, -inf)
        ub = np.minimum(ub, inf)
        for which in order:
            t1 = time.perf_counter()
            solver = self._solvers[which]
            core = solver._solver
            core.update_data_vec(q=None, l=lb, u=ub)
            # Matrix values only when they changed: every update re-scales and refactorises
            # the KKT system. After an arrival (grid fixed) with a constant-speed leader
            # neither P nor A changes.
            new_A = self._A_set[which] != key
            # Px comes from a cache, so an unchanged P is usually the very same array.
            new_P = self._P_set[which] is not Px and not np.array_equal(self._P_set[which], Px)
            if new_A or new_P:
                core.update_data_mat(P_x=Px if new_P else None, P_i=None, A_x=Ax if new_A else None, A_i=None)
                self._A_set[which] = key
                self._P_set[which] = Px
            core.warm_start(x_ws, y_ws)
            sv, status, its, spol, xs, ys = self._osqp_solve(which)
            it += its
            if self._eps_set[which] and sv in (1, 2) and spol != 1:
                # Polishing failed: the ADMM point is only eps-accurate; tighten and continue
                # from it. OSQP's solve() does not reset its info (only the data updates and
                # setup do), so a retry that runs into max_iter still reports the first
                # solve's "solved": it is judged by its iterations and residuals instead. Not
                # converged, it is kept only if it reduced both residuals, else the
                # eps-accurate point is used.
                eps = self._opt["eps_retry"]
                res0 = (core.info.prim_res, core.info.dual_res)
                solver.update_settings(eps_abs=eps, eps_rel=eps)
                retry = self._osqp_solve(which)
                solver.update_settings(eps_abs=self._eps_set[which], eps_rel=self._eps_set[which])
                it += retry[2]
                converged = retry[0] in (1, 2) and retry[2] < int(self._opt["max_iter"])
                if converged or (core.info.prim_res <= res0[0] and core.info.dual_res <= res0[1]):
                    sv, status, its, spol, xs, ys = retry
            elapsed += time.perf_counter() - t1
            # 1 = solved; 2 = solved inaccurate (max_iter hit but residuals acceptable).
            ok = sv in (1, 2) and math.isfinite(float(xs.sum()))  # NaN/inf propagate to the sum
            if ok:
                x = xs
                self._y_prev = ys
                # Factorise this active set once P and A have stayed the same for two
                # solves (not on every step of an approach, where they change each step).
                if (self._opt["kkt_cache"] and self._kkt_stable is not None
                        and self._kkt_stable[0] == key and self._kkt_stable[1] is Px
                        and not (self._opt["banded"] and self._banded_representable(ys))):
                    self._kkt_build(key, Px, lb, ub, ys)
                self._kkt_stable = (key, Px)
                break
        return x, status, ok, it, elapsed

    def _solve_qpsolvers(
        self, Px: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> tuple[FloatArray | None, str, bool, int | None, float]:
        """Solve the current QP (deviation form) with a qpsolvers backend, cold."""
        import qpsolvers

        Pu = sp.csc_matrix((Px, self._P.indices, self._P.indptr), shape=self._P.shape)
        Pfull = (Pu + Pu.T - sp.diags(Pu.diagonal())).tocsc()
        A = sp.csr_matrix(self._A)
        # Equalities to A y = b; each finite side of the other rows to G y <= h.
        eq = (lb == ub) & np.isfinite(lb)
        up = ~eq & np.isfinite(ub) & (ub < 1e20)
        lo = ~eq & np.isfinite(lb) & (lb > -1e20)
        G = sp.vstack([A[up], -A[lo]], format="csc")
        hvec = np.concatenate([ub[up], -lb[lo]])
        prob = qpsolvers.Problem(Pfull, self._q.copy(), G, hvec, sp.csc_matrix(A[eq]), lb[eq].copy())
        kwargs: dict[str, Any] = {}
        if self._qp_name == "osqp":
            # Cold ADMM on these QPs (every jerk at its bound, or v >= 0 binding at standstill,
            # with multipliers up to 6e4 from the N = 10 terminal weights) needs up to ~1e5
            # iterations; with eps 1e-6 and max_iter 20000, 78 of 600 stop_and_go steps at
            # N = 10 ended "max iterations" or "solved inaccurate", which qpsolvers reports as
            # not found (fallback: 0.38 m/s^2 in min_accel). One Ruiz pass, eps 1e-5 and
            # max_iter 1e6 terminate on all of them (at most ~1.2e5 iterations measured);
            # polishing with sigma 1e-9 and 10 refinement passes then makes the point exact
            # for its active set.
            kwargs = dict(_QPSOLVERS_OSQP)
        t1 = time.perf_counter()
        sol = qpsolvers.solve_problem(prob, solver=self._qp_name, **kwargs)
        elapsed = time.perf_counter() - t1
        ok = bool(sol.found) and sol.x is not None
        x = np.asarray(sol.x, dtype=float) if ok else None
        if x is not None and not np.all(np.isfinite(x)):
            ok, x = False, None
        return x, "solved" if ok else "failed", ok, None, elapsed

    # ------------------------------------------------------------------ step

    def _leader_now(self, obs: Observation) -> tuple[str, float, float, float]:
        """Classify the leader: ("leader" | "free" | "held" | "lost", gap, v_l, a_l)."""
        if obs.has_leader:
            self._missing = 0
            self._lost_speed = None
            self._leader_ref = (obs.t, obs.gap, obs.v_l, obs.a_l, self._odo)
            if obs.gap > self.config.detection_range:
                return "free", math.inf, 0.0, 0.0
            return "leader", obs.gap, obs.v_l, obs.a_l
        if obs.gap == math.inf:
            self._missing = 0
            self._lost_speed = None
            self._leader_ref = None
            return "free", math.inf, 0.0, 0.0
        # Sensor gave nothing: hold the last leader prediction for a few steps.
        self._missing += 1
        ref = self._leader_ref
        if ref is not None and self._missing <= int(self._opt["hold_steps"]):
            t_ref, g_ref, vl_ref, al_ref, odo_ref = ref
            dt_e = np.array([max(0.0, obs.t - t_ref)])
            x, v, a = leader_prediction(vl_ref, al_ref, dt_e)
            gap = g_ref + float(x[0]) - (self._odo - odo_ref)
            if gap <= self.config.detection_range:
                return "held", gap, float(v[0]), float(a[0])
            return "free", math.inf, 0.0, 0.0
        if self._lost_speed is None:
            self._lost_speed = max(obs.v, 0.0) if math.isfinite(obs.v) else 0.0
        return "lost", math.inf, 0.0, 0.0

    def step(self, obs: Observation) -> Command:
        """The jerk for the step starting at ``obs.t`` (never NaN, never raises for a solver problem)."""
        cfg = self.config
        self._step_no += 1
        last = self._last_obs
        if last is not None and math.isfinite(last.v) and math.isfinite(last.a):
            el = obs.t - last.t
            if 0.0 < el < 10.0 * cfg.dt:
                self._odo += last.v * el + 0.5 * last.a * el * el
        self._last_obs = obs

        v0 = obs.v if math.isfinite(obs.v) else None
        a0 = obs.a if math.isfinite(obs.a) else None
        kind, gap, v_l, a_l = self._leader_now(obs)
        leader = kind in ("leader", "held")

        if not leader:
            self._t_arr = None
        elif v0 is not None:
            if cfg.arrival == "replan":
                t_rem = self._reaching_time(v0, gap, v_l)
                self._t_arr = obs.t + t_rem if t_rem > 0.0 else None
            else:
                # Engage only on a clear approach (dv > reengage_dv, L > 0), first or after
                # an arrival: tiny residuals in steady following would otherwise start
                # p L / dv approaches capped at t_arrival_max (measured on cut_in: a 60 s
                # shrinking-horizon "approach" for a 1 m gap error), during which P and A
                # change every step; the stage weights regulate such residuals anyway.
                arrived = self._t_arr is not None and obs.t >= self._t_arr
                if (self._t_arr is None or arrived) and v0 - v_l > self._opt["reengage_dv"]:
                    t_new = self._reaching_time(v0, gap, v_l)
                    if t_new > 0.0:
                        self._t_arr = obs.t + t_new
        t_rem = max(0.0, self._t_arr - obs.t) if (leader and self._t_arr is not None) else 0.0
        v_set = cfg.v_set if kind != "lost" or self._lost_speed is None else min(cfg.v_set, self._lost_speed)

        plan: Plan | None = None
        err = ""
        if v0 is None or a0 is None:
            err = "non-finite follower state"
        else:
            prev = self._last_plan if self._last_plan is not None and self._last_plan.ok else None
            try:
                plan = self._plan(obs.t, v0, a0, gap, v_l, a_l, leader, t_rem, v_set, prev)
            except Exception as exc:  # a solver problem must never escape step()
                err = f"{type(exc).__name__}: {exc}"
                plan = None
        a_now = a0 if a0 is not None else 0.0
        v_now = v0 if v0 is not None else 0.0
        info: dict[str, Any] = {
            "t_arrival": self._t_arr if (leader and self._t_arr is not None) else math.nan,
            "t_rem": t_rem,
            "leader": kind,
        }
        if plan is not None:
            info.update(solve_time_s=plan.solve_time_s, status=plan.status, iterations=plan.iterations,
                        h=float(plan.h[-1]))
        else:
            info.update(solve_time_s=0.0, status=err, iterations=None, h=math.nan)

        if plan is not None and plan.ok:
            self._last_plan, self._last_plan_step = plan, self._step_no
            mode = "follow" if leader else "cruise"
            info["mode"] = mode
            jerk = self._clip(float(plan.jerk[0]), v_now, a_now)
            return Command(jerk=jerk, mode=mode, solver_ok=True, fallback=False, info=info)

        self.failures += 1
        self.fallbacks += 1
        jerk = self._fallback(obs.t, v_now, a_now, gap if leader else math.inf, v_l)
        info["mode"] = "fallback"
        return Command(jerk=self._clip(jerk, v_now, a_now), mode="fallback", solver_ok=False,
                       fallback=True, info=info)

    def _fallback(self, t: float, v: float, a: float, gap: float, v_l: float) -> float:
        """Previous plan shifted, else the bounded braking law."""
        prev = self._last_plan
        if prev is not None and prev.ok and self._step_no - self._last_plan_step < self._N:
            idx = int(np.searchsorted(prev.t, t - prev.t0 + 1e-9, side="right")) - 1
            if 0 <= idx < self._N and math.isfinite(float(prev.jerk[idx])):
                return float(prev.jerk[idx])
        jl = self._jl0 if self._jl_const else self.config.limits.jerk_limit_at(v)
        return braking_jerk(v, a, gap, v_l, jl, self.config)

    def _clip(self, jerk: float, v: float, a: float) -> float:
        """Clip to the accelerations reachable in one step, then to the jerk limit."""
        jl = self._jl0 if self._jl_const else self.config.limits.jerk_limit_at(max(v, 0.0))
        return clip_jerk(jerk, a, jl, self.config)
