"""Leader prediction: constant acceleration, a stop at zero speed, an optional cap on acceleration.

One model for every law that predicts the vehicle ahead over a horizon: the
leader keeps its current acceleration ``a_l``; a braking leader stops at zero
speed and stays there; an accelerating one accelerates for at most ``t_accel``
and then holds its speed. The kinematics are exact and piecewise::

    x, v, a = leader_prediction(v_l=20.0, a_l=-3.0, t=tk)          # stops at t = 6.67 s
    x, v, a = leader_prediction(15.0, 1.0, tk, t_accel=3.0)         # 18 m/s from t = 3 s on
    x, v, a = leader_prediction(15.0, 1.0, tk, x0=gap)              # positions from the follower
    dx, v1, a1 = leader_state(20.0, -3.0, 0.5)                      # one time, Python floats
    dx, v1, a1 = leader_state(20.0, -3.0, 8.0, stop_test="speed")   # minjerk's end point

Displacements are measured from the leader's position now, or from ``x0``
behind it (``x0 = gap``: positions from the follower's).

What the laws pass (their results are unchanged by the move to one function):

=========  ==============  =====================  ============  =============
law        ``t_accel``     ``x0``                 ``stop_tol``  ``stop_test``
=========  ==============  =====================  ============  =============
mpc-qp     3 s (option)    none                   1 ns          ``"time"``
mpc-nlp    ``inf``         the gap                1 ns          ``"time"``
minjerk    ``inf``         none                   (unused)      ``"speed"``
=========  ==============  =====================  ============  =============
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["ACCEL_TIME", "STOP_TOL", "leader_prediction", "leader_state"]

FloatArray = npt.NDArray[np.float64]

STOP_TOL = 1e-9  # [s]
"""A time within this of the predicted stop counts as stopped.

Stage-end times are cumulative sums of stage lengths, and at 10 Hz the stop falls
on a stage end every step of the leader's last N dt of braking. Whether the sum
rounded below ``t_stop`` (target ``a = a_l`` at ``v = 0``) or not (``a = 0``)
changed mpc-qp's first jerk by 1.2 m/s^3 (stop_and_go, N = 10, t = 14 s)."""

ACCEL_TIME = 3.0  # [s]
"""mpc-qp's longest predicted acceleration phase (option ``leader_accel_time``).

Unbounded, ``a_l > 0`` over a 50 s horizon predicts 180 m/s and OSQP then fails to
converge (measured on us06)."""

StopTest = Literal["time", "speed"]


def leader_prediction(
    v_l: float, a_l: float, t: FloatArray, t_accel: float = math.inf, stop_tol: float = STOP_TOL,
    x0: float | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leader displacement, speed and acceleration at times ``t``.

    Parameters
    ----------
    v_l, a_l : float
        Leader speed [m/s] (floored at 0) and acceleration [m/s^2] now.
    t : ndarray
        Times from now [s], non-negative.
    t_accel : float, optional
        Longest predicted acceleration phase [s] (``a_l > 0`` only); ``inf``: no cap.
    stop_tol : float, optional
        A time within this of the stop counts as stopped [s] (:data:`STOP_TOL`).
    x0 : float, optional
        Start position [m] (mpc-nlp: the gap). Added first, ``x0 + v t + a t^2/2``
        left to right, as mpc-nlp always summed; ``None`` is a displacement ``v t +
        a t^2/2`` (not ``0.0 +``, which would turn a ``-0.0`` into ``0.0``).

    Returns
    -------
    x, v, a : ndarray
        Displacement from now (plus ``x0``) [m], speed [m/s], acceleration [m/s^2].
    """
    v0 = max(v_l, 0.0)
    if a_l == 0.0:
        return (v0 * t if x0 is None else x0 + v0 * t), np.full_like(t, v0), np.zeros_like(t)
    t_end = float(t.max()) if t.size else 0.0
    if (a_l > 0.0 and t_end < t_accel) or (a_l < 0.0 and t_end < v0 / -a_l - stop_tol):
        # No change of phase within t: plain constant acceleration.
        x = (v0 * t if x0 is None else x0 + v0 * t) + 0.5 * a_l * t * t
        return x, v0 + a_l * t, np.full_like(t, a_l)
    if a_l > 0.0:
        ta = np.minimum(t, t_accel)
        moving = t < t_accel
        x = (v0 * t if x0 is None else x0 + v0 * t) + a_l * ta * (t - 0.5 * ta)
        return x, v0 + a_l * ta, np.where(moving, a_l, 0.0)
    t_stop = v0 / -a_l
    ts = np.minimum(t, t_stop)
    moving = t < t_stop - stop_tol
    x = (v0 * ts if x0 is None else x0 + v0 * ts) + 0.5 * a_l * ts * ts
    v = np.where(moving, v0 + a_l * ts, 0.0)
    a = np.where(moving, a_l, 0.0)
    return x, v, a


def leader_state(
    v_l: float, a_l: float, t: float, t_accel: float = math.inf, stop_tol: float = STOP_TOL,
    x0: float | None = None, stop_test: StopTest = "time",
) -> tuple[float, float, float]:
    """:func:`leader_prediction` at one time ``t``, in Python floats (no numpy dispatch).

    With ``stop_test="time"`` (default) the same operations in the same order as
    the array version, so the result is equal to it bit for bit (IEEE arithmetic
    rounds ``+ - * /`` alike in both).

    ``stop_test="speed"`` is minjerk's end point of the prediction, kept as it was
    (its closed loops would change by rounding otherwise): the leader counts as
    stopped once the predicted speed ``v_l + a_l t`` is negative, so a prediction
    that ends exactly at ``v = 0`` still has ``a = a_l``; a stopped leader has
    moved ``v_l t_stop / 2``; the speed is not floored at 0 and there is no
    ``stop_tol``. Where both apply the two agree up to rounding, except at
    ``t = t_stop`` exactly (``a = a_l`` against 0). It has no acceleration cap
    (``t_accel`` and ``stop_tol`` are not used).

    Parameters
    ----------
    v_l, a_l, t_accel, stop_tol, x0 : float
        As in :func:`leader_prediction`.
    t : float
        Time from now [s], non-negative.
    stop_test : {"time", "speed"}, optional
        How the stop is detected (see above).

    Returns
    -------
    x, v, a : float
        Displacement [m], speed [m/s], acceleration [m/s^2] at ``t``.
    """
    if stop_test == "speed":
        if a_l < 0.0 and v_l + a_l * t < 0.0:
            t_stop = v_l / -a_l
            return (v_l * t_stop / 2.0 if x0 is None else x0 + v_l * t_stop / 2.0), 0.0, 0.0
        return (v_l * t if x0 is None else x0 + v_l * t) + 0.5 * a_l * t * t, v_l + a_l * t, a_l
    v0 = max(v_l, 0.0)
    if a_l == 0.0:
        return (v0 * t if x0 is None else x0 + v0 * t), v0, 0.0
    if (a_l > 0.0 and t < t_accel) or (a_l < 0.0 and t < v0 / -a_l - stop_tol):
        return (v0 * t if x0 is None else x0 + v0 * t) + 0.5 * a_l * t * t, v0 + a_l * t, a_l
    if a_l > 0.0:
        ta = min(t, t_accel)
        x = (v0 * t if x0 is None else x0 + v0 * t) + a_l * ta * (t - 0.5 * ta)
        return x, v0 + a_l * ta, (a_l if t < t_accel else 0.0)
    t_stop = v0 / -a_l
    ts = min(t, t_stop)
    moving = t < t_stop - stop_tol
    x = (v0 * ts if x0 is None else x0 + v0 * ts) + 0.5 * a_l * ts * ts
    return x, (v0 + a_l * ts if moving else 0.0), (a_l if moving else 0.0)
