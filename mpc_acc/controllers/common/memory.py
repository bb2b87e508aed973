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

``held`` and ``lost`` are the strings the closed loop counts
(``leader_held_steps``, ``leader_lost_steps``).

Usage, once per step::

    status, gap, v_l, a_l = mem.observe(obs)          # odometry since the previous observation, then classify
    status, gap, v_l, a_l = mem.observe(obs, jerk=u)  # odometer="jerk": u was commanded over the last step
    mem.advance(obs, jerk=u)                          # odometry only (a step that plans nothing)

The laws differ in the details, each an explicit parameter (their results are
unchanged by the move to one memory):

mpc-qp
    ``odometer="accel"``, ``restart_steps=10``, ``beyond_range=FREE``; its held
    leader's acceleration phase is capped like its prediction (``t_accel``).
mpc-nlp
    ``odometer="jerk"``, ``restart_steps=inf``, ``beyond_range=LOST``.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Literal

from mpc_acc.controllers.base import Observation
from mpc_acc.controllers.common.prediction import leader_state

__all__ = ["LeaderMemory", "LeaderStatus"]

Odometer = Literal["accel", "jerk"]


class LeaderStatus(StrEnum):
    """The leader as a law sees it at one step (str-valued: ``Command.info["leader"]``)."""

    LEADER = "leader"
    FREE = "free"
    HELD = "held"
    LOST = "lost"


_LEADER, _FREE = LeaderStatus.LEADER, LeaderStatus.FREE


class LeaderMemory:
    """The last valid leader, the follower's odometry and the count of missing steps.

    Parameters
    ----------
    hold_steps : int
        Steps a missing leader is predicted forward before it counts as lost.
    detection_range : float
        A vehicle (seen or held) farther than this is ignored [m].
    dt : float
        Control step [s].
    t_accel : float, optional
        Longest predicted acceleration phase of a held leader [s] (mpc-qp: its
        ``leader_accel_time``; mpc-nlp: none).
    odometer : {"accel", "jerk"}, optional
        How the follower's travel since the last sighting is measured.
        ``"accel"`` (mpc-qp): ``v el + a el^2 / 2`` per observation interval
        ``el``, from the previous observation's speed and acceleration (the
        ``jerk`` argument is not used); the travel since the sighting is the
        difference of the running total. ``"jerk"`` (mpc-nlp): plus ``u el^3 /
        6`` for the jerk ``u`` commanded over the interval (exact for the
        plant), summed from zero at the sighting, and the held gap is summed as
        ``(gap + predicted leader displacement) - travel``. The two round
        differently.
    restart_steps : float, optional
        An observation interval of this many control steps or more is a restart,
        not a step: no odometry over it (mpc-qp: 10; mpc-nlp: ``inf``).
    beyond_range : LeaderStatus, optional
        The status of a held leader predicted beyond the detection range: ``FREE``
        (mpc-qp) or ``LOST`` (mpc-nlp; it counts as lost and cruises cautiously).

    Attributes
    ----------
    odometer : float
        Follower's travelled distance since the reset [m].
    missing : int
        Consecutive steps without a valid leader (0 while one is seen).
    lost_speed : float or None
        Follower's speed when the leader was lost; None unless ``lost``.
    """

    __slots__ = ("_jerk", "_last", "_max_el", "_ref", "_since", "beyond_range", "detection_range", "dt",
                 "hold_steps", "lost_speed", "missing", "odometer", "odometer_kind", "restart_steps", "t_accel")

    def __init__(self, hold_steps: int, detection_range: float, dt: float, t_accel: float = math.inf,
                 odometer: Odometer = "accel", restart_steps: float = 10.0,
                 beyond_range: LeaderStatus = LeaderStatus.FREE) -> None:
        if odometer not in ("accel", "jerk"):
            raise ValueError(f"odometer = {odometer!r} unknown (allowed: accel, jerk)")
        if beyond_range not in (LeaderStatus.FREE, LeaderStatus.LOST):
            raise ValueError(f"beyond_range = {beyond_range!r} must be LeaderStatus.FREE or LeaderStatus.LOST")
        self.hold_steps = hold_steps
        self.detection_range = detection_range
        self.dt = dt
        self.t_accel = t_accel
        self.odometer_kind = odometer
        self.restart_steps = restart_steps
        self.beyond_range = beyond_range
        self._jerk = odometer == "jerk"
        self._max_el = restart_steps * dt
        self.reset()

    def reset(self, obs: Observation | None = None) -> None:
        """Forget the leader and the odometry; ``obs`` is the first observation, if known."""
        self.odometer = 0.0
        self._since = 0.0  # odometer="jerk": travel since the last sighting [m]
        self.missing = 0
        self.lost_speed: float | None = None
        self._ref: tuple[float, float, float, float, float] | None = None  # t, gap, v_l, a_l, odometer
        self._last = obs

    def advance(self, obs: Observation, jerk: float = 0.0) -> None:
        """Odometry from the previous observation to ``obs`` (no classification).

        Parameters
        ----------
        obs : Observation
            This step's observation (the next step's previous one).
        jerk : float, optional
            Jerk commanded over the last step [m/s^3] (``odometer="jerk"`` only).
        """
        last = self._last
        if last is not None and math.isfinite(last.v) and math.isfinite(last.a):
            el = obs.t - last.t
            if 0.0 < el < self._max_el:
                step = last.v * el + 0.5 * last.a * el * el
                if self._jerk:
                    step += jerk * el**3 / 6.0
                    self._since += step
                self.odometer += step
        self._last = obs

    def observe(self, obs: Observation, jerk: float = 0.0) -> tuple[LeaderStatus, float, float, float]:
        """Advance the odometry to ``obs`` and classify it: ``(status, gap, v_l, a_l)`` to plan on.

        Parameters
        ----------
        obs : Observation
            This step's observation.
        jerk : float, optional
            Jerk commanded over the last step [m/s^3] (``odometer="jerk"`` only).

        Returns
        -------
        tuple
            ``(LEADER or HELD, gap, v_l, a_l)``, or ``(FREE or LOST, inf, 0, 0)`` without a leader.
        """
        self.advance(obs, jerk)
        g = obs.gap
        if math.isfinite(g) and math.isfinite(obs.v_l) and math.isfinite(obs.a_l):  # obs.has_leader, inline
            self.missing = 0
            self.lost_speed = None
            self._ref = (obs.t, g, obs.v_l, obs.a_l, self.odometer)
            self._since = 0.0
            if g > self.detection_range:
                return _FREE, math.inf, 0.0, 0.0
            return _LEADER, g, obs.v_l, obs.a_l
        if g == math.inf:
            self.missing = 0
            self.lost_speed = None
            self._ref = None
            return LeaderStatus.FREE, math.inf, 0.0, 0.0
        # The sensor gave nothing: hold the last leader's prediction for a few steps.
        self.missing += 1
        ref = self._ref
        if ref is not None and self.missing <= self.hold_steps:
            t_ref, g_ref, vl_ref, al_ref, odo_ref = ref
            if self._jerk:
                x, v, a = leader_state(vl_ref, al_ref, max(0.0, obs.t - t_ref), self.t_accel, x0=g_ref)
                gap = x - self._since
            else:
                x, v, a = leader_state(vl_ref, al_ref, max(0.0, obs.t - t_ref), self.t_accel)
                gap = g_ref + x - (self.odometer - odo_ref)
            if gap <= self.detection_range:
                return LeaderStatus.HELD, gap, v, a
            if self.beyond_range is LeaderStatus.FREE:
                return LeaderStatus.FREE, math.inf, 0.0, 0.0
        if self.lost_speed is None:
            self.lost_speed = max(obs.v, 0.0) if math.isfinite(obs.v) else 0.0
        return LeaderStatus.LOST, math.inf, 0.0, 0.0
