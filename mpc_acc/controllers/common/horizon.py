"""The horizon of the minimum-jerk laws: reaching time, stage grid and terminal stiffness.

Reaching time (the paper's ``tf = p L / dv``): the time to close the excess gap
``L = gap - S(v_l, v_l)`` at the relative speed ``dv = v - v_l``. It exists only
while closing in (``dv > 0``) from outside the target headway (``L > 0``)::

    t_rem = reaching_time(v - v_l, gap - S_eq, p=2.367, t_max=60.0)   # 0: none
    T_h = horizon_length(t_rem, N, dt)               # max(t_rem, N dt)
    hs = stage_lengths(T_h, N, dt)                   # dt, then N - 1 equal stages
    tk = stage_times(hs)                             # [0, cumsum(hs)] (mpc-nlp: t_end=T_h)
    post = tracked_stages(tk, t_rem)                 # stages ending at or after the arrival
    k_g, k_v, k_a = terminal_stiffness(T_h, gain)    # gain * (720/T^5, 192/T^3, 9/T)
    floor = speed_floor(v, a, hs, a_max, jerk)       # None, or the relaxed v_k >= 0 bounds
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

__all__ = ["ARRIVAL_TOL", "horizon_length", "reaching_time", "speed_floor", "stage_end_speeds", "stage_lengths",
           "stage_times", "terminal_stiffness", "tracked_stages", "untracked_stages"]

FloatArray = npt.NDArray[np.float64]

ARRIVAL_TOL = 1e-9  # [s]
"""A stage ending within this of the arrival counts as ending at it (tracked): stage-end
times are cumulative sums and the arrival often falls on one."""


def reaching_time(dv: float, L: float, p: float, t_max: float = math.inf, dv_min: float = 0.0) -> float:
    """``p L / dv`` capped at ``t_max`` [s]; 0 when no reaching time exists.

    Parameters
    ----------
    dv : float
        Closing speed ``v - v_l`` [m/s].
    L : float
        Excess gap ``gap - S(v_l, v_l)`` [m].
    p : float
        Reaching-time factor (Hiraoka et al.: 2.367) [-].
    t_max : float, optional
        Cap [s]: as ``dv -> 0+`` the time blows up (mpc-qp: ``t_arrival_max``).
    dv_min : float, optional
        Smallest closing speed that counts [m/s] (``dv > dv_min`` is required).

    Returns
    -------
    float
        The reaching time, or 0.0 when ``dv <= dv_min`` or ``L <= 0``.
    """
    if dv > dv_min and L > 0.0:
        return min(p * L / dv, t_max)
    return 0.0


def horizon_length(t_rem: float, N: int, dt: float) -> float:
    """Horizon ``max(t_rem, N dt)`` [s]: the remaining approach, at least N control steps."""
    return max(t_rem, N * dt)


def stage_lengths(T_h: float, N: int, dt: float, uniform: bool = False) -> FloatArray:
    """Stage lengths over a horizon ``T_h >= N dt`` [s], shape (N,).

    The first stage is one control step and the other ``N - 1`` share the rest
    equally, so the first planned jerk is exactly the jerk held over the applied
    step. With N equal stages of ``T_h / N`` (``uniform``) the stage-mean jerk is
    applied over only the first ``dt`` and the closed loop leads the quintic by
    ``(h - dt) / 2`` (measured on the paper's approach with mpc-qp: 0.43 m gap,
    0.034 m/s speed error against 0.01 m and 0.001 m/s with this grid); mpc-nlp
    measured its first constraints one long stage late with it.
    """
    if uniform:
        return np.full(N, T_h / N)
    hs = np.full(N, (T_h - dt) / (N - 1))
    hs[0] = dt
    return hs


def stage_times(hs: FloatArray, t_end: float | None = None) -> FloatArray:
    """Stage-end times ``[0, h_0, h_0 + h_1, ...]`` [s], shape (N+1,).

    Parameters
    ----------
    hs : ndarray, shape (N,)
        Stage lengths.
    t_end : float, optional
        Pin the last time to this value (the cumulative sum rounds; mpc-nlp pins
        it to ``T_h``; mpc-qp keeps the sum).
    """
    tk = np.zeros(hs.shape[0] + 1)
    np.add.accumulate(hs, out=tk[1:])
    if t_end is not None:
        tk[-1] = t_end
    return tk


def untracked_stages(tk: FloatArray, t_rem: float) -> int:
    """Number of stages that end before the arrival ``t_rem`` (not tracked), within :data:`ARRIVAL_TOL`.

    Parameters
    ----------
    tk : ndarray, shape (N+1,)
        Stage-end times, increasing [s].
    t_rem : float
        Remaining time to the arrival [s]; 0 or less: every stage is tracked.
    """
    return int(np.count_nonzero(tk[1:] < t_rem - ARRIVAL_TOL)) if t_rem > 0.0 else 0


def tracked_stages(tk: FloatArray, t_rem: float) -> npt.NDArray[np.bool_]:
    """Which stages end at or after the arrival ``t_rem`` (tracked), within :data:`ARRIVAL_TOL`, shape (N,).

    The complement of :func:`untracked_stages` (whose count it gives as ``N -
    sum``): ``tk[1:] >= t_rem - ARRIVAL_TOL``; with ``t_rem <= 0`` every stage.

    Parameters
    ----------
    tk : ndarray, shape (N+1,)
        Stage-end times, increasing, ``tk[0] = 0`` [s].
    t_rem : float
        Remaining time to the arrival [s].
    """
    return tk[1:] >= t_rem - ARRIVAL_TOL


def terminal_stiffness(T: float, gain: float = 1.0) -> tuple[float, float, float]:
    """``gain`` times the minimum-jerk stiffness against a terminal error over ``T``: ``720/T^5, 192/T^3, 9/T``.

    The diagonal of the inverse Gramian of the triple integrator over ``T``: the
    jerk cost of removing a unit terminal error in gap [m], speed [m/s] and
    acceleration [m/s^2]. A terminal weight ``gain`` times this leaves an error of
    about ``1 / gain`` of what jerk-free coasting would, whatever ``T`` is, and the
    QP stays well scaled (fixed weights would be 1e9 times too stiff at T = 44 s).
    Evaluated as ``gain * 720 / T**5`` (gain first), as the controllers always did.
    """
    return gain * 720.0 / T**5, gain * 192.0 / T**3, gain * 9.0 / T


def stage_end_speeds(v0: float, a0: float, hs: FloatArray, jerk: FloatArray, a_top: float, out: FloatArray) -> None:
    """The fastest speeds at the stage ends into ``out``: jerk ``jerk[k]`` on stage ``k`` until ``a = a_top``.

    Plain loops over floats, so that numba can compile it as it is (mpc-qp's
    kernels do: :func:`speed_floor`'s ``ends``), with the same operations in the
    same order: the compiled results are the same bit for bit.
    """
    v = v0
    a = a0
    for k in range(hs.size):
        h = float(hs[k])
        u = min(float(jerk[k]), (a_top - a) / h)
        v += a * h + 0.5 * u * h * h
        a += u * h
        out[k] = v


def speed_floor(v0: float, a0: float, hs: FloatArray, a_max: float, jerk: float | FloatArray,
                h_max: float | None = None,
                ends: Callable[[float, float, FloatArray, FloatArray, float, FloatArray], None] | None = None,
                ) -> FloatArray | None:
    """The relaxed lower bounds of the speed at the stage ends, or None when ``v_k >= 0`` is feasible.

    The fastest speeds any plan of piecewise-constant jerk can reach at the stage
    ends come from the largest jerk the limits allow, the acceleration rising to
    ``max(a_max, a0)``. When one of them is negative (braking hard near a stop,
    the jerk limit cannot undo the deceleration in time) ``v_k >= 0`` has no
    solution and the bounds become ``min(0, v_k)``, which that plan meets.

    Parameters
    ----------
    v0, a0 : float
        Speed [m/s] and acceleration [m/s^2] at the start.
    hs : ndarray
        Stage lengths [s].
    a_max : float
        Acceleration limit [m/s^2].
    jerk : float or ndarray
        Jerk limit [m/s^3], constant or per stage.
    h_max : float, optional
        The longest stage, if known (default ``max(hs)``).
    ends : callable, optional
        :func:`stage_end_speeds` or a compiled copy of it (the default: the Python one).

    Returns
    -------
    ndarray or None
        One bound per stage end.
    """
    if a0 >= 0.0:
        return None
    a_top = max(a_max, a0)
    per_stage: FloatArray | None = None if isinstance(jerk, float) else jerk
    jl_min, jl_max = (float(np.min(per_stage)), float(np.max(per_stage))) if per_stage is not None else \
        (float(jerk), float(jerk))
    # Even the slowest recovery of the deceleration, a continuous ramp at jl_min, ends above
    # zero speed; the stage ends follow that ramp (jerk jl on every stage until a >= 0) when no
    # stage is longer than a_top / jl. Longer stages (a horizon stretched to a far arrival: N = 5
    # with 12 s stages) recover more slowly: then the stages decide.
    if v0 - a0 * a0 / (2.0 * jl_min) >= 0.0 and (float(hs.max()) if h_max is None else h_max) * jl_max <= a_top:
        return None
    out = np.empty(len(hs))
    jl = np.full(len(hs), jl_min) if per_stage is None else np.asarray(per_stage, dtype=np.float64)
    (stage_end_speeds if ends is None else ends)(float(v0), float(a0), np.asarray(hs, dtype=np.float64), jl,
                                                 float(a_top), out)
    if float(out.min()) >= 0.0:
        return None
    return np.minimum(0.0, out)
