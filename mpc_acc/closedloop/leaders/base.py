"""The leader interface and the validation shared by every leader.

A leader is a frozen object whose :meth:`Leader.state` returns the leader's
``(position m, speed m/s, acceleration m/s^2)`` at a time ``t`` (s).  Position
0 at ``t = 0`` is the leader's initial position; the sensor
(:class:`mpc_acc.closedloop.sensor.Sensor`) adds the initial gap.  Speeds are
never negative.  Before ``t = 0`` every leader is extrapolated at its initial
speed with zero acceleration.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.constants import MAX_ACCEL, MAX_DECEL, MAX_SPEED
from mpc_acc.errors import ProblemError

__all__ = ["MAX_ACCEL", "MAX_DECEL", "MAX_SPEED", "Leader", "check_number", "check_range", "check_time"]

FloatArray = npt.NDArray[np.float64]



# --------------------------------------------------------------------------
# validation helpers


def check_number(field_name: str, value: Any, allowed: str) -> float:
    """Return ``value`` as a finite float or raise :class:`ProblemError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ProblemError(field_name, value, allowed, reason="must be a real number")
    out = float(value)
    if not math.isfinite(out):
        raise ProblemError(field_name, value, allowed, reason="must be finite")
    return out


def check_range(
    field_name: str,
    value: Any,
    lo: float,
    hi: float,
    unit: str,
    *,
    lo_open: bool = False,
) -> float:
    """Validate ``lo <= value <= hi`` (``lo < value`` if ``lo_open``)."""
    allowed = f"{'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}"
    out = check_number(field_name, value, allowed)
    if out < lo or out > hi or (lo_open and out == lo):
        raise ProblemError(field_name, value, allowed)
    return out


# --------------------------------------------------------------------------
# the interface


class Leader(ABC):
    """Abstract leader vehicle.

    Subclasses implement :meth:`state`; :meth:`states` is a vectorised
    convenience wrapper.
    """

    name: str

    @abstractmethod
    def state(self, t: float) -> tuple[float, float, float]:
        """Return the leader's state at time ``t``.

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        tuple of float
            ``(x, v, a)``: position m (0 at ``t = 0``), speed m/s (>= 0),
            acceleration m/s^2.
        """

    def states(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Evaluate :meth:`state` on an array of times.

        Parameters
        ----------
        t : array_like
            Times, s.

        Returns
        -------
        tuple of ndarray
            Positions m, speeds m/s, accelerations m/s^2, shaped like ``t``.
        """
        ts = np.asarray(t, dtype=float)
        out = np.array([self.state(float(ti)) for ti in ts.ravel()], dtype=float)
        out = out.reshape((*ts.shape, 3)) if ts.size else np.zeros((*ts.shape, 3))
        return out[..., 0], out[..., 1], out[..., 2]


def check_time(t: float) -> float:
    """Return the time ``t`` [s] as a float, or raise :class:`ProblemError` if it is not finite."""
    return check_number("t", t, "finite s")
