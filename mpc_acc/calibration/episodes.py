"""Approach episodes: a faster follower closing on a slower leader until the relative speed is near zero.

The paper's model (Eq. 14) starts where the driver begins to shed the closing
speed (the driving-simulator case: "deceleration began at t = 9.225 s") and ends
at zero relative speed. In a record that is, on the smoothed closing speed
``dv = v - v_l``:

1. a stretch where ``dv > dv_end`` (closing);
2. its start is the peak of ``dv`` in the stretch, which must reach ``dv_peak``
   (up to the peak the driver was still closing in, not approaching);
3. its end is the first sample after the peak with ``dv <= dv_end``;
4. it lasts between ``min_duration`` and ``max_duration``.

Defaults and why (the same for every file):

- ``dv_peak`` = 1.0 m/s: well above the noise of the leader speed derived from
  the spacing (0.1-0.3 m/s rms against the recorded speed on the ACC runs) and
  the smallest closing speed a driver reacts to visibly (a 1 m/s closing speed
  at 30 m gives an angular rate of the leader near the perception threshold,
  Michaels 1963, about 3e-3 rad/s for a 1.8 m wide car).
- ``dv_end`` = 0.25 m/s: "near zero" at that noise level.
- ``min_duration`` = 3 s: 30 samples; a shorter stretch fits the quintic to noise.
- ``max_duration`` = 60 s: the longest reaching time of the minjerk driver model
  (``max_time``) and of the MPCs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_acc.calibration.records import PairRecord
from mpc_acc.errors import ProblemError

__all__ = ["Episode", "EpisodeOptions", "find_episodes"]


@dataclass(frozen=True)
class EpisodeOptions:
    """Thresholds of the episode detection (see the module docstring for the defaults).

    Attributes
    ----------
    dv_peak : float
        Least peak closing speed [m/s].
    dv_end : float
        Closing speed at which the approach has ended [m/s].
    min_duration, max_duration : float
        Bounds of the episode's length [s].
    """

    dv_peak: float = 1.0
    dv_end: float = 0.25
    min_duration: float = 3.0
    max_duration: float = 60.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("dv_peak", 0.0, 50.0), ("dv_end", 0.0, 50.0), ("min_duration", 0.0, 600.0),
                             ("max_duration", 0.0, 3600.0)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int | float) or not (
                    math.isfinite(val) and lo < val <= hi):
                raise ProblemError(f"episodes.{name}", val, f"({lo:g}, {hi:g}]")
        if self.dv_end >= self.dv_peak:
            raise ProblemError("episodes.dv_end", self.dv_end, f"< episodes.dv_peak = {self.dv_peak:g} m/s")
        if self.min_duration >= self.max_duration:
            raise ProblemError("episodes.min_duration", self.min_duration,
                               f"< episodes.max_duration = {self.max_duration:g} s")


@dataclass(frozen=True)
class Episode:
    """One approach episode of a record: samples ``i0 .. i1`` inclusive.

    Attributes
    ----------
    i0, i1 : int
        First and last sample.
    t0, t1 : float
        Their times [s].
    dv0 : float
        Closing speed at the start [m/s], > 0.
    gap0 : float
        Gap at the start [m].
    """

    i0: int
    i1: int
    t0: float
    t1: float
    dv0: float
    gap0: float


def find_episodes(rec: PairRecord, options: EpisodeOptions | None = None) -> list[Episode]:
    """The approach episodes of ``rec`` in time order.

    Parameters
    ----------
    rec : PairRecord
        The follower's record.
    options : EpisodeOptions, optional
        Thresholds; the defaults otherwise.

    Returns
    -------
    list of Episode
        Possibly empty.
    """
    opt = options or EpisodeOptions()
    dv = rec.v_smooth - rec.v_l
    closing = np.concatenate([[False], dv > opt.dv_end, [False]])
    edges = np.diff(closing.astype(np.int8))
    starts, ends = np.flatnonzero(edges > 0), np.flatnonzero(edges < 0)  # stretch [s, e): e is the first not closing
    out: list[Episode] = []
    dt = rec.dt
    for s, e in zip(starts, ends, strict=True):
        i0 = int(e - 1 - np.argmax(dv[s:e][::-1]))  # the last sample at the peak: a plateau is still closing in
        if dv[i0] < opt.dv_peak or e >= rec.n:
            continue  # too slow a closing speed, or the record ends before the relative speed vanishes
        i1 = int(e)
        length = (i1 - i0) * dt
        if opt.min_duration <= length <= opt.max_duration:
            out.append(Episode(i0, i1, float(rec.t[i0]), float(rec.t[i1]), float(dv[i0]), float(rec.gap[i0])))
    return out
