"""What a law knows about the vehicle ahead when the sensor gives nothing for a few steps.

Every step the observation is classified (:class:`LeaderStatus`):

``leader``
    a vehicle ahead with finite values within the detection range;
``free``
    no vehicle (``gap = inf``), or one beyond the detection range;
``held``
    the sensor gave nothing (a NaN gap, or a non-finite leader speed or
    acceleration): for up to ``hold_steps`` steps the last valid leader is
    predicted forward (:func:`~mpc_acc.controllers.common.prediction.leader_state`)
    against the follower's own odometry;
``lost``
    still nothing after that: the law drives on without a leader, and
    :attr:`LeaderMemory.lost_speed` keeps the follower's speed when the leader
    was lost (mpc-qp caps its set speed there).

Usage, once per step::

    status, gap, v_l, a_l = mem.observe(obs)   # odometry since the previous observation, then classify
"""

from __future__ import annotations

import math
from enum import StrEnum

from mpc_acc.controllers.base import Observation
from mpc_acc.controllers.common.prediction import leader_state

__all__ = ["LeaderMemory", "LeaderStatus"]


class LeaderStatus(StrEnum):
    """The leader as a law sees it at one step (str-valued: ``Command.info["leader"]``)."""

    LEADER = "leader"
    FREE = "free"
    HELD = "held"
    LOST = "lost"


class LeaderMemory:
    """The last valid leader, the follower's odometry and the count of missing steps.

    Parameters
    ----------
    hold_steps : int
        Steps a missing leader is predicted forward before it counts as lost.
    detection_range : float
        A vehicle (seen or held) farther than this is ignored [m].
    dt : float
        Control step [s]; the odometry skips gaps between observations of 10
        steps or more (a restart, not a step).
    t_accel : float, optional
        Longest predicted acceleration phase of a held leader [s] (mpc-qp: none).

    Attributes
    ----------
    odometer : float
        Follower's travelled distance since the reset [m].
    missing : int
        Consecutive steps without a valid leader (0 while one is seen).
    lost_speed : float or None
        Follower's speed when the leader was lost; None unless ``lost``.
    """

    __slots__ = ("_last", "_ref", "detection_range", "dt", "hold_steps", "lost_speed", "missing", "odometer",
                 "t_accel")

    def __init__(self, hold_steps: int, detection_range: float, dt: float, t_accel: float = math.inf) -> None:
        self.hold_steps = hold_steps
        self.detection_range = detection_range
        self.dt = dt
        self.t_accel = t_accel
        self.reset()

    def reset(self, obs: Observation | None = None) -> None:
        """Forget the leader and the odometry; ``obs`` is the first observation, if known."""
        self.odometer = 0.0
        self.missing = 0
        self.lost_speed: float | None = None
        self._ref: tuple[float, float, float, float, float] | None = None  # t, gap, v_l, a_l, odometer
        self._last = obs

    def observe(self, obs: Observation, jerk: float = 0.0) -> tuple[LeaderStatus, float, float, float]:
        """Advance the odometry to ``obs`` and classify it: ``(status, gap, v_l, a_l)`` to plan on.

        Parameters
        ----------
        obs : Observation
            This step's observation.
        jerk : float, optional
            Jerk commanded over the last step [m/s^3], for the odometry (mpc-qp: none).

        Returns
        -------
        tuple
            ``(LEADER or HELD, gap, v_l, a_l)``, or ``(FREE or LOST, inf, 0, 0)`` without a leader.
        """
        last = self._last
        if last is not None and math.isfinite(last.v) and math.isfinite(last.a):
            el = obs.t - last.t
            if 0.0 < el < 10.0 * self.dt:
                step = last.v * el + 0.5 * last.a * el * el
                if jerk:
                    step += jerk * el**3 / 6.0
                self.odometer += step
        self._last = obs
        if obs.has_leader:
            self.missing = 0
            self.lost_speed = None
            self._ref = (obs.t, obs.gap, obs.v_l, obs.a_l, self.odometer)
            if obs.gap > self.detection_range:
                return LeaderStatus.FREE, math.inf, 0.0, 0.0
            return LeaderStatus.LEADER, obs.gap, obs.v_l, obs.a_l
        if obs.gap == math.inf:
            self.missing = 0
            self.lost_speed = None
            self._ref = None
            return LeaderStatus.FREE, math.inf, 0.0, 0.0
        # The sensor gave nothing: hold the last leader's prediction for a few steps.
        self.missing += 1
        ref = self._ref
        if ref is not None and self.missing <= self.hold_steps:
            t_ref, g_ref, vl_ref, al_ref, odo_ref = ref
            x, v, a = leader_state(vl_ref, al_ref, max(0.0, obs.t - t_ref), self.t_accel)
            gap = g_ref + x - (self.odometer - odo_ref)
            if gap <= self.detection_range:
                return LeaderStatus.HELD, gap, v, a
            return LeaderStatus.FREE, math.inf, 0.0, 0.0
        if self.lost_speed is None:
            self.lost_speed = max(obs.v, 0.0) if math.isfinite(obs.v) else 0.0
        return LeaderStatus.LOST, math.inf, 0.0, 0.0
