"""The analytic minimum-jerk law: the quintic of Eq. 14 replanned every step.

Every step the controller solves the paper's approach problem from the
current state: a quintic to the target following state (gap = S of Eq. 12,
zero relative speed and acceleration) at the arrival time, against the
leader predicted with constant acceleration. It commands the quintic's mean
jerk over the next step, so the acceleration at the end of the step is the
plan's.

Arrival time
------------
``arrival = "fixed"``: ``t_arr = t0 + p L / dv`` is set at engagement (the
first step with a leader in range, ``dv > 0`` and ``L > 0``) and the horizon
shrinks. The controller engages anew (from the current state) when the
leader leaves the prediction made at engagement: its acceleration changes by
more than 0.3 m/s^2, or the gap jumps by more than 1 m (a cut-in).
``arrival = "replan"``: ``T = p L / dv`` is recomputed every step.

Defined behaviour where the law has no reaching time
----------------------------------------------------
``dv <= 0`` (not closing), ``L <= 0`` (already inside the target headway),
or less than one step before the planned arrival: the horizon is
``T_reg = 4 s`` (option ``regulation_time``), so the law regulates towards the
target with a receding horizon and never divides by zero. ``dv ~ 0`` makes
``p L / dv`` huge; the horizon is capped at ``T_max = 120 s`` (``max_time``). The leader prediction
stops at zero speed: a quintic that would run past the leader's stop uses the
stopped leader's position as the target.

Free cruise (no leader, or one beyond ``detection_range``): a minimum-jerk
change of speed to ``v_set`` (position free, so the jerk is linear), over
``max(T_reg, 2 |v_set - v| / 1 m/s^2)``. With a leader in range the
controller takes the smaller of the following and the cruise jerk, which
makes the hand-over continuous.

The command is clipped to the jerk limit and to what keeps the acceleration
within the limits after one step; the clip is counted (``self.clipped``).

Shared parts
------------
The headway (:func:`~mpc_acc.approach.headway.target_headway`), the
leader prediction (:func:`~mpc_acc.controllers.common.prediction.leader_state`
with ``stop_test="speed"``: its end point as this law always computed it) and
the engagement rule (:class:`~mpc_acc.controllers.common.engagement.Engagement`:
any closing speed above :data:`ENGAGE_DV`, no cap on the reaching time, no new
approach after an arrival until the leader leaves the prediction) are the laws'
common ones, as is the clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mpc_acc.approach.closed_form import evaluate, quintic_coefficients, quintic_leading
from mpc_acc.approach.headway import target_headway
from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import clip_jerk
from mpc_acc.controllers.common.engagement import Engagement
from mpc_acc.controllers.common.prediction import leader_state
from mpc_acc.controllers.options import Options, option

__all__ = ["ENGAGE_DV", "MinJerkController"]

ENGAGE_DV = 1e-9  # [m/s]
"""Closing speed an approach needs: any that is not rounding noise (mpc-qp and mpc-nlp: 0.5 m/s)."""


def _quintic_accel(v0: float, a0: float, xT: float, vT: float, aT: float, T: float, t: float) -> float:
    """Acceleration at ``t`` of the minimum-jerk quintic to ``(xT, vT, aT)`` at ``T``.

    :func:`~mpc_acc.approach.closed_form.quintic_coefficients` and
    :func:`~mpc_acc.approach.closed_form.evaluate` for one state, in Python floats and the same
    order of operations, without numpy's per-call cost (~100 us a step). Equal to
    rounding: Python's ``T**5`` and numpy's differ in the last bit for ~15% of ``T``
    (measured), so closed loops agree bit for bit on 5 of the 8 shipped scenarios and
    to 1e-15 m/s^3 on the rest. Raises ``ZeroDivisionError`` or ``OverflowError``
    where numpy would give inf.
    """
    c0, c1, c2 = quintic_leading(v0, a0, xT, vT, aT, T)
    return float(((20.0 * c0 * t + 12.0 * c1) * t + 6.0 * c2) * t + 2.0 * (0.5 * a0))


@dataclass(frozen=True)
class MinJerkOptions(Options):
    """Options of :class:`MinJerkController`.

    Attributes
    ----------
    regulation_time : float
        Reaching time of the regulation quintic when no approach is engaged [s].
    max_time : float
        Upper bound on the reaching time tf = p L / dv [s].
    """

    regulation_time: float = option(4.0, lo=0.0, hi=1e4, lo_open=True,
                                    doc="reaching time of the regulation quintic outside an approach [s]")
    max_time: float = option(120.0, lo=0.0, hi=1e6, lo_open=True, doc="upper bound on the reaching time [s]")


class MinJerkController(Controller):
    """The closed-form minimum-jerk driver model as a controller.

    Parameters
    ----------
    config : ControllerConfig
        ``p``, ``P``, ``tau_d``, ``d``, ``d_l``, ``arrival``, ``v_set``,
        ``detection_range``, ``limits`` and ``dt`` are used.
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
        self._hw = (config.P, config.tau_d, config.d, config.d_l)
        # The horizon is capped at max_time, not the reaching time (t_max = inf).
        self._engagement = Engagement(config.p, math.inf, ENGAGE_DV, replan=config.arrival == "replan",
                                      replan_dv=ENGAGE_DV, after_arrival=False)
        self._fixed = config.arrival == "fixed"
        self._a_l_eng = 0.0
        self._prev: tuple[float, float, float] | None = None

    @property
    def t_arrival(self) -> float | None:
        """The planned arrival time of the engaged approach [s] (``arrival = "fixed"``), or None."""
        return self._engagement.t_arrival if self._fixed else None

    def reset(self, obs: Observation) -> None:
        """Forget the planned arrival."""
        self._engagement.reset()
        self._prev = None
        self.failures = self.fallbacks = self.clipped = 0

    def _changed(self, obs: Observation) -> bool:
        """Whether the leader left the prediction made at engagement (a new braking, a cut-in)."""
        prev, self._prev = self._prev, (obs.gap, obs.v, obs.v_l)
        if self._engagement.t_arrival is None:
            return False
        if abs(obs.a_l - self._a_l_eng) > 0.3:
            return True
        if prev is None:
            return False
        expected = prev[0] + 0.5 * (prev[2] + obs.v_l - prev[1] - obs.v) * self.config.dt
        return abs(obs.gap - expected) > 1.0

    def _remaining(self, obs: Observation, L: float, dv: float) -> float:
        eng = self._engagement
        if self._fixed:
            if self._changed(obs):
                eng.t_arrival = None  # the prediction made at engagement no longer holds
            free = eng.t_arrival is None
            rem = eng.update(obs.t, dv, L)
            if free and eng.t_arrival is not None:
                self._a_l_eng = obs.a_l  # engaged now: the prediction to compare with
        else:
            rem = eng.update(obs.t, dv, L)
        if rem < self.config.dt or not math.isfinite(rem):
            # Arrived, or no reaching time (0): regulate over a receding horizon.
            rem = self.t_reg
        return min(rem, self.t_max)

    def plan_follow(self, obs: Observation) -> tuple[float, float]:
        """Mean jerk over the next step of the following quintic, and its horizon [s]."""
        P, tau_d, d, d_l = self._hw
        L = obs.gap - target_headway(obs.v_l, obs.v_l, P, tau_d, d, d_l)
        T = self._remaining(obs, L, obs.v - obs.v_l)
        dx_l, vT, aT = leader_state(obs.v_l, obs.a_l, T, stop_test="speed")
        xT = obs.gap + dx_l - target_headway(vT, vT, P, tau_d, d, d_l)
        h = min(self.config.dt, T)
        try:
            a_next = _quintic_accel(float(obs.v), float(obs.a), float(xT), float(vT), float(aT), float(T), float(h))
        except (ZeroDivisionError, OverflowError):  # numpy's inf/NaN semantics
            a_next = float(evaluate(quintic_coefficients(obs.v, obs.a, xT, vT, aT, T), h)[2])
        return (a_next - obs.a) / h, T

    def plan_cruise(self, obs: Observation) -> float:
        """Mean jerk over the next step of a minimum-jerk speed change to ``v_set``."""
        c = self.config
        T = max(self.t_reg, 2.0 * abs(c.v_set - obs.v) / 1.0)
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
        info: dict[str, float] = {}
        if obs.has_leader and obs.gap <= c.detection_range:
            j_follow, T = self.plan_follow(obs)
            info["horizon_s"] = T
            if j_follow < jerk:
                jerk, mode = j_follow, "follow"
        # Clipped to the reachable accelerations, then to the jerk limit: an acceleration already
        # outside the limits moves back at the jerk limit. A non-finite plan gives 0 unclipped.
        cmd = clip_jerk(jerk, a, lim.jerk_limit_at(v), c) if math.isfinite(jerk) else 0.0
        if cmd != jerk:
            self.clipped += 1
        if self._fixed and self._engagement.t_arrival is not None:
            info["t_arrival"] = self._engagement.t_arrival
        return Command(jerk=cmd, mode=mode, info=info)
