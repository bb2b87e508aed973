"""The leader as mpc-nlp sees it: its prediction, and its memory while the sensor loses it.

* ``gap = inf`` or ``gap > detection_range``: no leader (free cruise).
* a NaN in ``gap``, ``v_l`` or ``a_l``: the sensor lost the leader. For
  ``hold_steps`` steps the last leader observation is propagated with its
  constant-acceleration prediction (the follower's own displacement is
  integrated exactly from the observed speed, acceleration and the commanded
  jerk); afterwards the leader is lost and the controller cruises cautiously.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.base import Observation

__all__ = ["LeaderMemory", "LeaderStatus", "leader_prediction"]

FloatArray = npt.NDArray[np.float64]


class LeaderStatus(StrEnum):
    """What the step knows of the leader (``Command.info["leader"]``; the strings simulate counts)."""

    SEEN = "seen"
    """Observed and within the detection range."""
    NONE = "none"
    """No leader, or one beyond the detection range: free cruise."""
    HELD = "held"
    """Missing from the observation, its last prediction is held."""
    LOST = "lost"
    """Missing for longer than ``hold_steps`` (or never seen): cautious cruise."""


def leader_prediction(
    gap: float, v_l: float, a_l: float, t: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leader position, speed and acceleration at times ``t`` from now.

    Constant acceleration ``a_l`` until the leader stops (exact piecewise
    kinematics; it then stays at rest). Positions are measured from the
    follower's current position, so the leader starts at ``gap``.

    Parameters
    ----------
    gap : float
        Current gap [m].
    v_l, a_l : float
        Leader speed [m/s] (clipped at 0) and acceleration [m/s^2].
    t : array_like
        Times from now [s], non-negative.

    Returns
    -------
    x_l, v_l, a_l : ndarray
    """
    tt = np.asarray(t, dtype=float)
    v0 = max(float(v_l), 0.0)
    if a_l < 0.0:
        t_stop = v0 / -a_l
        ts = np.minimum(tt, t_stop)
        # A time within 1 ns of the stop counts as stopped, as in mpc-qp's prediction: the
        # stage-end times are cumulative sums, and a stop on a stage end must not depend on
        # how the sum rounded (a = a_l or a = 0 at v = 0 in the target).
        moving = tt < t_stop - 1e-9
        x = gap + v0 * ts + 0.5 * a_l * ts * ts
        v = np.where(moving, v0 + a_l * ts, 0.0)
        acc = np.where(moving, a_l, 0.0)
    else:
        x = gap + v0 * tt + 0.5 * a_l * tt * tt
        v = v0 + a_l * tt
        acc = np.full_like(tt, float(a_l))
    return x, v, acc


class LeaderMemory:
    """The last leader observation and the follower's displacement since, for a missing leader.

    Parameters
    ----------
    hold_steps : int
        Steps a missing leader is held on its last prediction.
    detection_range : float
        A (held) leader farther than this is no leader [m].
    """

    def __init__(self, hold_steps: int, detection_range: float) -> None:
        self.hold_steps = hold_steps
        self.detection_range = detection_range
        self.reset()

    def reset(self) -> None:
        """Forget the leader, the odometer and the last command."""
        self._seen: tuple[float, float, float, float] | None = None  # t, gap, v_l, a_l
        self._odo = 0.0  # follower displacement since _seen was taken [m]
        self._missing = 0
        self._prev_obs: Observation | None = None
        self._prev_jerk = 0.0

    def advance(self, obs: Observation) -> None:
        """Integrate the follower's displacement over the last step (call first in a step)."""
        prev = self._prev_obs
        if prev is not None and all(math.isfinite(z) for z in (prev.v, prev.a, obs.t, prev.t)):
            dt = max(obs.t - prev.t, 0.0)
            # Exact displacement under the jerk we commanded over the last step.
            self._odo += prev.v * dt + 0.5 * prev.a * dt * dt + self._prev_jerk * dt**3 / 6.0

    def observe(self, obs: Observation) -> tuple[Observation, LeaderStatus]:
        """The observation to plan on and the leader's status."""
        if obs.has_leader:
            self._seen = (obs.t, obs.gap, obs.v_l, obs.a_l)
            self._odo = 0.0
            self._missing = 0
            return obs, (LeaderStatus.SEEN if obs.gap <= self.detection_range else LeaderStatus.NONE)
        if math.isinf(obs.gap) and obs.gap > 0.0:
            self._seen = None
            self._missing = 0
            return obs, LeaderStatus.NONE
        # NaN somewhere: the leader is missing, not gone.
        self._missing += 1
        if self._seen is not None and self._missing <= self.hold_steps:
            t0, g0, vl0, al0 = self._seen
            xl, vl, al = leader_prediction(g0, vl0, al0, np.array([max(obs.t - t0, 0.0)]))
            eff = Observation(t=obs.t, v=obs.v, a=obs.a, gap=float(xl[0]) - self._odo, v_l=float(vl[0]),
                              a_l=float(al[0]))
            if eff.gap <= self.detection_range:
                return eff, LeaderStatus.HELD
        return obs, LeaderStatus.LOST

    def commanded(self, obs: Observation, jerk: float | None) -> None:
        """Record the step's observation and commanded jerk (for :meth:`advance` next step)."""
        self._prev_obs = obs
        self._prev_jerk = float(jerk) if jerk is not None else 0.0
