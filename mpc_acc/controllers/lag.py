r"""Actuator lag, removed by a change of coordinates: :class:`LagCompensation`.

The follower's actuator has a first-order lag of time constant ``tau``: the
jerk command ``j`` drives the *commanded* acceleration, ``a_cmd' = j``, and the
realised acceleration follows it, ``a' = (a_cmd - a) / tau``. The model state

.. math:: x_m = x + \tau v, \quad v_m = v + \tau a, \quad a_m = a_{cmd}

obeys ``x_m' = v_m``, ``v_m' = a + tau a' = a_cmd = a_m``, ``a_m' = j``: the
lag-free triple integrator every MPC plans with, driven by the same jerk.
:class:`LagCompensation` hands its inner controller (the shielded MPC) the
model observation ``(t, v + tau a, a_cmd, gap - tau v, v_l, a_l)`` and passes
its jerk on. Since ``v >= 0`` the real gap ``x_l - x = (x_l - x_m) + tau v`` is
never below the model's gap, so a certificate proved on the model holds for
the real car, and comfort limits kept on the model's acceleration and jerk
(the commanded ones) bound the realised ones (docs/safety.md, "Actuator lag",
has the proofs). The price is headway: the real gap exceeds the model's by
``tau v``, so the effective time gap is the target plus ``tau``.

Two corrections keep the realised jerk within the profile where the plain
transform does not by itself:

* a jerk limit that falls with speed (ISO 15622) is lowered by
  :func:`lag_jerk_margin` for the inner controller (:func:`lagged_limits`):
  the realised jerk is a lagged average of past commands, taken at lower
  speeds, and the model's speed ``v_m`` differs from the real ``v`` by
  ``tau a``;
* while the car may come to rest within a step, the commanded acceleration
  at the step's end is capped at ``tau J(0)`` (only ever lowering the jerk):
  at rest the realised acceleration is held at 0 while the command still
  integrates, and the car moves off with ``a' = a_cmd / tau``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from typing import Any

from mpc_acc.controllers.base import Command, Controller, Observation
from mpc_acc.errors import ParameterError
from mpc_acc.limits import LimitProfile

__all__ = ["LagCompensation", "lag_jerk_margin", "lagged_limits"]

_FORWARDED = frozenset({"failures", "fallbacks", "deadline_misses", "clipped", "overrides", "emergencies",
                        "bad_observations", "held_steps", "cheap_hits", "exact_checks", "nan_commands",
                        "prepared", "prepare_failures", "ipm_certified"})
"""The inner controller's counters (the shield's and the solver's) read through the wrapper."""


def _jerk_slope(limits: LimitProfile) -> float:
    """Steepest fall of the jerk limit with speed [m/s^3 per m/s] (0 for a constant limit)."""
    pairs = list(zip(limits.jerk_speeds, limits.jerk_values, strict=True))
    slopes = [(j0 - j1) / (v1 - v0) for (v0, j0), (v1, j1) in itertools.pairwise(pairs)]
    return max([0.0, *slopes])


def lag_jerk_margin(limits: LimitProfile, tau: float, dt: float) -> float:
    """How much the controller's jerk limit is lowered under actuator lag [m/s^3].

    ``m = s (a_max (tau + dt) + tau max(a_max, -a_min))`` with ``s`` the
    steepest fall of the jerk limit with speed (:attr:`LimitProfile.jerk_speeds`):
    0 for a speed-independent limit. docs/safety.md proves that a command
    within ``J(v_m) - m`` keeps the commanded jerk within ``J(v)`` and the
    realised jerk within ``J(v(t))`` at every instant.

    Parameters
    ----------
    limits : LimitProfile
        The follower's comfort limits.
    tau : float
        Actuator time constant [s], ``>= 0``.
    dt : float
        Control step [s].
    """
    s = _jerk_slope(limits)
    if s == 0.0 or tau == 0.0:
        return 0.0
    return s * (limits.a_max * (tau + dt) + tau * max(limits.a_max, -limits.a_min))


def lagged_limits(limits: LimitProfile, tau: float, dt: float) -> LimitProfile:
    """The limit profile the inner controller plans with under an actuator lag ``tau``.

    ``limits`` itself when :func:`lag_jerk_margin` is 0 (a speed-independent
    jerk limit, or no lag); otherwise the same profile with every jerk value
    lowered by the margin.

    Raises
    ------
    ParameterError
        If the margin leaves no positive jerk (a lag too long for the profile).
    """
    m = lag_jerk_margin(limits, tau, dt)
    if m == 0.0:
        return limits
    values = tuple(j - m for j in limits.jerk_values)
    if not (math.isfinite(m) and min(values) > 0.0):
        raise ParameterError(f"actuator lag {tau:g} s is too long for the jerk limits of {limits.name!r} "
                             f"(they would have to be lowered by {m:g} m/s^3)")
    return replace(limits, name=f"{limits.name} (lag {tau:g} s)", jerk_values=values,
                   source=f"{limits.source}; jerk lowered by {m:g} m/s^3 for a {tau:g} s actuator lag")


class LagCompensation(Controller):
    """Run a jerk-commanding controller on the lag model's state (see the module docstring).

    Parameters
    ----------
    inner : Controller
        The controller (normally the shielded MPC), built with
        :func:`lagged_limits` of the follower's limits.
    tau : float
        Actuator time constant [s], ``> 0``.

    Attributes
    ----------
    capped : int
        Steps whose jerk the standstill cap lowered.
    """

    def __init__(self, inner: Controller, tau: float) -> None:
        if isinstance(tau, bool) or not isinstance(tau, int | float) or not (math.isfinite(tau) and tau > 0.0):
            raise ParameterError(f"LagCompensation tau = {tau!r} out of range (allowed: finite > 0 s)")
        super().__init__(inner.config)
        self.inner = inner
        self.tau = float(tau)
        self.name = inner.name
        self.capped = 0
        self._last_v = 0.0

    def __getattr__(self, name: str) -> Any:
        if name in _FORWARDED:
            return getattr(self.inner, name, 0)
        raise AttributeError(f"{type(self).__name__!s} has no attribute {name!r}")

    def model_observation(self, obs: Observation) -> Observation:
        """The lag model's observation ``(t, v + tau a, a_cmd, gap - tau v, v_l, a_l)``.

        An unknown ``a_cmd`` (NaN) is taken as ``a``. A non-finite own speed
        or acceleration stays non-finite in ``v_m`` (the shield treats it as
        a glitch); the gap then uses the last finite speed.
        """
        v = obs.v
        if math.isfinite(v):
            self._last_v = v
        a_m = obs.a_cmd if math.isfinite(obs.a_cmd) else obs.a
        gap_m = obs.gap - self.tau * max(self._last_v, 0.0)
        return Observation(obs.t, v + self.tau * obs.a, a_m, gap_m, obs.v_l, obs.a_l, a_m)

    def reset(self, obs: Observation) -> None:
        """Reset the inner controller with the model observation."""
        self.capped = 0
        self._last_v = 0.0
        self.inner.reset(self.model_observation(obs))

    def idle(self, sent: Command | None = None) -> None:
        """The inner controller's work between steps (``sent``: the command that went out)."""
        self.inner.idle(sent)

    def step(self, obs: Observation) -> Command:
        """The inner controller's command for the model state, capped near standstill."""
        model = self.model_observation(obs)
        cmd = self.inner.step(model)
        if cmd.jerk is None or not math.isfinite(cmd.jerk):
            return cmd
        jerk = self._standstill_cap(obs, model.a, cmd.jerk)
        if jerk == cmd.jerk:
            return cmd
        self.capped += 1
        info = dict(cmd.info)
        info["lag_cap"] = cmd.jerk
        return Command(jerk=jerk, mode=cmd.mode, solver_ok=cmd.solver_ok, fallback=cmd.fallback, info=info)

    def _standstill_cap(self, obs: Observation, a_cmd: float, jerk: float) -> float:
        """``jerk``, lowered so that ``a_cmd`` ends the step at most ``tau J(0)`` if the car may stop in it.

        The car can come to rest within the step only if ``v + dt min(a, a_cmd,
        a_cmd + jerk dt) <= 0`` (a lag output stays between its start and the
        command). The cap never goes below the comfort floor
        ``max(-J, (a_min - a_cmd) / dt)``, and it only lowers the jerk, which
        keeps every braking certificate the inner controller checked.
        """
        v, a = obs.v, obs.a
        if not (math.isfinite(v) and math.isfinite(a) and math.isfinite(a_cmd)):
            return jerk
        dt = self.config.dt
        end = a_cmd + jerk * dt
        if v + dt * min(a, a_cmd, end) > 0.0:
            return jerk
        lim = self.config.limits
        ceiling = self.tau * lim.jerk_limit_at(0.0)
        if end <= ceiling or not math.isfinite(ceiling):
            return jerk
        floor = max(-lim.jerk_limit_at(max(v + self.tau * a, 0.0)), (lim.a_min - a_cmd) / dt)
        return max(min(jerk, (ceiling - a_cmd) / dt), min(floor, jerk))
