"""The recorded leader of a :class:`~mpc_acc.calibration.records.PairRecord` as a closed-loop leader."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpc_acc.calibration.records import FloatArray, PairRecord
from mpc_acc.closedloop.leaders.base import Leader, check_time

__all__ = ["RecordedLeader"]


@dataclass(frozen=True, eq=False)
class RecordedLeader(Leader):
    """The leader of ``record`` from sample ``i0`` on: position 0 there, then the recorded samples.

    At a sample time the state is the sample's (position ``x_l[i] - x_l[i0]``,
    speed ``v_l[i]``, acceleration ``a_l[i]``); between samples each is
    interpolated linearly; after the last sample the leader keeps its last speed.

    Parameters
    ----------
    record : PairRecord
        The follower's record.
    i0 : int, optional
        First sample (the start of the run).
    """

    record: PairRecord
    i0: int = 0
    name: str = field(default="recorded", kw_only=True)
    x: FloatArray = field(init=False, repr=False)  # [m] from the start
    v: FloatArray = field(init=False, repr=False)  # [m/s]
    a: FloatArray = field(init=False, repr=False)  # [m/s^2]

    def __post_init__(self) -> None:
        r = self.record
        object.__setattr__(self, "x", np.asarray(r.x_l[self.i0:] - r.x_l[self.i0]))
        object.__setattr__(self, "v", np.asarray(r.v_l[self.i0:]))
        object.__setattr__(self, "a", np.asarray(r.a_l[self.i0:]))

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` [s] after the start."""
        t = check_time(t)
        dt = self.record.dt
        last = self.x.size - 1
        if t <= 0.0:
            return float(self.v[0]) * t, float(self.v[0]), 0.0 if t < 0.0 else float(self.a[0])
        k = round(t / dt)
        if abs(t - k * dt) <= 1e-9 * max(1.0, t) and k <= last:
            return float(self.x[k]), float(self.v[k]), float(self.a[k])
        k = math.floor(t / dt)
        if k >= last:
            return float(self.x[last]) + float(self.v[last]) * (t - last * dt), float(self.v[last]), 0.0
        w = t / dt - k
        return tuple(float((1.0 - w) * y[k] + w * y[k + 1]) for y in (self.x, self.v, self.a))  # type: ignore[return-value]
