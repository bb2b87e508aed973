"""A reaction-delay buffer for car-following models that command acceleration.

A model ``a(t + tau_d) = f(state(t))`` is realised by evaluating ``f`` every
step and commanding the value computed ``tau_d`` earlier. With ``tau_d`` a
multiple of ``dt`` that is exact. Otherwise the buffer interpolates linearly
between the two stored values around ``t - tau_d``, which is exact for a
command that varies linearly over a step and an O(dt^2) approximation
otherwise. Before ``tau_d`` has elapsed the command is the initial
acceleration (the driver has not reacted yet).
"""

from __future__ import annotations

import math
from collections import deque

from mpc_acc.errors import ParameterError

__all__ = ["DelayBuffer"]


class DelayBuffer:
    """Delay a sampled signal by ``tau`` seconds at step ``dt``.

    Parameters
    ----------
    tau : float
        Delay [s], >= 0.
    dt : float
        Sampling step [s], > 0.
    """

    def __init__(self, tau: float, dt: float) -> None:
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ParameterError(f"reaction delay tau_d = {tau!r} out of range (allowed: >= 0 s)")
        self.tau = tau
        self.dt = dt
        self.steps = tau / dt
        self.exact = abs(self.steps - round(self.steps)) < 1e-9
        self._n = math.ceil(self.steps - 1e-9)
        self._buf: deque[float] = deque(maxlen=self._n + 1)

    def reset(self, initial: float) -> None:
        """Fill the buffer with ``initial`` (the value before the first sample)."""
        self._buf.clear()
        self._buf.extend([initial] * (self._n + 1))

    def push(self, value: float) -> float:
        """Store the newest value and return the one ``tau`` ago."""
        self._buf.append(value)
        if self._n == 0:
            return value
        if self.exact:
            return self._buf[0]
        # steps = n - frac: between the oldest (n steps ago) and the next (n-1 steps ago).
        frac = self._n - self.steps
        return (1.0 - frac) * self._buf[0] + frac * self._buf[1]
