"""A leader that replays the sampled run of a simulated vehicle: the predecessor in a platoon."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mpc_acc.closedloop.leaders.base import FloatArray, Leader, check_time
from mpc_acc.errors import ProblemError

__all__ = ["RecordedLeader"]


@dataclass(frozen=True, eq=False)
class RecordedLeader(Leader):
    """The vehicle ahead as recorded every ``dt``: exact at the samples.

    Parameters
    ----------
    x, v, a : ndarray
        Position [m], speed [m/s] and acceleration [m/s^2] at ``t = k dt``; the
        position is taken relative to ``x[0]`` (a leader starts at 0).
    dt : float
        Sample interval [s], > 0.
    shift : int, optional
        Samples to look ahead: ``state(k dt)`` is sample ``k + shift`` (the
        sequential update of a platoon sees its predecessor after its move).
    name : str, optional
        Label.

    Notes
    -----
    Between samples the state is extrapolated from the sample before at
    constant acceleration, and beyond the last sample from the last one; the
    closed loop only asks at the samples.
    """

    x: FloatArray
    v: FloatArray
    a: FloatArray
    dt: float
    shift: int = 0
    name: str = field(default="recorded", kw_only=True)

    def __post_init__(self) -> None:
        n = self.x.size
        if n == 0 or self.v.size != n or self.a.size != n:
            raise ProblemError("leader.record", n, "x, v and a of one length >= 1")
        if not self.dt > 0.0:
            raise ProblemError("leader.dt", self.dt, "> 0 s")

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = check_time(t)
        pos = t / self.dt + self.shift
        k = int(np.clip(round(pos), 0, self.x.size - 1))
        if abs(pos - round(pos)) <= 1e-9 and k == round(pos):  # a sample: exactly as recorded
            return float(self.x[k] - self.x[0]), float(self.v[k]), float(self.a[k])
        k = int(np.clip(np.floor(pos), 0, self.x.size - 1))  # off the grid or beyond: from the sample before
        tau = (pos - k) * self.dt
        v0, a0 = float(self.v[k]), float(self.a[k])
        v = max(0.0, v0 + a0 * tau)
        x = float(self.x[k] - self.x[0]) + v0 * tau + 0.5 * a0 * tau * tau
        return x, v, (a0 if v > 0.0 or tau == 0.0 else 0.0)
