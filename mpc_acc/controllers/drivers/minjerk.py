"""The minimum-jerk driver model: the paper's quintic for the approach, and minimum-jerk following.

Every step the driver makes minimum-jerk plans from the current state and
commands the mean jerk of the most cautious one (the smallest) over the next
step, so the acceleration at the end of the step is that plan's. Each plan is
a quintic (Eq. 11) between the current state and a target state; the target
of the following plan is the paper's (Eqs. 12-13): zero relative speed and
acceleration and the proper headway ``S(v_T, v_T)`` behind the leader,
predicted with constant acceleration and a stop at zero speed.

Plans
-----
follow
    The quintic to the target following state at the reaching time ``T``:

    *approach* (the paper's case, ``dv = v - v_l > 0`` and ``L = gap - S(v_l,
    v_l) > 0``): ``T = max(p L / dv, T_min)`` (Eq. 20 with a floor), used only
    while ``p L / dv <= T_max``. With ``arrival = "fixed"`` the arrival
    ``t + T`` is set at engagement and the horizon shrinks, so an undisturbed
    closed loop follows the closed-form quintic of Eq. 14; with ``"replan"`` it
    is recomputed every step.

    *regulation* (everything else: ``dv ~ 0``, opening, inside the headway,
    after an arrival): the rest-to-rest quintic that cancels the gap error and
    the speed difference over ``T = sqrt((10 / sqrt 3) L / a_c)`` for ``L > 0``
    (its peak acceleration is then the comfort acceleration ``a_c`` of
    :data:`COMFORT_ACCEL`), bounded to ``[T_min, T_max]``; ``T_min`` inside
    the headway. Receding: ``T`` is recomputed every step.

    *headway check*: a plan whose predicted gap (sampled at
    :data:`SAMPLES` times over its horizon) falls below the target headway
    ``S(v_l(t), v_l(t))`` of the predicted leader by more than ``gap_tol``
    beyond the deficit it starts with is shortened (``T`` times
    :data:`SHORTEN`, not below ``T_min``); an approach that still intrudes is
    replaced by the regulation.

    *re-engagement* (``arrival = "fixed"``): an engaged approach is dropped and
    a new plan is made from the current state as soon as the world leaves the
    plan: the gap or the leader's speed differs from what was predicted at
    engagement by more than ``gap_tol`` or ``speed_tol``, the quintic
    recomputed from the current state needs a jerk that differs from the
    engaged plan's by more than ``jerk_tol`` (near the arrival a small
    departure would otherwise need a large correction), the recomputed plan
    fails the headway check, or the arrival is less than a step away.
stop
    A braking leader (``a_l < 0``) predicted to stop within ``T_max``: the
    quintic to rest ``P`` behind the point where it stops, over the p-law
    reaching time of an approach to a stopped leader, ``T = max(p D / v,
    t_stop, T_min)`` with ``D`` the distance to that point. It makes the
    driver brake early for a leader that is braking to a stop (the follow plan
    only looks ``T`` ahead and would end at a moving target).
cruise
    Free road (or a leader beyond ``detection_range``): a minimum-jerk change
    of speed to ``v_set`` (position free, so the jerk is linear) over
    ``max(T_min, 0.75 |v_set - v| / a_c)``; recomputed every step it settles
    at the comfort acceleration ``a_c``. It also bounds the follow plan from
    above (the smaller jerk is commanded), which makes the hand-over continuous.

Standstill: behind a stopped leader the target is the standstill gap ``P``;
the driver stays at rest (the plant cannot reverse) and moves off when the
leader leaves and the gap error grows.

Bounds and why
--------------
``T_min = regulation_time`` (4 s): the receding quintic of horizon ``T`` is
the linear law ``jerk = 60 e / T^3 + 36 de/dt / T^2 + 9 d2e/dt2 / T`` on the
gap error ``e``, with closed-loop roots ``(-3.64, -2.68 +- 3.05 j) / T``
(damping 0.66). At 4 s a 1 m/s speed difference asks 36/16 = 2.25 m/s^3,
within the 2.5 m/s^3 jerk limit (``T >= sqrt(36 / 2.5) = 3.8 s``).
``T_max = max_time`` (60 s): the paper's longest approach takes 43.6 s
(Figs. 1-3); the constant-acceleration prediction of the leader is not
credible much beyond that (mpc-qp and mpc-nlp cap their arrival at 60 s too).

Beyond the comfort limits
-------------------------
The command is clipped to the jerk limit of the profile and to accelerations
in ``[min(a_min, -d), a_max]``: when a plan asks for more braking than the
comfort limit ``a_min`` the driver brakes harder, up to its own maximum
deceleration ``d`` of Eq. 12 (the deceleration its headway is built on), as a
human would; such steps are counted (``beyond_comfort``) and the metrics count
them as limit violations. Clipped steps are counted (``clipped``). It is not
shielded (a model of a driver).

Shared parts
------------
The headway (:func:`~mpc_acc.approach.headway.target_headway`), the leader
prediction (:func:`~mpc_acc.controllers.common.prediction.leader_state` with
``stop_test="speed"``) and the clip
(:func:`~mpc_acc.controllers.common.commands.clip_jerk`) are the laws' common
ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from mpc_acc.approach.closed_form import evaluate, quintic_coefficients, quintic_leading
from mpc_acc.approach.headway import target_headway
from mpc_acc.constants import MIN_TF
from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import clip_jerk
from mpc_acc.controllers.common.prediction import leader_state
from mpc_acc.controllers.options import Options, option

__all__ = ["COMFORT_ACCEL", "ENGAGE_DV", "SAMPLES", "SHORTEN", "MinJerkController", "MinJerkOptions"]

ENGAGE_DV = 1e-9  # [m/s]
"""Closing speed an approach needs: any that is not rounding noise (mpc-qp and mpc-nlp: 0.5 m/s)."""

COMFORT_ACCEL = 1.0  # [m/s^2]
"""Peak acceleration of the regulation and the cruise: a gentle one (IDM's ``a_max`` in this package)."""

REST_TO_REST = 10.0 / math.sqrt(3.0)
"""Peak acceleration of the rest-to-rest quintic over a distance ``e`` in ``T``, in units of ``e / T^2``."""

SAMPLES = 8
"""Times at which the headway check compares a plan's gap with the target headway (``T k / 8``)."""

SHORTEN = 0.7
"""Factor by which the headway check shortens a plan that intrudes (at most 8 times from 60 s to 4 s)."""

Leading = tuple[float, float, float]


def _quintic_accel(v0: float, a0: float, xT: float, vT: float, aT: float, T: float, t: float) -> float:
    """Acceleration at ``t`` of the minimum-jerk quintic to ``(xT, vT, aT)`` at ``T``.

    :func:`~mpc_acc.approach.closed_form.quintic_coefficients` and
    :func:`~mpc_acc.approach.closed_form.evaluate` for one state, in Python floats and the same
    order of operations, without numpy's per-call cost (~100 us a step). Equal to rounding.
    Raises ``ZeroDivisionError`` or ``OverflowError`` where numpy would give inf.
    """
    c0, c1, c2 = quintic_leading(v0, a0, xT, vT, aT, T)
    return float(((20.0 * c0 * t + 12.0 * c1) * t + 6.0 * c2) * t + 2.0 * (0.5 * a0))


@dataclass(frozen=True)
class MinJerkOptions(Options):
    """Options of :class:`MinJerkController` (the driver's parameters p, P, tau_d, d, d_l are the scenario's).

    Attributes
    ----------
    regulation_time : float
        Shortest reaching time ``T_min`` of any plan, and the horizon of the regulation inside the headway [s].
    max_time : float
        Longest reaching time ``T_max`` [s]; an approach with ``p L / dv`` beyond it is regulated instead.
    gap_tol : float
        Departure of the gap from the engaged plan, and intrusion into the target headway, tolerated [m].
    speed_tol : float
        Departure of the leader's speed from its prediction at engagement tolerated [m/s].
    jerk_tol : float
        Departure of the replanned jerk from the engaged plan's tolerated [m/s^3].
    """

    # At least MIN_TF: the quintic's coefficients grow as 1 / T^5 (a subnormal T divided by zero).
    regulation_time: float = option(4.0, lo=MIN_TF, hi=1e4,
                                    doc="shortest reaching time, the regulation's horizon inside the headway [s]")
    max_time: float = option(60.0, lo=MIN_TF, hi=1e6, doc="longest reaching time [s]")
    gap_tol: float = option(1.0, lo=0.0, hi=1e3, lo_open=True,
                            doc="gap departure from the plan and headway intrusion tolerated [m]")
    speed_tol: float = option(0.5, lo=0.0, hi=1e3, lo_open=True,
                              doc="departure of the leader's speed from its prediction tolerated [m/s]")
    jerk_tol: float = option(0.5, lo=0.0, hi=1e3, lo_open=True,
                             doc="departure of the replanned jerk from the plan's tolerated [m/s^3]")


class _Plan:
    """An engaged approach: the quintic and the leader's prediction made at engagement."""

    __slots__ = ("a0", "a_l0", "c", "gap0", "t0", "t_arr", "v0", "v_l0")

    def __init__(self, obs: Observation, t_arr: float, c: Leading) -> None:
        self.t0, self.t_arr = obs.t, t_arr
        self.gap0, self.v_l0, self.a_l0, self.v0, self.a0 = obs.gap, obs.v_l, obs.a_l, obs.v, obs.a
        self.c = c

    def accel(self, tau: float) -> float:
        """The plan's acceleration ``tau`` after engagement [m/s^2]."""
        c0, c1, c2 = self.c
        return ((20.0 * c0 * tau + 12.0 * c1) * tau + 6.0 * c2) * tau + self.a0

    def departure(self, obs: Observation) -> tuple[float, float]:
        """Gap [m] and leader speed [m/s] now minus what the plan predicted for now."""
        tau = obs.t - self.t0
        c0, c1, c2 = self.c
        x_f = (((c0 * tau + c1) * tau + c2) * tau + 0.5 * self.a0) * tau * tau + self.v0 * tau
        x_l, v_l, _ = leader_state(self.v_l0, self.a_l0, tau, stop_test="speed")
        return obs.gap - (self.gap0 + x_l - x_f), obs.v_l - v_l


class MinJerkController(Controller):
    """The minimum-jerk driver model: the paper's approach and minimum-jerk following.

    Parameters
    ----------
    config : ControllerConfig
        ``p``, ``P``, ``tau_d``, ``d``, ``d_l``, ``arrival``, ``v_set``,
        ``detection_range``, ``limits``, ``dt`` and the options of
        :class:`MinJerkOptions` are used.

    Attributes
    ----------
    clipped : int
        Steps whose command was clipped.
    beyond_comfort : int
        Steps that commanded a deceleration beyond the profile's ``a_min`` (at most ``d``).
    replans : int
        Engaged approaches dropped before their arrival because the world left the plan.
    """

    name = "minjerk"
    Options = MinJerkOptions

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self.options = MinJerkOptions.from_mapping(config.options, owner=self.name)
        self.t_reg = self.options.regulation_time
        self.t_max = self.options.max_time
        self.failures = 0
        self.fallbacks = 0
        self.clipped = 0
        self.beyond_comfort = 0
        self.replans = 0
        self._hw = (config.P, config.tau_d, config.d, config.d_l)
        self._fixed = config.arrival == "fixed"
        self._plan: _Plan | None = None
        lim = config.limits
        # The driver brakes beyond the comfort limit, up to its own maximum deceleration d of Eq. 12.
        self._clip_config = replace(config, limits=replace(lim, a_min=min(lim.a_min, -config.d)))

    @property
    def t_arrival(self) -> float | None:
        """The arrival time of the engaged approach [s] (``arrival = "fixed"``), or None."""
        return self._plan.t_arr if self._plan is not None else None

    def reset(self, obs: Observation) -> None:
        """Forget the engaged approach and the counters."""
        self._plan = None
        self.failures = self.fallbacks = self.clipped = self.beyond_comfort = self.replans = 0

    def _target(self, obs: Observation, T: float) -> tuple[float, float, float]:
        """The target following state ``T`` ahead, from the follower's position now (Eq. 13)."""
        P, tau_d, d, d_l = self._hw
        dx_l, vT, aT = leader_state(obs.v_l, obs.a_l, T, stop_test="speed")
        return obs.gap + dx_l - target_headway(vT, vT, P, tau_d, d, d_l), vT, aT

    def _leading(self, obs: Observation, T: float) -> Leading:
        xT, vT, aT = self._target(obs, T)
        return quintic_leading(float(obs.v), float(obs.a), float(xT), float(vT), float(aT), float(T))

    def _intrusion(self, obs: Observation, c: Leading, T: float) -> float:
        """Least predicted gap minus the target headway of the predicted leader over the plan [m]."""
        P, tau_d, d, d_l = self._hw
        c0, c1, c2 = c
        v0, a0 = obs.v, obs.a
        worst = math.inf
        for k in range(1, SAMPLES + 1):
            tau = T * k / SAMPLES
            x_f = (((c0 * tau + c1) * tau + c2) * tau + 0.5 * a0) * tau * tau + v0 * tau
            x_l, v_l, _ = leader_state(obs.v_l, obs.a_l, tau, stop_test="speed")
            v_l = max(v_l, 0.0)
            worst = min(worst, obs.gap + x_l - x_f - target_headway(v_l, v_l, P, tau_d, d, d_l))
        return worst

    def _admissible(self, obs: Observation, c: Leading, T: float, L: float) -> bool:
        """The headway check: the plan intrudes no deeper than ``gap_tol`` beyond the deficit it starts with."""
        try:
            return self._intrusion(obs, c, T) >= min(L, 0.0) - self.options.gap_tol
        except OverflowError:
            return False

    def _fit(self, obs: Observation, T: float, L: float) -> tuple[float, Leading, bool]:
        """``T``, shortened by :data:`SHORTEN` (not below ``T_min``) until the plan passes the headway check."""
        while True:
            c = self._leading(obs, T)
            ok = self._admissible(obs, c, T, L)
            if ok or T <= self.t_reg:
                return T, c, ok
            T = max(SHORTEN * T, self.t_reg)

    def regulation_time(self, L: float) -> float:
        """Reaching time of the regulation for the excess gap ``L`` [s]: comfort-bounded, in ``[T_min, T_max]``."""
        T = math.sqrt(REST_TO_REST * L / COMFORT_ACCEL) if L > 0.0 else 0.0
        return min(max(T, self.t_reg), self.t_max)

    def approach_time(self, L: float, dv: float) -> float:
        """Reaching time of an approach, ``max(p L / dv, T_min)`` [s]; 0 when there is none (or it exceeds T_max)."""
        if dv > ENGAGE_DV and L > 0.0:
            tf = self.config.p * L / dv
            if tf <= self.t_max:
                return max(tf, self.t_reg)
        return 0.0

    def _mean_jerk(self, obs: Observation, c: Leading, T: float) -> float:
        h = min(self.config.dt, T)
        c0, c1, c2 = c
        a_next = ((20.0 * c0 * h + 12.0 * c1) * h + 6.0 * c2) * h + obs.a
        return (a_next - obs.a) / h

    def _engaged(self, obs: Observation, L: float) -> tuple[float, float] | None:
        """Mean jerk and remaining time of the engaged approach, or None once the world has left it."""
        plan, self._plan = self._plan, None
        if plan is None:
            return None
        rem = plan.t_arr - obs.t
        if rem < self.config.dt:
            return None  # arrived
        eg, ev = plan.departure(obs)
        opt = self.options
        if abs(eg) <= opt.gap_tol and abs(ev) <= opt.speed_tol:
            c = self._leading(obs, rem)
            j = self._mean_jerk(obs, c, rem)
            tau, h = obs.t - plan.t0, min(self.config.dt, rem)
            j_plan = (plan.accel(tau + h) - plan.accel(tau)) / h
            if abs(j - j_plan) <= opt.jerk_tol and self._admissible(obs, c, rem, L):
                self._plan = plan
                return j, rem
        self.replans += 1
        return None

    def plan_follow(self, obs: Observation) -> tuple[float, float, str]:
        """Mean jerk over the next step of the follow plan, its horizon [s] and its kind.

        The kind is ``"approach"`` or ``"regulate"``.
        """
        P, tau_d, d, d_l = self._hw
        L = obs.gap - target_headway(obs.v_l, obs.v_l, P, tau_d, d, d_l)
        kept = self._engaged(obs, L)
        if kept is not None:
            return kept[0], kept[1], "approach"
        tf = self.approach_time(L, obs.v - obs.v_l)
        if tf > 0.0:
            T, c, ok = self._fit(obs, tf, L)
            if ok:
                if self._fixed:
                    self._plan = _Plan(obs, obs.t + T, c)
                return self._mean_jerk(obs, c, T), T, "approach"
        T, c, _ = self._fit(obs, self.regulation_time(L), L)
        try:
            return self._mean_jerk(obs, c, T), T, "regulate"
        except OverflowError:  # numpy's inf/NaN semantics
            xT, vT, aT = self._target(obs, T)
            a_next = float(evaluate(quintic_coefficients(obs.v, obs.a, xT, vT, aT, T), min(self.config.dt, T))[2])
            return (a_next - obs.a) / min(self.config.dt, T), T, "regulate"

    def plan_stop(self, obs: Observation) -> float | None:
        """Mean jerk of the quintic to rest ``P`` behind where a braking leader will stop, or None."""
        if obs.a_l >= 0.0 or obs.v <= 0.0:
            return None
        t_stop = obs.v_l / -obs.a_l
        if t_stop > self.t_max:
            return None
        D = obs.gap + 0.5 * obs.v_l * t_stop - self._hw[0]
        T = max(self.config.p * D / obs.v, t_stop, self.t_reg) if D > 0.0 else self.t_reg
        h = min(self.config.dt, T)
        a_next = _quintic_accel(float(obs.v), float(obs.a), float(D), 0.0, 0.0, float(T), float(h))
        return (a_next - obs.a) / h

    def plan_cruise(self, obs: Observation) -> float:
        """Mean jerk over the next step of a minimum-jerk speed change to ``v_set``."""
        c = self.config
        # Recomputed every step, T = k |dv| settles at the acceleration 3 / (4 k): k = 0.75 / a_c gives a_c.
        T = max(self.t_reg, 0.75 * abs(c.v_set - obs.v) / COMFORT_ACCEL)
        # v(t) = v + a t + k2 t^2 + k3 t^3 with v(T) = v_set, a(T) = 0 (position free).
        dv = c.v_set - obs.v - obs.a * T
        k3 = (obs.a * T - 2.0 * dv) / T**3
        k2 = (dv - k3 * T**3) / T**2
        h = min(c.dt, T)
        a_next = obs.a + 2.0 * k2 * h + 3.0 * k3 * h * h
        return (a_next - obs.a) / h

    def step(self, obs: Observation) -> Command:
        """The jerk for the next step (never NaN)."""
        c = self.config
        lim = c.limits
        v = obs.v if math.isfinite(obs.v) else 0.0
        a = obs.a if math.isfinite(obs.a) else 0.0
        if v is not obs.v or a is not obs.a:  # a non-finite own state, replaced (no copy otherwise)
            obs = Observation(obs.t, v, a, obs.gap, obs.v_l, obs.a_l, obs.a_cmd)
        jerk = self.plan_cruise(obs)
        mode = "cruise"
        info: dict[str, float | str] = {}
        if obs.has_leader and obs.gap <= c.detection_range:
            j_follow, T, kind = self.plan_follow(obs)
            info["horizon_s"] = T
            info["plan"] = kind
            if j_follow < jerk:
                jerk, mode = j_follow, "follow"
            j_stop = self.plan_stop(obs)
            if j_stop is not None and j_stop < jerk:
                jerk, mode = j_stop, "stop"
        else:
            self._plan = None
        # Clipped to the reachable accelerations, then to the jerk limit: an acceleration already
        # outside the limits moves back at the jerk limit. A non-finite plan gives 0 unclipped.
        cmd = clip_jerk(jerk, a, lim.jerk_limit_at(v), self._clip_config) if math.isfinite(jerk) else 0.0
        if cmd != jerk:
            self.clipped += 1
        if a + cmd * c.dt < lim.a_min:
            self.beyond_comfort += 1
        if self._plan is not None:
            info["t_arrival"] = self._plan.t_arr
        return Command(jerk=cmd, mode=mode, info=info)
