r"""Minimum-jerk MPC with the exact nonlinear headway of Eq. 12, solved by IPOPT.

The controller replans every control step ``dt`` from the observation. The
optimal control problem (the shared "minimum-jerk MPC" formulation) is

.. math::

    \min \sum_k u_k^2 h + \sum_{k \ge 1} w_{s,k} (gap_k - S(v_k, v_{l,k}))^2
    + w_{v,k} (v_k - r_{v,k})^2 + w_{a,k} (a_k - r_{a,k})^2 + \text{slack penalties}

over piecewise-constant jerk ``u_k`` on ``N`` stages of lengths ``h_k`` (see
"Time-scaled horizon"),
with the proper headway ``S(v, v_l) = P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)``
kept exactly (it is quadratic in the decision variable ``v_k``, which makes the
problem a genuine NLP; a QP has to linearise it).

Transcription
-------------
The follower's position ``x``, speed and acceleration are states at the stage
ends; ``gap_k = x_{l,k} - x_k`` with the predicted leader position
``x_{l,k}`` (a parameter). Two equivalent transcriptions are available through
``config.options["transcription"]``:

``"exact"`` (default)
    The stage map of the triple integrator under constant jerk,
    ``x+ = x + v h + a h^2/2 + u h^3/6``, ``v+ = v + a h + u h^2/2``,
    ``a+ = a + u h``, as equality constraints (multiple shooting).
``"radau"``
    Direct collocation: each state is a degree-3 polynomial on the stage
    through the stage start and the three Radau points (the last one is the
    stage end), and ``(x, v, a)' = (v, a, u)`` is imposed at the Radau points.

They have the same solution. With ``u`` constant on a stage the collocation
equation for ``a`` makes the quadratic ``a'`` equal to ``u`` at three points,
so ``a' = u`` identically and ``a`` is the exact (linear) solution; then
``v'`` (quadratic) equals the exact linear ``a`` at three points, so ``v`` is
exact, and likewise ``x``. Eliminating the six interior collocation values of
a stage therefore leaves exactly the stage map above, which is why "exact" is
the default: the same NLP with a third of the variables (measured faster).

Time-scaled horizon
-------------------
When a leader in range is closing clearly (``dv = v - v_l > engage_dv``,
default 0.5 m/s) and the excess gap ``L = gap - S(v_l, v_l)`` is positive,
the approach "engages": the arrival is planned at ``t_arr = t + min(p L / dv,
t_arrival_max)`` (default cap 60 s; fixed at engagement, or recomputed every
step with ``config.arrival == "replan"``). After the arrival only such a clear
new approach re-engages; an arrival still ahead is dropped when the follower
gets inside the target headway (``L <= 0``: the leader braked or a car cut
in). With ``T_rem = t_arr - t`` the horizon spans ``T_h = max(T_rem, N dt)``.
The first stage is one control step ``dt`` and the other ``N - 1`` share
``T_h - dt`` equally, so the commanded jerk is exactly the plan's ``u_0``
(``options["uniform_stages"]`` gives ``N`` equal stages ``T_h / N``, the grid
on which the first plan is the discretised minimum-jerk approach of Eq. 14
with a known O(h^2) error). The target following state (``gap = S``,
``v = v_l``, ``a = a_l``) is tracked at the terminal stage with weights scaled
to the minimum-jerk stiffness of the horizon (:class:`NlpWeights`) and with
stage-length-scaled weights on the stages after the planned arrival
(``t_k >= T_rem``).

When no reaching time exists (``dv <= engage_dv``: the leader is about as fast
or faster, or ``L <= 0``: already closer than the target headway) the
controller plans with ``T_rem = 0``: pure regulation to the target state,
every stage tracked. This is defined and NaN-free for any finite state.

The time gap ``gap >= (time_gap + time_gap_margin) v`` (margin 0.05 s by
default) is a soft constraint at every stage end with large penalties; the
slack only keeps the NLP feasible from a state that already violates it.

Leader handling
---------------
* ``gap = inf`` or ``gap > config.detection_range``: free cruise, tracking
  ``v_set`` (and ``a = 0``) on every stage; the engagement is reset.
* a NaN in ``gap``, ``v_l`` or ``a_l``: the sensor lost the leader. For
  ``options["hold_steps"]`` steps (default 5) the last leader observation is
  propagated with its constant-acceleration prediction (the follower's own
  displacement is integrated exactly from the observed speed, acceleration
  and the commanded jerk); afterwards the controller cruises cautiously,
  tracking ``min(v_set, v)`` so that it never speeds up towards a leader it
  cannot see.

Fallback
--------
A warm-started IPOPT call that fails is retried once cold (counted in
:attr:`MpcNlpController.retries`, not a failure). If that also raises,
reports failure or returns a non-finite point, the command comes from (1) the
previous plan, evaluated one step on, when it is less than ``N`` steps old
and the follower is not inside the target headway, else (2) a bounded braking law: jerk at the jerk limit
towards ``a_min`` when the gap is below the target headway, towards ``a = 0``
otherwise. Such steps set ``fallback=True`` and ``solver_ok=False`` and are
counted in :attr:`MpcNlpController.failures` and
:attr:`MpcNlpController.fallbacks`. :meth:`MpcNlpController.step` never raises
for a solver problem and never returns NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import FALLBACK_DECEL, brake_jerk, clip_jerk
from mpc_acc.errors import ParameterError

__all__ = ["MpcNlpController", "NlpWeights", "Plan", "leader_prediction"]

FloatArray = npt.NDArray[np.float64]

TRANSCRIPTIONS = ("exact", "radau")


@dataclass(frozen=True)
class NlpWeights:
    """Cost weights of the NLP (jerk weight ``w_u = 1`` fixes the scale).

    Attributes
    ----------
    terminal_gain : float
        The terminal weights on ``(gap - S, v - v_l, a - a_l)`` are this times
        the minimum-jerk stiffness of the horizon ``T``, ``(720/T^5, 192/T^3,
        9/T)`` (the diagonal of the inverse Gramian of the triple integrator:
        what the jerk cost pays per squared terminal error). The terminal
        residual is then about ``1 / terminal_gain`` of the coasting error for
        any ``T``. Fixed weights cannot do that: 1e5 met the target to 1e-4 on
        a 43 s approach but made the 5 s regulation problems 1e4 times stiffer
        than the jerk cost, and IPOPT then hit ``max_iter`` (measured on
        stop_and_go: 755 failures in 1200 steps). The default 1e7 keeps the
        43 s approach's terminal error below 1e-4 m (the quintic-reproduction
        test asserts that). This is the gain of an approach plan, whose
        terminal stage is the planned arrival (``T_rem >= T_h``).
    regulation_gain : float
        The same gain for a regulation plan (``T_rem = 0``: every stage is
        tracked, the terminal stage is not an arrival). Smaller, like the QP's
        1e4: at 1e7 a 5 s regulation from rest behind a leader that drives off
        hit ``max_iter`` (measured on stop_and_go: 536 failures). In between
        (the arrival inside the horizon) the gain is the geometric blend
        ``regulation_gain * (terminal_gain / regulation_gain) ** (T_rem / T_h)``,
        continuous as the arrival moves into the horizon.
    stage : tuple of float
        ``(w_s, w_v, w_a)`` per second on the stages after the planned arrival
        (multiplied by the stage length, so they approximate an integral).
    cruise : tuple of float
        ``(w_v, w_a)`` per second on every stage in free cruise.
    slack : tuple of float
        Linear and quadratic penalty of the time-gap slack [per m]. Large: the
        time gap is a limit, the slack only keeps the NLP feasible when the
        current state already violates it (a cut-in).
    vset_slack : tuple of float
        Linear and quadratic penalty of the slack of ``v <= v_set`` when following.
    """

    terminal_gain: float = 1e7
    regulation_gain: float = 1e4
    stage: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cruise: tuple[float, float] = (1.0, 1.0)
    slack: tuple[float, float] = (1e4, 1e5)
    vset_slack: tuple[float, float] = (1e2, 1e3)


@dataclass(frozen=True)
class Plan:
    """One open-loop solution of the NLP.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Absolute stage-end times [s], ``t[0]`` is the observation time.
    gap, v, a : ndarray, shape (N + 1,)
        Predicted gap [m], follower speed [m/s] and acceleration [m/s^2].
    jerk : ndarray, shape (N,)
        Jerk held on each stage [m/s^3].
    x : ndarray, shape (N + 1,)
        Follower position relative to its position at ``t[0]`` [m].
    x_l, v_l, a_l : ndarray, shape (N + 1,)
        Leader prediction used (position relative to the follower at ``t[0]``).
    headway : ndarray, shape (N + 1,)
        The exact Eq. 12 headway ``S(v_k, v_l,k)`` along the plan [m].
    h : float
        Length of the stages after the first [s] (``T_h / N`` with uniform stages).
    hs : ndarray, shape (N,)
        Length of every stage [s]: ``dt`` first, then ``h`` (see the module docstring).
    t_rem : float
        Remaining time to the planned arrival [s] (0 when regulating).
    mode : str
        ``"follow"`` or ``"cruise"``.
    status : str
        IPOPT return status (or the exception's text).
    success : bool
        Whether the solver succeeded with a finite solution.
    iterations : int
        IPOPT iterations (-1 when unknown).
    solve_time_s : float
        Wall time of the solver call only [s].
    objective : float
        Optimal cost.
    """

    t: FloatArray
    gap: FloatArray
    v: FloatArray
    a: FloatArray
    jerk: FloatArray
    x: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    headway: FloatArray
    h: float
    hs: FloatArray
    t_rem: float
    mode: str
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    objective: float
    _raw: dict[str, Any] = field(default_factory=dict, repr=False)

    def state_at(self, t: float) -> tuple[float, float, float, float]:
        """Exact ``(x, v, a, jerk)`` of the plan at absolute time ``t``.

        The plan is piecewise-cubic in position; beyond its end it is
        continued with zero jerk.
        """
        return _eval_plan(self.t, self.x, self.v, self.a, self.jerk, np.array([t]))[0][0]


def _eval_plan(
    tk: FloatArray, x: FloatArray, v: FloatArray, a: FloatArray, u: FloatArray, t: FloatArray
) -> tuple[list[tuple[float, float, float, float]], FloatArray, FloatArray, FloatArray]:
    """Exact states of a piecewise-constant-jerk plan at times ``t`` (vectorised).

    ``tk`` are the absolute stage-end times (``tk[0]`` the plan start); times
    before the start are read at the start, times after the end continue the
    last state with zero jerk.
    """
    n = u.size
    tt = np.maximum(np.asarray(t, dtype=float), tk[0])
    k = np.clip(np.searchsorted(tk, tt, side="right") - 1, 0, n)
    s = tt - tk[k]
    uk = np.where(k < n, u[np.minimum(k, n - 1)], 0.0)
    xs = x[k] + v[k] * s + 0.5 * a[k] * s * s + uk * s**3 / 6.0
    vs = v[k] + a[k] * s + 0.5 * uk * s * s
    as_ = a[k] + uk * s
    rows = [(float(p), float(q), float(r), float(j)) for p, q, r, j in zip(xs, vs, as_, uk, strict=True)]
    return rows, xs, vs, as_


def leader_prediction(
    gap: float, v_l: float, a_l: float, t: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leader position, speed and acceleration at times ``t`` from now.

    Constant acceleration ``a_l`` until the leader stops (exact piecewise
    kinematics; it then stays at rest). Positions are measured from the
    follower's current position, so the leader starts at ``gap``.

    Parameters
    ----------
    gap : float
        Current gap [m].
    v_l, a_l : float
        Leader speed [m/s] (clipped at 0) and acceleration [m/s^2].
    t : array_like
        Times from now [s], non-negative.

    Returns
    -------
    x_l, v_l, a_l : ndarray
    """
    tt = np.asarray(t, dtype=float)
    v0 = max(float(v_l), 0.0)
    if a_l < 0.0:
        t_stop = v0 / -a_l
        ts = np.minimum(tt, t_stop)
        # A time within 1 ns of the stop counts as stopped, as in mpc-qp's prediction: the
        # stage-end times are cumulative sums, and a stop on a stage end must not depend on
        # how the sum rounded (a = a_l or a = 0 at v = 0 in the target).
        moving = tt < t_stop - 1e-9
        x = gap + v0 * ts + 0.5 * a_l * ts * ts
        v = np.where(moving, v0 + a_l * ts, 0.0)
        acc = np.where(moving, a_l, 0.0)
    else:
        x = gap + v0 * tt + 0.5 * a_l * tt * tt
        v = v0 + a_l * tt
        acc = np.full_like(tt, float(a_l))
    return x, v, acc


class MpcNlpController(Controller):
    """Minimum-jerk MPC with the exact Eq. 12 headway (CasADi + IPOPT).

    The NLP is built once; each :meth:`step` sets its parameters (initial
    state, leader prediction, stage length ``h``, per-stage weights and
    targets, ``v_set``, cruise/follow switch) and warm-starts IPOPT from the
    previous plan re-sampled on the new stage grid. See the module docstring
    for the formulation, the time-scaled horizon, the leader handling and the
    fallback.

    Parameters
    ----------
    config : ControllerConfig
        ``dt``, ``horizon`` (N), limits, Eq. 12 parameters, ``p``, ``v_set``,
        ``detection_range``, ``arrival``. ``config.options`` may hold
        ``transcription`` (``"exact"`` or ``"radau"``), ``weights``
        (:class:`NlpWeights`), ``hold_steps`` (int, default 5), ``tol``
        (default 1e-8), ``max_iter`` (default 100), ``warm_multipliers``
        (bool, default True), ``uniform_stages`` (bool, default False: first
        stage ``dt``), ``jerk_output`` (``"interpolated"``, default, or
        ``"stage"``; only matters with uniform stages, see :meth:`step`),
        ``t_arrival_max`` (s, default 60: cap on the reaching time),
        ``engage_dv`` (m/s, default 0.5: closing speed an approach needs),
        ``time_gap_margin`` (s, default 0.05), ``ipopt`` (extra IPOPT options).

    Attributes
    ----------
    failures : int
        Steps on which the solver raised, failed or returned non-finite values.
    fallbacks : int
        Steps whose command came from a fallback.
    retries : int
        Steps on which the warm-started solve failed and the cold retry was needed.
    last_plan : Plan or None
        The newest successful plan.
    """

    name = "mpc-nlp"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        opts = dict(config.options)
        self.transcription = str(opts.get("transcription", "exact"))
        if self.transcription not in TRANSCRIPTIONS:
            raise ParameterError(
                f"controller.options.transcription = {self.transcription!r} unknown "
                f"(allowed: {', '.join(TRANSCRIPTIONS)})"
            )
        w = opts.get("weights", NlpWeights())
        if not isinstance(w, NlpWeights):
            raise ParameterError(f"controller.options.weights = {w!r} must be an NlpWeights")
        self.weights = w
        self.hold_steps = int(opts.get("hold_steps", 5))
        self.tol = float(opts.get("tol", 1e-8))
        self.max_iter = int(opts.get("max_iter", 100))
        self.warm_multipliers = bool(opts.get("warm_multipliers", True))
        self.ipopt_options = dict(opts.get("ipopt", {}))
        self.t_arrival_max = float(opts.get("t_arrival_max", 60.0))
        self.engage_dv = float(opts.get("engage_dv", 0.5))
        self.time_gap_margin = float(opts.get("time_gap_margin", 0.05))
        self.uniform_stages = bool(opts.get("uniform_stages", False))
        self.jerk_output = str(opts.get("jerk_output", "interpolated"))
        if self.jerk_output not in ("interpolated", "stage"):
            raise ParameterError(
                f"controller.options.jerk_output = {self.jerk_output!r} unknown (allowed: interpolated, stage)"
            )
        if self.hold_steps < 0 or self.max_iter < 1 or not (0.0 < self.tol < 1e-2):
            raise ParameterError("controller.options: hold_steps >= 0, max_iter >= 1, tol in (0, 0.01) required")
        for key in ("t_arrival_max", "engage_dv", "time_gap_margin"):
            val = getattr(self, key)
            if not (math.isfinite(val) and val >= 0.0):
                raise ParameterError(f"controller.options.{key} = {val!r} out of range (allowed: finite >= 0)")
        if self.t_arrival_max <= 0.0:
            raise ParameterError("controller.options.t_arrival_max must be > 0 s")
        for name in ("d", "d_l"):
            val = getattr(config, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ParameterError(f"controller.{name} = {val!r} out of range (allowed: > 0 m/s^2)")
        self.failures = 0
        self.fallbacks = 0
        self.retries = 0
        self.last_plan: Plan | None = None
        self._build()
        self.reset(Observation(t=0.0, v=0.0, a=0.0, gap=math.inf, v_l=0.0, a_l=0.0))

    # -- construction ---------------------------------------------------------
    def _build(self) -> None:
        cfg = self.config
        lim = cfg.limits
        n = cfg.horizon
        c_d, c_dl = 0.5 / cfg.d, 0.5 / cfg.d_l

        # Parameter vector layout (offsets kept for _params).
        sizes = {
            "init": 2,  # v0, a0 (the follower's position is 0 at the plan start)
            "hs": n,
            "xl": n + 1,
            "vl": n + 1,
            "rv": n,
            "ra": n,
            "ws": n,
            "wv": n,
            "wa": n,
            "follow": 1,
            "vset": 1,
        }
        self._poff: dict[str, tuple[int, int]] = {}
        off = 0
        for key, size in sizes.items():
            self._poff[key] = (off, off + size)
            off += size
        self._np = off
        par = ca.SX.sym("par", off)

        def pp(key: str) -> Any:
            lo, hi = self._poff[key]
            return par[lo:hi]

        v0, a0 = pp("init")[0], pp("init")[1]
        hs = pp("hs")
        xl, vl = pp("xl"), pp("vl")
        rv, ra = pp("rv"), pp("ra")
        ws, wv, wa = pp("ws"), pp("wv"), pp("wa")
        follow, vset = pp("follow")[0], pp("vset")[0]

        X = ca.SX.sym("X", 3, n + 1)  # rows: x, v, a
        U = ca.SX.sym("U", n)
        Sg = ca.SX.sym("Sg", n)  # time-gap slack, stages 1..N
        Sv = ca.SX.sym("Sv", n)  # v <= v_set slack, stages 1..N
        Z = ca.SX.sym("Z", 6 * n if self.transcription == "radau" else 0)

        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []

        def add(expr: Any, lo: float, hi: float) -> None:
            g.append(expr)
            lbg.extend([lo] * expr.shape[0])
            ubg.extend([hi] * expr.shape[0])

        add(X[:, 0] - ca.vertcat(0.0, v0, a0), 0.0, 0.0)
        if self.transcription == "exact":
            for k in range(n):
                xk, vk, ak, uk, h = X[0, k], X[1, k], X[2, k], U[k], hs[k]
                nxt = ca.vertcat(
                    xk + vk * h + ak * h**2 / 2 + uk * h**3 / 6,
                    vk + ak * h + uk * h**2 / 2,
                    ak + uk * h,
                )
                add(X[:, k + 1] - nxt, 0.0, 0.0)
        else:
            tau = np.concatenate([[0.0], np.asarray(ca.collocation_points(3, "radau"), dtype=float)])
            D = _lagrange_derivatives(tau)  # D[j, i] = l_i'(tau_j)
            Zm = ca.reshape(Z, 6, n)
            for k in range(n):
                Y = [X[:, k], Zm[0:3, k], Zm[3:6, k], X[:, k + 1]]
                for j in range(1, 4):
                    dy = sum((float(D[j, i]) * Y[i] for i in range(4)), ca.SX.zeros(3))
                    f = ca.vertcat(Y[j][1], Y[j][2], U[k])
                    add(dy - hs[k] * f, 0.0, 0.0)

        gap = xl - X[0, :].T
        vv = X[1, :].T
        aa = X[2, :].T
        headway = cfg.P + cfg.tau_d * vv + c_d * vv**2 - c_dl * vl**2
        e_s = (gap - headway)[1:]
        e_v = vv[1:] - rv
        e_a = aa[1:] - ra
        W = self.weights
        cost = ca.dot(hs, U**2)
        cost += ca.dot(ws, e_s**2) + ca.dot(wv, e_v**2) + ca.dot(wa, e_a**2)
        cost += W.slack[0] * ca.sum1(Sg) + W.slack[1] * ca.sumsqr(Sg)
        cost += W.vset_slack[0] * ca.sum1(Sv) + W.vset_slack[1] * ca.sumsqr(Sv)

        # Soft time gap and soft v <= v_set, only when following (follow = 1).
        # The margin keeps the realised time gap above the limit although the constraint is
        # soft and imposed at the stage ends only; no margin where the profile has no time gap.
        tg = lim.time_gap + (self.time_gap_margin if lim.time_gap > 0.0 else 0.0)
        add(follow * (gap[1:] - tg * vv[1:]) + Sg, 0.0, math.inf)
        add(follow * (vv[1:] - vset) - Sv, -math.inf, 0.0)
        self._jerk_const = lim.jerk_is_constant
        if not lim.jerk_is_constant:
            jl = ca.vertcat(*[lim.jerk_limit_expr(vv[k]) for k in range(n)])
            add(jl - U, 0.0, math.inf)
            add(jl + U, 0.0, math.inf)

        w = ca.vertcat(ca.vec(X), U, Sg, Sv, Z)
        self._nw = w.shape[0]
        self._lbg = np.array(lbg)
        self._ubg = np.array(ubg)
        nlp = {"x": w, "p": par, "f": cost, "g": ca.vertcat(*g)}
        base: dict[str, Any] = {
            "print_level": 0,
            "sb": "yes",
            "tol": self.tol,
            "max_iter": self.max_iter,
            # The ACC limits are hard: do not let IPOPT relax the bounds.
            "bound_relax_factor": 0.0,
            # No automatic scaling: IPOPT's gradient-based scaling divides the objective by
            # up to ~1e5 here (large terminal weights), and tol then means a 1e-3 m plan
            # error on the paper's approach instead of 1e-5 m (measured).
            "nlp_scaling_method": "none",
            "mu_strategy": "adaptive",
        }
        base.update(self.ipopt_options)
        warm = dict(base)
        warm.update(
            {
                "warm_start_init_point": "yes",
                "warm_start_bound_push": 1e-6,
                "warm_start_slack_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6,
                "mu_init": 1e-4,
            }
        )
        self._solver_cold = ca.nlpsol("mpc_nlp_cold", "ipopt", nlp, {"print_time": False, "ipopt": base})
        self._solver_warm = ca.nlpsol("mpc_nlp_warm", "ipopt", nlp, {"print_time": False, "ipopt": warm})
        self._plan_fun = ca.Function("mpc_nlp_headway", [w, par], [headway])

    # -- public API -------------------------------------------------------------
    def reset(self, obs: Observation) -> None:
        """Forget the previous run: engagement, plans, leader memory, counters."""
        self.failures = 0
        self.fallbacks = 0
        self.retries = 0
        self.last_plan = None
        self._t_arr: float | None = None
        self._plan_step = 0  # steps since last_plan was made
        self._prev_obs: Observation | None = None
        self._prev_jerk = 0.0
        self._leader_mem: tuple[float, float, float, float] | None = None  # t, gap, v_l, a_l
        self._odo = 0.0  # follower displacement since the leader memory was taken
        self._missing = 0
        self._warm: dict[str, FloatArray] | None = None

    def plan(self, obs: Observation, t_rem: float | None = None) -> Plan:
        """Build and solve the open-loop NLP for one observation (cold start).

        Does not change the controller's state. The remaining time to arrival
        is ``t_rem`` when given; otherwise it follows the controller's current
        engagement, or is computed as at engagement (``p L / dv``, 0 when no
        reaching time exists).

        Parameters
        ----------
        obs : Observation
            The observation; a leader beyond ``detection_range``, ``inf`` or NaN
            gives a cruise plan.
        t_rem : float, optional
            Remaining time to the planned arrival [s].

        Returns
        -------
        Plan
        """
        mode = "follow" if self._in_range(obs) else "cruise"
        if t_rem is None:
            if mode != "follow":
                t_rem = 0.0
            elif self._t_arr is not None:
                t_rem = max(self._t_arr - obs.t, 0.0)
            else:
                t_rem = self._reaching_time(obs)
        return self._solve(obs, mode, max(float(t_rem), 0.0), self.config.v_set, warm=None)

    def step(self, obs: Observation) -> Command:
        """The jerk to hold over ``[obs.t, obs.t + dt]``; never raises for solver problems.

        With the default stage grid the first stage is exactly one control
        step, so the command is the plan's ``u_0`` (then clipped). With
        ``uniform_stages`` the first stage is ``h = T_h / N > dt``: the stage
        jerks are then the stage means of a smooth optimal jerk, and
        ``jerk_output == "interpolated"`` (default) reads the mean over
        ``[0, dt]`` as ``u_0 + (u_1 - u_0) (dt - h) / (2 h)`` (linear
        interpolation between stage midpoints, O(h^2)); ``"stage"`` holds
        ``u_0``, which applies the jerk of ``h / 2`` later (measured 0.14 m /
        0.031 m/s against the quintic at N = 50, versus 0.002 m / 0.0005 m/s).
        """
        cfg = self.config
        self._update_odometer(obs)
        if not (math.isfinite(obs.v) and math.isfinite(obs.a) and math.isfinite(obs.t)):
            # Without the own state nothing can be planned: hold the acceleration.
            self.failures += 1
            return self._finish(obs, self._fallback_cmd(obs, None, "own state not finite"))

        eff, leader = self._effective_observation(obs)
        v_set = cfg.v_set
        if leader == "none":
            mode = "cruise"
            self._t_arr = None
        elif leader == "lost":
            mode = "cruise"
            self._t_arr = None
            v_set = min(cfg.v_set, max(obs.v, 0.0))  # cautious: never speed up blind
        else:
            mode = "follow"
        t_rem = 0.0
        if mode == "follow":
            t_rem, self._t_arr = self._t_rem(eff, self._t_arr)
        plan = self._solve(eff, mode, t_rem, v_set, warm=self._warm_guess(eff))
        if plan._raw.get("retried"):
            self.retries += 1
        info: dict[str, Any] = {
            "solve_time_s": plan.solve_time_s,
            "status": plan.status,
            "iterations": plan.iterations,
            "t_arrival": self._t_arr,
            "t_rem": t_rem,
            "h": plan.h,
            "leader": leader,
        }
        if not plan.success:
            self.failures += 1
            cmd = self._fallback_cmd(eff, info, plan.status)
            return self._finish(obs, cmd)
        self.last_plan = plan
        self._plan_step = 0
        self._warm = plan._raw
        u_plan = float(plan.jerk[0])
        h0 = float(plan.hs[0])
        if self.jerk_output == "interpolated" and plan.jerk.size > 1 and h0 > cfg.dt * (1.0 + 1e-9):
            u_plan += (float(plan.jerk[1]) - u_plan) * (cfg.dt - h0) / (2.0 * h0)
        u = self._clip(u_plan, obs)
        info["plan_jerk"] = float(plan.jerk[0])
        return self._finish(obs, Command(jerk=u, mode=mode, solver_ok=True, fallback=False, info=info))

    # -- internals --------------------------------------------------------------
    def _in_range(self, obs: Observation) -> bool:
        return obs.has_leader and obs.gap <= self.config.detection_range

    def _reaching_time(self, obs: Observation) -> float:
        """``p L / dv`` capped at ``t_arrival_max``; 0 when no reaching time exists (dv <= 0 or L <= 0).

        The cap keeps the stage length at ``T_h / N <= 1.2 s``: as ``dv -> 0+``
        the reaching time blows up, and a 110 s horizon has 2.2 s stages and no
        gap tracking for 100 s, so a leader that brakes meanwhile is met only
        through the time-gap constraint (measured: a collision on leader_brake).
        """
        dv = obs.v - obs.v_l
        L = obs.gap - self.config.headway(obs.v_l, obs.v_l)
        if dv > 0.0 and L > 0.0:
            return min(self.config.p * L / dv, self.t_arrival_max)
        return 0.0

    def _t_rem(self, obs: Observation, t_arr: float | None) -> tuple[float, float | None]:
        """Remaining time to arrival and the (possibly new) planned arrival time.

        An approach engages only when the follower closes in faster than
        ``engage_dv`` (and ``L > 0``); below that the controller regulates
        (``T_rem = 0``), which already closes small mismatches gently. Engaging
        on any ``dv > 0`` started 60-110 s approaches on numerical noise in
        steady following, and after a catch-up from behind. A planned arrival
        is dropped when the follower gets inside the target headway
        (``L <= 0``) before it: the approach was planned for a leader that has
        since braked or been replaced by a cut-in, and regulation reacts at once.
        """
        cfg = self.config
        dv = obs.v - obs.v_l
        if cfg.arrival == "replan":
            tr = self._reaching_time(obs) if dv > self.engage_dv else 0.0
            return tr, (obs.t + tr if tr > 0.0 else None)
        L = obs.gap - cfg.headway(obs.v_l, obs.v_l)
        if t_arr is not None and obs.t < t_arr and L <= 0.0:
            t_arr = None
        if (t_arr is None or obs.t >= t_arr) and dv > self.engage_dv:
            tr = self._reaching_time(obs)
            if tr > 0.0:
                t_arr = obs.t + tr
        return (max(t_arr - obs.t, 0.0) if t_arr is not None else 0.0), t_arr

    def _effective_observation(self, obs: Observation) -> tuple[Observation, str]:
        """The observation to plan on and the leader status (seen/held/lost/none)."""
        if obs.has_leader:
            self._leader_mem = (obs.t, obs.gap, obs.v_l, obs.a_l)
            self._odo = 0.0
            self._missing = 0
            return obs, ("seen" if obs.gap <= self.config.detection_range else "none")
        if math.isinf(obs.gap) and obs.gap > 0.0:
            self._leader_mem = None
            self._missing = 0
            return obs, "none"
        # NaN somewhere: the leader is missing, not gone.
        self._missing += 1
        if self._leader_mem is not None and self._missing <= self.hold_steps:
            t0, g0, vl0, al0 = self._leader_mem
            xl, vl, al = leader_prediction(g0, vl0, al0, np.array([max(obs.t - t0, 0.0)]))
            eff = Observation(t=obs.t, v=obs.v, a=obs.a, gap=float(xl[0]) - self._odo, v_l=float(vl[0]),
                              a_l=float(al[0]))
            if eff.gap <= self.config.detection_range:
                return eff, "held"
        return obs, "lost"

    def _update_odometer(self, obs: Observation) -> None:
        prev = self._prev_obs
        if prev is not None and all(math.isfinite(z) for z in (prev.v, prev.a, obs.t, prev.t)):
            dt = max(obs.t - prev.t, 0.0)
            # Exact displacement under the jerk we commanded over the last step.
            self._odo += prev.v * dt + 0.5 * prev.a * dt * dt + self._prev_jerk * dt**3 / 6.0

    def _finish(self, obs: Observation, cmd: Command) -> Command:
        self._prev_obs = obs
        self._prev_jerk = float(cmd.jerk) if cmd.jerk is not None else 0.0
        self._plan_step += 1
        return cmd

    def _jerk_limit(self, v: float) -> float:
        return self.config.limits.jerk_limit_at(max(v, 0.0))

    def _clip(self, u: float, obs: Observation) -> float:
        """Clip to what keeps a within limits over one step, then to the jerk limit.

        The jerk limit has the last word: an acceleration outside its limits is
        brought back at the largest admissible jerk.
        """
        a = obs.a if math.isfinite(obs.a) else 0.0
        v = obs.v if math.isfinite(obs.v) else 0.0
        return clip_jerk(u, a, self._jerk_limit(v), self.config)

    def _fallback_cmd(self, obs: Observation, info: dict[str, Any] | None, why: str) -> Command:
        self.fallbacks += 1
        info = dict(info or {})
        info.setdefault("solve_time_s", 0.0)
        info.setdefault("status", why)
        info.setdefault("iterations", -1)
        info.setdefault("t_arrival", self._t_arr)
        plan = self.last_plan
        # The previous plan only while the follower is not inside the target headway: a plan
        # made before the leader braked keeps coasting into it (measured on leader_brake:
        # 42 fallback steps at zero jerk, then a collision).
        inside = obs.has_leader and math.isfinite(obs.v) and obs.gap < self.config.headway(obs.v, obs.v_l)
        if plan is not None and self._plan_step < self.config.horizon and math.isfinite(obs.t) and not inside:
            # The previous plan, one step further on (it was made _plan_step steps ago).
            u = plan.state_at(obs.t)[3]
            info["fallback_kind"] = "previous_plan"
        else:
            lim = self.config.limits
            a = obs.a if math.isfinite(obs.a) else 0.0
            v = obs.v if math.isfinite(obs.v) else 0.0
            close = obs.has_leader and obs.gap < self.config.headway(v, obs.v_l)
            a_target = lim.a_min if close else 0.0
            if not math.isfinite(a_target):
                a_target = FALLBACK_DECEL  # no limit profile: brake at a typical comfortable maximum
            # Not commands.braking_jerk: without a finite jerk limit this law is unbounded
            # (braking_jerk substitutes FALLBACK_JERK).
            u = brake_jerk(a, a_target, self._jerk_limit(v), self.config.dt)
            info["fallback_kind"] = "braking_law"
        u = self._clip(u, obs)
        return Command(jerk=u, mode="fallback", solver_ok=False, fallback=True, info=info)

    def _warm_guess(self, obs: Observation) -> dict[str, FloatArray] | None:
        return self._warm if self._warm is not None and self.last_plan is not None else None

    def _stage_lengths(self, t_h: float) -> FloatArray:
        """Stage lengths over a horizon ``t_h >= N dt``.

        The first stage is one control step and the other ``N - 1`` share the
        rest equally, so ``u_0`` is exactly the jerk held over the applied step
        and the first constraints (acceleration, time gap) sit at ``t + dt``:
        with ``N`` equal stages of up to 1.2 s the plan reacted to a braking
        leader one long stage late. ``uniform_stages`` gives ``N`` equal stages
        (the grid of the quintic-reproduction analysis).
        """
        n, dt = self.config.horizon, self.config.dt
        if self.uniform_stages:
            return np.full(n, t_h / n)
        hs = np.full(n, (t_h - dt) / (n - 1))
        hs[0] = dt
        return hs

    def _params(
        self, obs: Observation, mode: str, t_rem: float, v_set: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Parameter vector, stage lengths, stage-end times and the leader prediction."""
        cfg = self.config
        n = cfg.horizon
        W = self.weights
        t_h = max(t_rem, n * cfg.dt) if mode == "follow" else n * cfg.dt
        hs = self._stage_lengths(t_h)
        tk = np.concatenate(([0.0], np.cumsum(hs)))
        tk[-1] = t_h  # exact end time (the cumulative sum rounds)
        par = np.zeros(self._np)

        def put(key: str, val: npt.ArrayLike) -> None:
            lo, hi = self._poff[key]
            par[lo:hi] = val

        put("init", [max(obs.v, 0.0), obs.a])
        put("hs", hs)
        put("vset", v_set)
        if mode == "follow":
            xl, vl, al = leader_prediction(obs.gap, obs.v_l, obs.a_l, tk)
            post = (tk[1:] >= t_rem - 1e-9).astype(float)
            put("xl", xl)
            put("vl", vl)
            put("rv", vl[1:])
            put("ra", al[1:])
            ws, wv, wa = (post * wi * hs for wi in W.stage)
            # Terminal weights: terminal_gain times the minimum-jerk stiffness of the horizon.
            frac = min(t_rem / t_h, 1.0)
            K = W.regulation_gain * (W.terminal_gain / W.regulation_gain) ** frac
            ws[-1] += K * 720.0 / t_h**5
            wv[-1] += K * 192.0 / t_h**3
            wa[-1] += K * 9.0 / t_h
            put("ws", ws)
            put("wv", wv)
            put("wa", wa)
            put("follow", 1.0)
        else:
            xl = np.zeros(n + 1)
            vl = np.zeros(n + 1)
            al = np.zeros(n + 1)
            put("rv", np.full(n, v_set))
            put("ra", 0.0)
            put("ws", 0.0)
            put("wv", W.cruise[0] * hs)
            put("wa", W.cruise[1] * hs)
            put("follow", 0.0)
        return par, hs, tk, xl, vl, al

    def _bounds(self, obs: Observation, tk: FloatArray) -> tuple[FloatArray, FloatArray]:
        cfg = self.config
        lim = cfg.limits
        n = cfg.horizon
        nx = 3 * (n + 1)
        lbx = np.full(self._nw, -np.inf)
        ubx = np.full(self._nw, np.inf)
        jmax = lim.jerk_max
        a0 = obs.a
        # Acceleration limits, widened only as far as an initial acceleration
        # outside them cannot be brought back at the jerk limit (keeps the NLP feasible).
        lo = np.full(n + 1, lim.a_min)
        hi = np.full(n + 1, lim.a_max)
        if math.isfinite(jmax):
            lo = np.minimum(lo, a0 + jmax * tk)
            hi = np.maximum(hi, a0 - jmax * tk)
        else:
            lo[0], hi[0] = min(lo[0], a0), max(hi[0], a0)
        lbx[2:nx:3] = lo
        ubx[2:nx:3] = hi
        lbx[1:nx:3] = 0.0  # v >= 0
        if self._jerk_const and math.isfinite(jmax):
            lbx[nx : nx + n] = -jmax
            ubx[nx : nx + n] = jmax
        lbx[nx + n : nx + 3 * n] = 0.0  # slacks
        return lbx, ubx

    def _initial_guess(self, obs: Observation, tk: FloatArray, warm: dict[str, FloatArray] | None) -> FloatArray:
        cfg = self.config
        n = cfg.horizon
        nx = 3 * (n + 1)
        w0 = np.zeros(self._nw)
        prev = self.last_plan
        if warm is not None and prev is not None:
            # Previous plan re-sampled on the new stage grid (the stage lengths
            # change every step with the shrinking horizon, so a plain shift by
            # one stage would put every node at the wrong time).
            tt = np.asarray(obs.t + tk, dtype=float)
            _, xs, vs, as_ = _eval_plan(prev.t, prev.x, prev.v, prev.a, prev.jerk, tt)
            xs = xs - xs[0]
            mid = np.asarray(obs.t + 0.5 * (tk[:-1] + tk[1:]), dtype=float)
            us = _eval_plan(prev.t, prev.x, prev.v, prev.a, prev.jerk, mid)[0]
            X = np.vstack([xs, vs, as_])
            X[1, 0], X[2, 0] = max(obs.v, 0.0), obs.a
            w0[:nx] = X.T.ravel()
            w0[nx : nx + n] = [r[3] for r in us]
        else:
            # Coasting at the current speed.
            v0 = max(obs.v, 0.0)
            w0[:nx] = np.vstack([v0 * tk, np.full(n + 1, v0), np.zeros(n + 1)]).T.ravel()
        if self.transcription == "radau":
            # Interior collocation values: interpolate the stage ends linearly.
            X = w0[:nx].reshape(n + 1, 3)
            tau = np.asarray(ca.collocation_points(3, "radau"), dtype=float)[:2]
            z = np.concatenate([(1 - s) * X[:-1] + s * X[1:] for s in tau], axis=1)  # (n, 6)
            w0[nx + 3 * n :] = z.ravel()
        return w0

    def _call(
        self, solver: Any, args: dict[str, Any]
    ) -> tuple[str, bool, int, FloatArray, float, dict[str, Any], float]:
        """One IPOPT call: (status, ok, iterations, solution, objective, multipliers, wall time)."""
        status, ok, iters, obj = "unknown", False, -1, math.nan
        wopt = np.full(self._nw, np.nan)
        raw: dict[str, Any] = {}
        t0 = time.perf_counter()
        try:
            sol = solver(**args)
            elapsed = time.perf_counter() - t0
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
            ok = bool(stats.get("success", False))
            iters = int(stats.get("iter_count", -1))
            wopt = np.asarray(sol["x"], dtype=float).ravel()
            obj = float(sol["f"])
            raw = {
                "lam_x": np.asarray(sol["lam_x"], dtype=float).ravel(),
                "lam_g": np.asarray(sol["lam_g"], dtype=float).ravel(),
            }
        except Exception as exc:
            elapsed = time.perf_counter() - t0
            status = f"exception: {type(exc).__name__}: {exc}"
            ok = False
        if ok and not (np.all(np.isfinite(wopt)) and math.isfinite(obj)):
            ok, status = False, status + " (non-finite solution)"
        return status, ok, iters, wopt, obj, raw, elapsed

    def _solve(
        self, obs: Observation, mode: str, t_rem: float, v_set: float, warm: dict[str, FloatArray] | None
    ) -> Plan:
        n = self.config.horizon
        nx = 3 * (n + 1)
        par, hs, tk, xl, vl, al = self._params(obs, mode, t_rem, v_set)
        lbx, ubx = self._bounds(obs, tk)
        w0 = self._initial_guess(obs, tk, warm)
        args: dict[str, Any] = {"x0": w0, "p": par, "lbx": lbx, "ubx": ubx, "lbg": self._lbg, "ubg": self._ubg}
        retried = False
        if warm is not None:
            wargs = dict(args)
            if self.warm_multipliers:
                wargs["lam_x0"] = warm["lam_x"]
                wargs["lam_g0"] = warm["lam_g"]
            status, ok, iters, wopt, obj, raw, elapsed = self._call(self._solver_warm, wargs)
            if not ok:
                # The warm start (tiny mu_init and bound pushes) is fragile when the problem
                # changed abruptly (a leader starts braking, a cut-in): measured on
                # leader_brake, max_iter from the warm start where a cold start from the
                # same primal guess converges in ~20 iterations. Retry cold once.
                first = status
                status, ok, iters2, wopt, obj, raw, el2 = self._call(self._solver_cold, args)
                iters, elapsed, retried = iters + max(iters2, 0), elapsed + el2, True
                status = f"{status} (cold retry after warm {first})"
        else:
            status, ok, iters, wopt, obj, raw, elapsed = self._call(self._solver_cold, args)
        raw["retried"] = retried
        X = wopt[:nx].reshape(n + 1, 3).T if wopt.size >= nx else np.full((3, n + 1), np.nan)
        U = wopt[nx : nx + n] if wopt.size >= nx + n else np.full(n, np.nan)
        if ok:
            headway = np.asarray(self._plan_fun(wopt, par), dtype=float).ravel()
        else:
            headway = np.full(n + 1, np.nan)
        return Plan(
            t=np.asarray(obs.t + tk, dtype=float),
            gap=xl - X[0] if mode == "follow" else np.full(n + 1, np.inf),
            v=X[1].copy(),
            a=X[2].copy(),
            jerk=np.asarray(U, dtype=float).copy(),
            x=X[0].copy(),
            x_l=xl,
            v_l=vl,
            a_l=al,
            headway=headway,
            h=float(hs[-1]),
            hs=hs,
            t_rem=t_rem,
            mode=mode,
            status=status,
            success=ok,
            iterations=iters,
            solve_time_s=elapsed,
            objective=obj,
            _raw=raw,
        )


def _lagrange_derivatives(nodes: FloatArray) -> FloatArray:
    """``D[j, i] = l_i'(nodes[j])`` for the Lagrange basis on ``nodes``."""
    m = len(nodes)
    D = np.zeros((m, m))
    for i in range(m):
        others = [nodes[q] for q in range(m) if q != i]
        coef = np.poly(others) / np.prod([nodes[i] - o for o in others])
        D[:, i] = np.polyval(np.polyder(coef), nodes)
    return D
