"""The follower's sensor: each step's :class:`~mpc_acc.controllers.base.Observation`.

The sensor reads the leader and the follower's state and gives two things:

* :meth:`Sensor.observe`, the true observation: the gap (bumper to bumper,
  with the cut-in jump of :class:`~mpc_acc.closedloop.leaders.CutInLeader`
  applied), the leader's speed and acceleration.  The simulation records it
  and checks collisions on it.
* :meth:`Sensor.report`, what the controller receives: the true observation
  cut to the sensor's range and passed through its fault model
  (:mod:`mpc_acc.closedloop.faults`), if any.

::

    sensor = Sensor(leader, gap0=30.0, faults=ScheduledFaults({50: "dropout"}))
    obs = sensor.observe(t, plant.state, plant.commanded_accel)  # truth
    cmd = ctrl.step(sensor.report(obs))       # what the controller sees
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from mpc_acc.controllers.base import Observation
from mpc_acc.errors import ParameterError

if TYPE_CHECKING:
    from mpc_acc.closedloop.faults import SensorFaults
    from mpc_acc.closedloop.leaders import Leader
    from mpc_acc.closedloop.plant import FollowerState

__all__ = ["Sensor"]


class Sensor:
    """Builds the observations of one run from the leader and the follower's state.

    Parameters
    ----------
    leader : Leader
        The vehicle ahead; a leader with a ``cut_in(t_prev, t)`` method
        (:class:`~mpc_acc.closedloop.leaders.CutInLeader`) makes the gap jump.
    gap0 : float
        Gap at ``t = 0`` [m]: the leader's position 0 is this far ahead of the
        follower's.
    faults : SensorFaults, optional
        Fault model applied by :meth:`report`; none by default.
    max_range : float, optional
        Range of the sensor [m], ``> 0``: a vehicle farther away is reported
        as none (``gap = inf``).  Infinite by default, and then every vehicle is
        reported and each controller applies its own ``detection_range``.

    Attributes
    ----------
    leader_x : float
        Position of the vehicle ahead at the last :meth:`observe` [m], in the
        follower's frame (the follower starts at 0); NaN before the first.
    """

    def __init__(self, leader: Leader, gap0: float, faults: SensorFaults | None = None,
                 max_range: float = math.inf) -> None:
        if isinstance(gap0, bool) or not isinstance(gap0, (int, float)) or not math.isfinite(gap0):
            raise ParameterError(f"sensor gap0 = {gap0!r} out of range (allowed: finite m)")
        if not (isinstance(max_range, (int, float)) and max_range > 0.0):
            raise ParameterError(f"sensor max_range = {max_range!r} out of range (allowed: > 0 m, inf)")
        self.leader = leader
        self.gap0 = gap0
        self.faults = faults
        self.max_range = max_range
        self._cut_in = getattr(leader, "cut_in", None)
        self.reset()

    def reset(self) -> None:
        """Start a new run: the initial gap, no cut-in yet, the fault model reset."""
        self._offset = self.gap0
        self._t_prev = -math.inf
        self.leader_x = math.nan
        if self.faults is not None:
            self.faults.reset()

    def observe(self, t: float, state: FollowerState, commanded_accel: float = math.nan) -> Observation:
        """The true observation at time ``t``; call once per step, in time order.

        Parameters
        ----------
        t : float
            Time [s].
        state : FollowerState
            The follower's state at ``t``.
        commanded_accel : float, optional
            The plant's commanded acceleration at ``t``
            (:attr:`~mpc_acc.closedloop.plant.Follower.commanded_accel`) [m/s^2];
            unknown (NaN) by default.

        Returns
        -------
        Observation
            The real gap [m] (``<= 0`` is a collision), the follower's speed and
            acceleration, the leader's speed and acceleration, the commanded
            acceleration.
        """
        xl, vl, al = self.leader.state(t)
        if self._cut_in is not None:
            jumped = self._cut_in(self._t_prev, t)
            if jumped is not None:  # the new vehicle is ``jumped`` m ahead of the follower now
                self._offset += jumped - (self._offset + xl - state.x)
            self._t_prev = t
        x_ahead = self._offset + xl
        self.leader_x = x_ahead
        return Observation(t=t, v=state.v, a=state.a, gap=x_ahead - state.x, v_l=vl, a_l=al,
                           a_cmd=commanded_accel)

    def detect(self, obs: Observation) -> Observation:
        """The true observation cut to the sensor's range (no faults).

        Parameters
        ----------
        obs : Observation
            From :meth:`observe`.

        Returns
        -------
        Observation
            ``obs``, with ``gap = inf`` if the vehicle is beyond ``max_range``.
        """
        if obs.gap > self.max_range:
            return replace(obs, gap=math.inf)
        return obs

    def report(self, obs: Observation) -> Observation:
        """What the controller receives this step: :meth:`detect`, then the fault model.

        Call once per control step, in order (it advances the fault model).

        Parameters
        ----------
        obs : Observation
            From :meth:`observe`.

        Returns
        -------
        Observation
            The reading handed to the controller.
        """
        if obs.gap > self.max_range:  # detect() inlined: one call less per step
            obs = replace(obs, gap=math.inf)
        if self.faults is None:
            return obs
        return self.faults.apply(obs)
