"""Safety and comfort metrics of a closed-loop run, and solver statistics.

Both take the run's arrays (not a :class:`~mpc_acc.closedloop.result.SimResult`):
the simulation computes them before it builds its result, and this module
depends on neither.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from mpc_acc.limits import LimitProfile

FloatArray = npt.NDArray[np.float64]

__all__ = ["MIN_SPEED_TIME_GAP", "SETTLE_GAP_TOL", "SETTLE_SPEED_TOL", "STEP_BUDGET_FRACTION", "compute_metrics",
           "solver_stats"]

STEP_BUDGET_FRACTION = 0.2
"""Default time budget of one controller step, as a fraction of the control period ``dt``
(issue 12: the rest of the period belongs to sensing, actuation and everything else on the ECU)."""

SETTLE_GAP_TOL = 1.0  # [m] |gap - S| within this (plus 5 % of S) counts as settled
SETTLE_SPEED_TOL = 0.3  # [m/s] |v - v_l| within this counts as settled
MIN_SPEED_TIME_GAP = 1.0  # [m/s] the time gap gap / v is measured only above this speed
LIMIT_TOL = 1e-6  # numerical slack when counting limit violations


def compute_metrics(
    *,
    t: FloatArray,
    v: FloatArray,
    a: FloatArray,
    gap: FloatArray,
    v_l: FloatArray,
    jerk_cmd: FloatArray,
    accel_cmd: FloatArray,
    target_gap: FloatArray,
    collision: bool,
    limits: LimitProfile,
    dt: float,
    accel_rate: FloatArray | None = None,
) -> dict[str, Any]:
    """Metrics of a run (see the keys below); every value is finite or ``None``.

    Parameters
    ----------
    t, v, a, gap, v_l : ndarray
        Time [s], follower speed [m/s] and acceleration [m/s^2], gap [m] and
        leader speed [m/s] at each step (the :class:`SimResult` arrays).
    jerk_cmd, accel_cmd : ndarray
        Commanded jerk [m/s^3] (NaN for acceleration commands) and acceleration [m/s^2].
    target_gap : ndarray
        The proper headway S of Eq. 12 at each step [m].
    collision : bool
        Whether the run ended in a collision.
    limits : LimitProfile
        The limits the run is judged against.
    dt : float
        Control step [s].
    accel_rate : ndarray, optional
        The realised jerk of each step [m/s^3]: the exact largest ``|a'|`` while
        the car moved (:attr:`~mpc_acc.closedloop.plant.Follower.accel_rate`;
        with lag ``|a_cmd - a| / tau`` at an end of the step, without lag the
        jerk), which ``realised_jerk`` compares with the jerk limit at the
        step's start speed. The jump of ``a`` to 0 when the car stops is not
        counted: it is the standstill rule, not the actuator. Where NaN (an
        acceleration command without lag, whose acceleration jumps), and when
        not given, the step average ``diff(a) / dt`` is used.

    Returns
    -------
    dict
        The metrics below.

    Notes
    -----
    Keys: ``collisions``, ``min_gap``, ``min_time_gap`` (above 1 m/s),
    ``min_time_gap_settled`` (from the first step at which the time gap meets
    the profile, ``t_time_gap_established``, on), ``time_gap_deficit_s`` and
    ``longest_time_gap_deficit_s`` (time spent below the profile's time gap
    after that, in all and in the longest stretch: the recovery from a cut-in),
    ``min_ttc`` (closing only),
    ``min_accel``, ``max_accel``, ``max_abs_jerk``, ``rms_jerk`` (realised),
    ``limit_violations`` (steps where the commanded or the realised motion
    breaks a limit, by kind: ``commanded_accel`` and ``commanded_jerk`` on
    ``accel_cmd`` and ``jerk_cmd``, what the plant receives; ``realised_accel``
    on ``a``; ``realised_jerk`` on the realised rate of ``a``, see
    ``accel_rate``; ``speed_negative``), ``final_gap``, ``final_rel_speed``,
    ``time_to_settle``.
    """
    lim = limits
    out: dict[str, Any] = {"collisions": int(collision)}
    if t.size == 0:
        return {**out, "min_gap": 0.0}
    vl = v_l
    moving = v > MIN_SPEED_TIME_GAP
    time_gap = np.where(moving, gap / np.maximum(v, 1e-9), np.inf)
    closing = v - vl > 1e-6
    ttc = np.where(closing, gap / np.maximum(v - vl, 1e-9), np.inf)
    jerk = np.diff(a) / dt if a.size > 1 else np.zeros(1)
    target = target_gap
    ok = (np.abs(gap - target) <= SETTLE_GAP_TOL + 0.05 * np.abs(target)) & (np.abs(v - vl) <= SETTLE_SPEED_TOL)
    # Settled for good: from the first step after which every step is within tolerance.
    bad = np.nonzero(~ok)[0]
    settle_idx = 0 if bad.size == 0 else int(bad[-1]) + 1
    settled = settle_idx < ok.size
    # Established: from the first step at which the time gap meets the profile (always, below
    # 1 m/s); it must hold from there on, except while recovering from a cut-in.
    short = (time_gap < lim.time_gap - 1e-9) & moving
    first = np.nonzero(~short)[0]
    first_idx = int(first[0]) if first.size else ok.size
    short[:first_idx] = False
    longest, run = 0, 0
    for flag in short:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    jl_v = lim.jerk_limit(v)
    cmd_j = np.nan_to_num(jerk_cmd, nan=0.0)
    viol = {
        "commanded_accel": int(
            np.sum((accel_cmd > lim.a_max + LIMIT_TOL) | (accel_cmd < lim.a_min - LIMIT_TOL))
        ),
        "commanded_jerk": int(np.sum(np.abs(cmd_j) > jl_v + LIMIT_TOL)),
        "realised_accel": int(np.sum((a > lim.a_max + LIMIT_TOL) | (a < lim.a_min - LIMIT_TOL))),
        "realised_jerk": int(np.sum(_realised_jerk_excess(jerk, accel_rate, jl_v) > LIMIT_TOL)),
        "speed_negative": int(np.sum(v < -LIMIT_TOL)),
    }
    viol["total"] = sum(viol.values())

    def fin(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    out.update(
        min_gap=float(np.min(gap)),
        min_time_gap=fin(float(np.min(time_gap))),
        min_time_gap_settled=fin(float(np.min(time_gap[first_idx:]))) if first_idx < ok.size else None,
        time_gap_deficit_s=float(np.sum(short) * dt),
        longest_time_gap_deficit_s=float(longest * dt),
        t_time_gap_established=float(t[first_idx]) if first_idx < ok.size else None,
        min_ttc=fin(float(np.min(ttc))),
        min_accel=float(np.min(a)),
        max_accel=float(np.max(a)),
        max_abs_jerk=float(np.max(np.abs(jerk))),
        rms_jerk=float(np.sqrt(np.mean(jerk**2))),
        limit_violations=viol,
        final_gap=float(gap[-1]),
        final_rel_speed=float(v[-1] - vl[-1]),
        time_to_settle=float(t[settle_idx]) if settled else None,
    )
    return out


def _realised_jerk_excess(jerk: FloatArray, accel_rate: FloatArray | None, jl_v: FloatArray) -> FloatArray:
    """Per step, how far the realised jerk exceeds the limit at the step's speed [m/s^3]."""
    if accel_rate is None:
        return np.abs(jerk) - jl_v[: jerk.size]
    average = np.append(np.abs(jerk), 0.0)[: accel_rate.size] if jerk.size < accel_rate.size else np.abs(jerk)
    return np.where(np.isnan(accel_rate), average, accel_rate) - jl_v


def solver_stats(step_time: FloatArray, modes: Sequence[str], ctrl: object,
                 step_budget_s: float | None = None, idle_time: FloatArray | None = None,
                 cpu_time: FloatArray | None = None) -> dict[str, Any]:
    """Steps, failures, fallbacks and step-time statistics of a run.

    Parameters
    ----------
    step_time : ndarray
        Wall time of each controller step [s].
    modes : sequence of str
        The controller's mode at each step.
    ctrl : Controller
        The controller after the run; its counters (``failures``, ``fallbacks``,
        ``deadline_misses``, ``prepared``, ``prepare_failures``, ``ipm_certified``, ``clipped``,
        ``overrides``, ``emergencies``, ``bad_observations``, ``held_steps``) are read when it
        has them, else count 0.
    step_budget_s : float, optional
        Time budget of one controller step [s]; None: no budget (the
        over-budget counts are then 0).
    idle_time : ndarray, optional
        Wall time of the controller's ``idle()`` after each step [s] (its work for
        later steps, once the command is out); it counts towards the budget.
    cpu_time : ndarray, optional
        CPU time of each step (the stepping thread's, :func:`time.thread_time`) [s]:
        a step whose wall time is far above its CPU time waited for the machine
        (another process, the hypervisor), not for the controller's work.

    Returns
    -------
    dict
        ``steps``, the counters, ``median_step_s``, ``p95_step_s``,
        ``max_step_s``, ``p99_step_s``, ``p999_step_s`` (99.9th percentile) [s],
        ``max_idle_s``, ``p99_idle_s`` (the ``idle()`` after a step) and
        ``max_period_s`` (step plus idle, the controller's share of a control
        period) [s], ``step_budget_s`` [s] (or None), ``over_budget_steps``
        (steps whose time plus idle exceeded the budget, strictly),
        ``over_budget_share`` (those steps / steps) and ``modes`` (steps per mode);
        with ``cpu_time`` also ``max_step_cpu_s``, ``p99_step_cpu_s`` and
        ``cpu_of_max_step_s`` (the CPU time of the step with the longest wall time) [s].
    """
    st = step_time
    idle = np.zeros(st.size) if idle_time is None else np.asarray(idle_time, dtype=np.float64)[:st.size]
    if idle.size < st.size:  # a run that stopped at a collision: no idle after its last step
        idle = np.concatenate([idle, np.zeros(st.size - idle.size)])
    period = st + idle
    over = int(np.count_nonzero(period > step_budget_s)) if step_budget_s is not None else 0
    out: dict[str, Any] = {
        "steps": int(st.size),
        "failures": int(getattr(ctrl, "failures", 0)),
        "fallbacks": int(getattr(ctrl, "fallbacks", 0)),
        "deadline_misses": int(getattr(ctrl, "deadline_misses", 0)),
        "prepared": int(getattr(ctrl, "prepared", 0)),
        "prepare_failures": int(getattr(ctrl, "prepare_failures", 0)),
        "ipm_certified": int(getattr(ctrl, "ipm_certified", 0)),
        "clipped": int(getattr(ctrl, "clipped", 0)),
        "shield_overrides": int(getattr(ctrl, "overrides", 0)),
        "emergencies": int(getattr(ctrl, "emergencies", 0)),
        "bad_observations": int(getattr(ctrl, "bad_observations", 0)),
        "track_held_steps": int(getattr(ctrl, "held_steps", 0)),
        "median_step_s": float(np.median(st)) if st.size else 0.0,
        "p95_step_s": float(np.percentile(st, 95)) if st.size else 0.0,
        "max_step_s": float(np.max(st)) if st.size else 0.0,
        # The tail: a step that misses the control period is a failure whatever the median.
        "p99_step_s": float(np.percentile(st, 99)) if st.size else 0.0,
        "p999_step_s": float(np.percentile(st, 99.9)) if st.size else 0.0,
        "max_idle_s": float(np.max(idle)) if st.size else 0.0,
        "p99_idle_s": float(np.percentile(idle, 99)) if st.size else 0.0,
        "max_period_s": float(np.max(period)) if st.size else 0.0,
        "step_budget_s": None if step_budget_s is None else float(step_budget_s),
        "over_budget_steps": over,
        "over_budget_share": over / st.size if st.size else 0.0,
        "modes": {m: modes.count(m) for m in sorted(set(modes))},
    }
    if cpu_time is not None:
        cpu = np.asarray(cpu_time, dtype=np.float64)[:st.size]
        if cpu.size == st.size and st.size:
            out["max_step_cpu_s"] = float(np.max(cpu))
            out["p99_step_cpu_s"] = float(np.percentile(cpu, 99))
            out["cpu_of_max_step_s"] = float(cpu[int(np.argmax(st))])
    return out
