"""Analytic leader profiles: constant, braking, stop-and-go, sine, cut-in, piecewise acceleration.

Every profile is exact piecewise kinematics (no numerical integration).  A
leader that decelerates stops at zero speed and stays there with zero
acceleration.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from functools import cached_property

from mpc_acc.closedloop.leaders.base import MAX_ACCEL, MAX_DECEL, MAX_SPEED, Leader, check_range, check_time
from mpc_acc.constants import MIN_GAP, MIN_PERIOD, MIN_RATE
from mpc_acc.errors import ProblemError

__all__ = [
    "BrakingLeader",
    "ConstantSpeedLeader",
    "CutInLeader",
    "PiecewiseAccelLeader",
    "SineLeader",
    "StopAndGoLeader",
]


MIN_CYCLE_SPEED = 0.1
"""Lowest cruise speed of a stop-and-go leader [m/s]."""


# --------------------------------------------------------------------------
# piecewise-constant-acceleration machinery


@dataclass(frozen=True)
class _Segments:
    """Exact piecewise-constant-acceleration kinematics.

    Segment ``k`` starts at ``t0[k]`` with position ``x0[k]``, speed ``v0[k]``
    and has acceleration ``acc[k]``; the last segment lasts forever.
    """

    t0: tuple[float, ...]
    x0: tuple[float, ...]
    v0: tuple[float, ...]
    acc: tuple[float, ...]

    @classmethod
    def build(cls, v_init: float, pieces: list[tuple[float, float, float]]) -> _Segments:
        """Build from ``(duration s, accel m/s^2, end speed m/s)`` pieces.

        The final piece's duration is ignored (it lasts forever).  End speeds
        are given explicitly so that stops land exactly on 0.
        """
        t0, x0, v0, acc = [0.0], [0.0], [v_init], []
        for k, (dur, a, v_end) in enumerate(pieces):
            acc.append(a)
            if k == len(pieces) - 1:
                break
            t0.append(t0[-1] + dur)
            x0.append(x0[-1] + 0.5 * (v0[-1] + v_end) * dur)
            v0.append(v_end)
        return cls(tuple(t0), tuple(x0), tuple(v0), tuple(acc))

    def eval(self, t: float) -> tuple[float, float, float]:
        if t < 0.0:
            return self.v0[0] * t, self.v0[0], 0.0
        k = bisect.bisect_right(self.t0, t) - 1
        tau = t - self.t0[k]
        a = self.acc[k]
        v = self.v0[k] + a * tau
        if a < 0.0 and v <= 0.0:  # the last segment may brake to a stop
            t_stop = self.v0[k] / -a
            return self.x0[k] + 0.5 * self.v0[k] * t_stop, 0.0, 0.0
        return self.x0[k] + self.v0[k] * tau + 0.5 * a * tau * tau, v, a

    @property
    def end_time(self) -> float:
        """Start time of the last segment, s."""
        return self.t0[-1]

    @property
    def end_position(self) -> float:
        """Position at the start of the last segment, m."""
        return self.x0[-1]


# --------------------------------------------------------------------------
# analytic profiles


@dataclass(frozen=True)
class ConstantSpeedLeader(Leader):
    """Leader at constant acceleration from an initial speed.

    Parameters
    ----------
    speed : float
        Initial speed, m/s, in [0, 100].
    accel : float, optional
        Constant acceleration, m/s^2, in [-15, 10].  With ``accel < 0`` the
        leader stops at ``t = speed / -accel`` and stays at rest.
    name : str, optional
        Label.
    """

    speed: float  # m/s
    accel: float = 0.0  # m/s^2
    name: str = field(default="constant_speed", kw_only=True)

    def __post_init__(self) -> None:
        check_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        check_range("leader.accel", self.accel, -MAX_DECEL, MAX_ACCEL, "m/s^2")

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = check_time(t)
        v0, a = float(self.speed), float(self.accel)
        if t < 0.0:
            return v0 * t, v0, 0.0
        if a < 0.0:
            t_stop = v0 / -a
            if t >= t_stop:
                return 0.5 * v0 * t_stop, 0.0, 0.0
        return v0 * t + 0.5 * a * t * t, v0 + a * t, a


@dataclass(frozen=True)
class BrakingLeader(Leader):
    """Leader cruising, then braking at a constant rate to a final speed.

    Parameters
    ----------
    speed : float
        Initial (cruise) speed, m/s, in [0, 100].
    start : float
        Time braking starts, s, ``>= 0``.
    decel : float
        Braking deceleration, m/s^2, a positive number in (0, 15].
    final_speed : float, optional
        Speed after braking, m/s, in [0, speed]; 0 (a full stop) by default.
    name : str, optional
        Label.
    """

    speed: float  # m/s
    start: float  # s
    decel: float  # m/s^2, positive
    final_speed: float = 0.0  # m/s
    name: str = field(default="braking", kw_only=True)

    def __post_init__(self) -> None:
        v = check_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        check_range("leader.start", self.start, 0.0, 1e9, "s")
        check_range("leader.decel", self.decel, MIN_RATE, MAX_DECEL, "m/s^2")
        check_range("leader.final_speed", self.final_speed, 0.0, v, "m/s (<= leader.speed)")

    @cached_property
    def _segments(self) -> _Segments:
        v, vf, d = float(self.speed), float(self.final_speed), float(self.decel)
        return _Segments.build(v, [(float(self.start), 0.0, v), ((v - vf) / d, -d, vf), (0.0, 0.0, vf)])

    @property
    def stop_time(self) -> float:
        """Time braking ends, s."""
        return float(self.start) + (float(self.speed) - float(self.final_speed)) / float(self.decel)

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        return self._segments.eval(check_time(t))


@dataclass(frozen=True)
class StopAndGoLeader(Leader):
    """Leader repeating cruise / brake to a stop / dwell / accelerate cycles.

    One cycle: cruise at ``speed`` for ``cruise`` s, brake at ``decel`` to a
    stop, stand still for ``dwell`` s, accelerate at ``accel`` back to
    ``speed``.  The leader starts at the beginning of a cycle.

    Parameters
    ----------
    speed : float
        Cruise speed, m/s, in (0, 100].
    cruise : float, optional
        Cruise time per cycle, s, ``>= 0``.
    decel : float, optional
        Braking deceleration, m/s^2, in (0, 15].
    dwell : float, optional
        Standstill time per cycle, s, ``>= 0``.
    accel : float, optional
        Acceleration back to speed, m/s^2, in (0, 10].
    cycles : int or None, optional
        Number of cycles; after the last one the leader cruises forever.
        ``None`` (default) repeats forever.
    name : str, optional
        Label.
    """

    speed: float  # m/s
    cruise: float = 10.0  # s
    decel: float = 2.0  # m/s^2, positive
    dwell: float = 5.0  # s
    accel: float = 1.5  # m/s^2
    cycles: int | None = None
    name: str = field(default="stop_and_go", kw_only=True)

    def __post_init__(self) -> None:
        # A cycle must last: at a subnormal speed v / decel is 0 and the cycle count t / period infinite.
        check_range("leader.speed", self.speed, MIN_CYCLE_SPEED, MAX_SPEED, "m/s")
        check_range("leader.cruise", self.cruise, 0.0, 1e9, "s")
        check_range("leader.decel", self.decel, MIN_RATE, MAX_DECEL, "m/s^2")
        check_range("leader.dwell", self.dwell, 0.0, 1e9, "s")
        check_range("leader.accel", self.accel, MIN_RATE, MAX_ACCEL, "m/s^2")
        if self.cycles is not None and (
            isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or self.cycles < 1
        ):
            raise ProblemError("leader.cycles", self.cycles, "an integer >= 1 or None")

    @cached_property
    def _cycle(self) -> _Segments:
        v, d, a = float(self.speed), float(self.decel), float(self.accel)
        return _Segments.build(
            v,
            [
                (float(self.cruise), 0.0, v),
                (v / d, -d, 0.0),
                (float(self.dwell), 0.0, 0.0),
                (v / a, a, v),
                (0.0, 0.0, v),
            ],
        )

    @property
    def period(self) -> float:
        """Duration of one cycle, s."""
        return self._cycle.end_time

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = check_time(t)
        seg = self._cycle
        v = float(self.speed)
        if t < 0.0:
            return v * t, v, 0.0
        period, dist = seg.end_time, seg.end_position
        n = math.floor(t / period)
        if self.cycles is not None and n >= self.cycles:
            t_end = self.cycles * period
            return self.cycles * dist + v * (t - t_end), v, 0.0
        x, vv, a = seg.eval(t - n * period)
        return n * dist + x, vv, a


@dataclass(frozen=True)
class SineLeader(Leader):
    """Leader with a sinusoidal speed, ``v = speed + amplitude sin(2 pi t / period)``.

    Position is the exact integral,
    ``x = speed t + amplitude period / (2 pi) (1 - cos(2 pi t / period))``.

    Parameters
    ----------
    speed : float
        Mean speed, m/s, in [0, 100].
    amplitude : float
        Speed amplitude, m/s, in [0, speed] so the speed never goes negative.
    period : float
        Period, s, ``> 0``.
    name : str, optional
        Label.
    """

    speed: float  # m/s
    amplitude: float  # m/s
    period: float  # s
    name: str = field(default="sine", kw_only=True)

    def __post_init__(self) -> None:
        v = check_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        check_range("leader.amplitude", self.amplitude, 0.0, v, "m/s (<= leader.speed)")
        check_range("leader.period", self.period, MIN_PERIOD, 1e9, "s")

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = check_time(t)
        v0, amp = float(self.speed), float(self.amplitude)
        if t < 0.0:
            return v0 * t, v0, 0.0
        w = 2.0 * math.pi / float(self.period)
        x = v0 * t + amp / w * (1.0 - math.cos(w * t))
        v = max(0.0, v0 + amp * math.sin(w * t))
        return x, v, amp * w * math.cos(w * t)


@dataclass(frozen=True)
class CutInLeader(Leader):
    """The vehicle ahead when another vehicle cuts in at a given time.

    Before ``time`` the vehicle ahead is the original leader at constant
    ``speed``.  At ``time`` a new vehicle cuts in ``gap`` metres ahead of the
    *follower*, moving at ``new_speed`` and then at constant acceleration
    ``accel`` (stopping at zero speed if ``accel < 0``).

    Design
    ------
    :meth:`state` returns the state of whichever vehicle is ahead.  Its
    position is *continuous* at ``time``: from ``time`` on it is the original
    leader's position at ``time`` plus the distance the new vehicle has
    travelled since ``time``.  Speed and acceleration jump.  The gap jump
    cannot be expressed in the leader's own frame because it depends on the
    follower, so the sensor (:class:`mpc_acc.closedloop.sensor.Sensor`)
    applies it: at the first sample time ``t >= cut_in_time`` (see
    :meth:`cut_in`), it adds a constant offset to the leader position so that
    the gap equals ``cut_in_gap`` at that time::

        gap = offset + x_leader(t) - x_follower(t)      # offset starts at the initial gap
        if leader.cut_in(t_prev, t) is not None:
            offset += leader.cut_in_gap - gap           # gap is now cut_in_gap

    If ``time`` falls on a simulation sample the result is exact.

    Parameters
    ----------
    speed : float
        Original leader's constant speed, m/s, in [0, 100].
    time : float
        Cut-in time, s, ``>= 0``.
    gap : float
        Gap from the follower's front to the new vehicle's rear at the cut-in,
        m, in (0, 1000].
    new_speed : float
        New vehicle's speed at the cut-in, m/s, in [0, 100].
    accel : float, optional
        New vehicle's constant acceleration after the cut-in, m/s^2, in
        [-15, 10].
    name : str, optional
        Label.
    """

    speed: float  # m/s
    time: float  # s
    gap: float  # m
    new_speed: float  # m/s
    accel: float = 0.0  # m/s^2
    name: str = field(default="cut_in", kw_only=True)

    def __post_init__(self) -> None:
        check_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        check_range("leader.time", self.time, 0.0, 1e9, "s")
        check_range("leader.gap", self.gap, MIN_GAP, 1000.0, "m")
        check_range("leader.new_speed", self.new_speed, 0.0, MAX_SPEED, "m/s")
        check_range("leader.accel", self.accel, -MAX_DECEL, MAX_ACCEL, "m/s^2")

    @property
    def cut_in_time(self) -> float:
        """Time of the cut-in, s."""
        return float(self.time)

    @property
    def cut_in_gap(self) -> float:
        """Gap to the follower right after the cut-in, m."""
        return float(self.gap)

    def cut_in(self, t_prev: float, t_now: float) -> float | None:
        """Return the new gap if the cut-in happens in ``(t_prev, t_now]``.

        A simulation starting at ``t = 0`` with ``time == 0`` should call
        ``cut_in(-inf, 0.0)`` once (or treat the initial gap as ``gap``).

        Parameters
        ----------
        t_prev, t_now : float
            Previous and current simulation times, s.

        Returns
        -------
        float or None
            ``cut_in_gap`` (m) when ``t_prev < cut_in_time <= t_now``, else
            ``None``.
        """
        return self.cut_in_gap if t_prev < self.cut_in_time <= t_now else None

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` of the vehicle ahead at ``t`` s."""
        t = check_time(t)
        v0, tc = float(self.speed), float(self.time)
        if t < tc:
            return v0 * t, v0, 0.0
        x, v, a = ConstantSpeedLeader(float(self.new_speed), float(self.accel)).state(t - tc)
        return v0 * tc + x, v, a


@dataclass(frozen=True)
class PiecewiseAccelLeader(Leader):
    """Leader with piecewise-constant acceleration, its speed held within ``[0, v_max]``.

    Segment ``k`` starts at ``times[k]`` (``times[0] = 0``) with acceleration
    ``accels[k]``; when the speed reaches 0 or ``v_max`` inside a segment the
    leader holds that speed (acceleration 0) until the next segment. Used to
    draw random and adversarial leaders in the safety tests.

    Parameters
    ----------
    speed : float
        Initial speed [m/s].
    times : tuple of float
        Segment start times [s], increasing, starting at 0.
    accels : tuple of float
        Acceleration of each segment [m/s^2].
    v_max : float
        Speed cap [m/s].
    """

    speed: float
    times: tuple[float, ...]
    accels: tuple[float, ...]
    v_max: float = 40.0
    name: str = field(default="piecewise_accel", kw_only=True)
    _knots: tuple[tuple[float, float, float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("leader.speed", self.speed, 0.0, self.v_max, "m/s")
        if len(self.times) != len(self.accels) or not self.times or self.times[0] != 0.0:
            raise ProblemError("leader.times", self.times, "increasing, starting at 0, one per acceleration")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ProblemError("leader.times", self.times, "strictly increasing")
        knots: list[tuple[float, float, float, float]] = []  # (t0, x0, v0, a) pieces, exact
        x, v = 0.0, float(self.speed)
        bounds = [*self.times[1:], math.inf]
        for t0, t1, acc_in in zip(self.times, bounds, self.accels, strict=True):
            acc = float(acc_in) if abs(acc_in) > 1e-9 else 0.0
            if acc > 0.0 and v < self.v_max:
                t_hit = t0 + (self.v_max - v) / acc
            elif acc < 0.0 and v > 0.0:
                t_hit = t0 + v / -acc
            else:  # zero acceleration, or pushing against a bound: hold the speed
                t_hit, acc = math.inf, 0.0
            knots.append((t0, x, v, acc))
            t_end = min(t_hit, t1)
            if t_end < t1:
                x += v * (t_end - t0) + 0.5 * acc * (t_end - t0) ** 2
                v = self.v_max if acc > 0.0 else 0.0
                knots.append((t_end, x, v, 0.0))
            if math.isfinite(t1):
                tau = t1 - knots[-1][0]
                x = knots[-1][1] + knots[-1][2] * tau + 0.5 * knots[-1][3] * tau * tau
                v = knots[-1][2] + knots[-1][3] * tau
        object.__setattr__(self, "_knots", tuple(knots))

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = check_time(t)
        if t < 0.0:
            return self.speed * t, float(self.speed), 0.0
        k = bisect.bisect_right([kn[0] for kn in self._knots], t) - 1
        t0, x0, v0, a = self._knots[k]
        tau = t - t0
        return x0 + v0 * tau + 0.5 * a * tau * tau, max(v0 + a * tau, 0.0), a
