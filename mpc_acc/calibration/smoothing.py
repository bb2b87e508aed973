"""The smoother that estimates accelerations from recorded speeds: Savitzky-Golay.

GNSS Doppler speed at 10 Hz (OpenACC: splined from 3-5 Hz receivers) is noisy
at the 0.05-0.1 m/s level; a finite difference at 0.1 s turns that into
+-1 m/s^2 of noise. A Savitzky-Golay filter fits a polynomial of degree
:data:`POLYORDER` over a sliding window and differentiates it, which keeps the
shape of a braking onset while averaging the noise out.

Default window :data:`WINDOW_S` = 2 s (21 samples at 10 Hz): the noise of the
derivative falls as window^-1.5 and a braking onset of a car (jerk about
1-3 m/s^3, so about 1 s to build up 1-2 m/s^2) is still resolved; a 1 s window
leaves about 0.1 m/s^2 of noise on the Vicolungo speeds, a 4 s window rounds off
the onsets.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import savgol_filter

from mpc_acc.calibration.records import FloatArray
from mpc_acc.errors import ProblemError

__all__ = ["POLYORDER", "WINDOW_RANGE_S", "WINDOW_S", "savgol", "window_samples"]

WINDOW_S = 2.0  # [s]
"""Default Savitzky-Golay window."""

WINDOW_RANGE_S = (0.3, 20.0)  # [s]
"""Allowed windows: at least 3 samples at 10 Hz, at most a long coast."""

POLYORDER = 2
"""Degree of the local polynomial (quadratic: unbiased speed derivative on a constant jerk-free braking)."""


def window_samples(window_s: float, dt: float) -> int:
    """The odd number of samples closest to ``window_s / dt``, at least ``POLYORDER + 3``.

    Raises
    ------
    ProblemError
        ``window_s`` outside :data:`WINDOW_RANGE_S`.
    """
    lo, hi = WINDOW_RANGE_S
    if isinstance(window_s, bool) or not isinstance(window_s, int | float) or not (
            math.isfinite(window_s) and lo <= window_s <= hi):
        raise ProblemError("--smooth", window_s, f"[{lo:g}, {hi:g}] s (the Savitzky-Golay window)")
    n = round(window_s / dt)
    n = n + 1 if n % 2 == 0 else n
    return max(n, POLYORDER + 3)  # odd and long enough for the polynomial


def savgol(y: FloatArray, dt: float, window_s: float = WINDOW_S, deriv: int = 0) -> FloatArray:
    """``y`` smoothed (``deriv = 0``) or its ``deriv``-th time derivative, by Savitzky-Golay.

    Parameters
    ----------
    y : ndarray
        Samples every ``dt`` [s]; at least the window's length.
    dt : float
        Sample interval [s].
    window_s : float, optional
        Window [s]; see :data:`WINDOW_S`.
    deriv : int, optional
        0, 1 or 2.

    Returns
    -------
    ndarray
        Same length as ``y``; the ends use the polynomial fitted to the first
        and last windows (``mode="interp"``).
    """
    n = window_samples(window_s, dt)
    if y.size < n:
        n = y.size if y.size % 2 == 1 else y.size - 1
    if n <= POLYORDER:
        return np.gradient(y, dt) if deriv == 1 else (np.zeros_like(y) if deriv else y.copy())
    return np.asarray(savgol_filter(y, n, POLYORDER, deriv=deriv, delta=dt, mode="interp"), dtype=float)
