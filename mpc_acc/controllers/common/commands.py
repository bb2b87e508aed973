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
    # min(max(jerk, lo), hi) and then the same with -jl, jl, in the builtins' order (max(x, c)
    # is "c if c > x else x"), written out: every step of every jerk law comes through here.
    if lo > jerk:
        jerk = lo
    if hi < jerk:
        jerk = hi
    if math.isfinite(jl):
        if -jl > jerk:
            jerk = -jl
        if jl < jerk:
            jerk = jl
    return float(jerk)


def brake_jerk(a: float, a_target: float, j_max: float, dt: float) -> float:
    """The jerk that moves ``a`` to ``a_target`` as fast as ``j_max`` allows, without overshoot in one step."""
    return min(max((a_target - a) / dt, -j_max), j_max)


def braking_jerk(v: float, a: float, gap: float, v_l: float, jl: float, config: ControllerConfig,
                 no_limit_jerk: float = FALLBACK_JERK, inside_only: bool = True) -> float:
    """The braking law: towards ``a_min`` at the jerk limit inside the target headway, else towards 0.

    The laws' last resort when no plan is left (mpc-qp, mpc-nlp, do-mpc) and the
    shield's answer to a non-finite command.

    Parameters
    ----------
    v, a : float
        Follower speed [m/s] and acceleration [m/s^2], finite.
    gap, v_l : float
        Gap [m] (``inf``: no leader) and leader speed [m/s].
    jl : float
        Jerk limit at ``v`` [m/s^3].
    config : ControllerConfig
        Limits, ``dt`` and the Eq. 12 headway.
    no_limit_jerk : float, optional
        Jerk used when ``jl`` is not finite [m/s^3] (mpc-qp, do-mpc and the
        shield: :data:`FALLBACK_JERK`; mpc-nlp: ``inf``, its law is then bounded
        only by its clip). Without a finite ``a_min`` the target is :data:`FALLBACK_DECEL`.
    inside_only : bool, optional
        Brake towards ``a_min`` only when ``gap < S(v, v_l)`` (else towards
        ``a = 0``); False: always (the shield, which no longer trusts the state
        its inner law left).
    """
    lim = config.limits
    jl = jl if math.isfinite(jl) else no_limit_jerk
    a_min = lim.a_min if math.isfinite(lim.a_min) else FALLBACK_DECEL
    below = not inside_only or (math.isfinite(gap) and gap < config.headway(v, v_l))
    return brake_jerk(a, a_min if below else 0.0, jl, config.dt)
