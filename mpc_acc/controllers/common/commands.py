"""Shared pieces of the jerk-commanding laws: the output clip and the bounded braking law."""

from __future__ import annotations

import math

from mpc_acc.controllers.base import ControllerConfig

__all__ = ["FALLBACK_DECEL", "FALLBACK_JERK", "brake_jerk", "braking_jerk", "clip_jerk"]

FALLBACK_DECEL = -3.0  # [m/s^2] braking target when the profile has no finite deceleration limit
FALLBACK_JERK = 5.0  # [m/s^3] jerk of the braking law when the profile has no finite jerk limit


def clip_jerk(jerk: float, a: float, jl: float, config: ControllerConfig) -> float:
    """Clip ``jerk`` to the accelerations reachable in one step, then to the jerk limit ``jl``.

    A non-finite ``jerk`` becomes 0 first, so the result is always finite.
    """
    lim, dt = config.limits, config.dt
    if not math.isfinite(jerk):
        jerk = 0.0
    lo = (lim.a_min - a) / dt if math.isfinite(lim.a_min) else -math.inf
    hi = (lim.a_max - a) / dt if math.isfinite(lim.a_max) else math.inf
    jerk = min(max(jerk, lo), hi)
    if math.isfinite(jl):
        jerk = min(max(jerk, -jl), jl)
    return float(jerk)


def brake_jerk(a: float, a_target: float, j_max: float, dt: float) -> float:
    """The jerk that moves ``a`` to ``a_target`` as fast as ``j_max`` allows, without overshoot in one step."""
    return min(max((a_target - a) / dt, -j_max), j_max)


def braking_jerk(v: float, a: float, gap: float, v_l: float, jl: float, config: ControllerConfig) -> float:
    """The bounded braking law: towards ``a_min`` at the jerk limit inside the target headway, else towards 0."""
    lim = config.limits
    jl = jl if math.isfinite(jl) else FALLBACK_JERK
    a_min = lim.a_min if math.isfinite(lim.a_min) else FALLBACK_DECEL
    below = math.isfinite(gap) and gap < config.headway(v, v_l)
    return brake_jerk(a, a_min if below else 0.0, jl, config.dt)
