"""The time-scaled horizon of mpc-nlp: engagement, reaching time, stage grid, terminal weights.

An approach engages when the follower closes in clearly (``dv = v - v_l >
engage_dv``) with a positive excess gap ``L = gap - S(v_l, v_l)``; its arrival
is planned ``min(p L / dv, t_arrival_max)`` ahead. The horizon spans ``T_h =
max(T_rem, N dt)`` with ``T_rem`` the time left to the arrival; its first stage
is one control step and the other ``N - 1`` share the rest (or ``N`` equal
stages). The terminal weights are a gain times the minimum-jerk stiffness of
the horizon.

mpc-qp codes the same concepts with small differences (its engagement
rule, its gain switch); no CasADi here.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.base import ControllerConfig, Observation

__all__ = ["reaching_time", "remaining_time", "stage_end_times", "stage_lengths", "terminal_gain",
           "terminal_weights"]

FloatArray = npt.NDArray[np.float64]


def reaching_time(config: ControllerConfig, obs: Observation, t_arrival_max: float) -> float:
    """``p L / dv`` capped at ``t_arrival_max``; 0 when no reaching time exists (dv <= 0 or L <= 0).

    The cap keeps the stage length at ``T_h / N <= 1.2 s``: as ``dv -> 0+``
    the reaching time blows up, and a 110 s horizon has 2.2 s stages and no
    gap tracking for 100 s, so a leader that brakes meanwhile is met only
    through the time-gap constraint (measured: a collision on leader_brake).
    """
    dv = obs.v - obs.v_l
    L = obs.gap - config.headway(obs.v_l, obs.v_l)
    if dv > 0.0 and L > 0.0:
        return min(config.p * L / dv, t_arrival_max)
    return 0.0


def remaining_time(
    config: ControllerConfig, obs: Observation, t_arr: float | None, engage_dv: float, t_arrival_max: float
) -> tuple[float, float | None]:
    """Remaining time to arrival and the (possibly new) planned arrival time.

    An approach engages only when the follower closes in faster than
    ``engage_dv`` (and ``L > 0``); below that the controller regulates
    (``T_rem = 0``), which already closes small mismatches gently. Engaging
    on any ``dv > 0`` started 60-110 s approaches on numerical noise in
    steady following, and after a catch-up from behind. A planned arrival
    is dropped when the follower gets inside the target headway
    (``L <= 0``) before it: the approach was planned for a leader that has
    since braked or been replaced by a cut-in, and regulation reacts at once.
    With ``config.arrival == "replan"`` the arrival is recomputed every step.

    Parameters
    ----------
    config : ControllerConfig
        Eq. 12 parameters, ``p`` and ``arrival``.
    obs : Observation
        The (effective) observation of a leader in range.
    t_arr : float or None
        The planned arrival time so far [s].
    engage_dv : float
        Closing speed an approach needs [m/s].
    t_arrival_max : float
        Cap on the reaching time [s].

    Returns
    -------
    t_rem : float
        Remaining time to the arrival [s] (0 when regulating).
    t_arr : float or None
        The planned arrival time [s].
    """
    dv = obs.v - obs.v_l
    if config.arrival == "replan":
        tr = reaching_time(config, obs, t_arrival_max) if dv > engage_dv else 0.0
        return tr, (obs.t + tr if tr > 0.0 else None)
    L = obs.gap - config.headway(obs.v_l, obs.v_l)
    if t_arr is not None and obs.t < t_arr and L <= 0.0:
        t_arr = None
    if (t_arr is None or obs.t >= t_arr) and dv > engage_dv:
        tr = reaching_time(config, obs, t_arrival_max)
        if tr > 0.0:
            t_arr = obs.t + tr
    return (max(t_arr - obs.t, 0.0) if t_arr is not None else 0.0), t_arr


def stage_lengths(t_h: float, n: int, dt: float, uniform: bool) -> FloatArray:
    """Lengths of the ``n`` stages over a horizon ``t_h >= n dt``.

    The first stage is one control step and the other ``n - 1`` share the
    rest equally, so ``u_0`` is exactly the jerk held over the applied step
    and the first constraints (acceleration, time gap) sit at ``t + dt``:
    with ``n`` equal stages of up to 1.2 s the plan reacted to a braking
    leader one long stage late. ``uniform`` gives ``n`` equal stages (the
    grid of the quintic-reproduction analysis).
    """
    if uniform:
        return np.full(n, t_h / n)
    hs = np.full(n, (t_h - dt) / (n - 1))
    hs[0] = dt
    return hs


def stage_end_times(hs: FloatArray, t_h: float) -> FloatArray:
    """Stage-end times from the plan start, ``0`` first; the last is exactly ``t_h``."""
    tk = np.concatenate(([0.0], np.cumsum(hs)))
    tk[-1] = t_h  # the cumulative sum rounds
    return tk


def terminal_gain(gain_approach: float, gain_regulation: float, t_rem: float, t_h: float) -> float:
    """Gain of the terminal weights: the approach gain when the arrival is the horizon end.

    The geometric blend ``gain_regulation * (gain_approach / gain_regulation)
    ** (T_rem / T_h)`` goes from the regulation gain (``T_rem = 0``) to the
    approach gain (``T_rem >= T_h``), continuous as the arrival moves into
    the horizon.
    """
    frac = min(t_rem / t_h, 1.0)
    return gain_regulation * (gain_approach / gain_regulation) ** frac


def terminal_weights(gain: float, t_h: float) -> tuple[float, float, float]:
    """``gain`` times the minimum-jerk stiffness ``(720/T^5, 192/T^3, 9/T)`` of the horizon ``T``.

    The stiffness is the diagonal of the inverse Gramian of the triple
    integrator: what the jerk cost pays per squared terminal error of gap,
    speed and acceleration. The terminal residual is then about ``1 / gain``
    of the coasting error for any ``T``.
    """
    return gain * 720.0 / t_h**5, gain * 192.0 / t_h**3, gain * 9.0 / t_h
