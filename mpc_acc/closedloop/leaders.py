"""Leader vehicles: analytic speed profiles and recorded speed traces.

A leader is a frozen object whose :meth:`Leader.state` returns the leader's
``(position m, speed m/s, acceleration m/s^2)`` at a time ``t`` (s).  Position
0 at ``t = 0`` is the leader's initial position; the simulation adds the
initial gap.  Speeds are never negative: a leader that decelerates stops at
zero speed and stays there with zero acceleration.  All analytic profiles are
exact piecewise kinematics (no numerical integration).

Before ``t = 0`` every leader is extrapolated at its initial speed with zero
acceleration.

Recorded traces are loaded with :func:`load_trace` (shipped names are listed
by :func:`trace_names`) and driven by :class:`TraceLeader`.
"""

from __future__ import annotations

import bisect
import csv
import importlib.resources
import io
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.errors import InputError, ProblemError

__all__ = [
    "BrakingLeader",
    "ConstantSpeedLeader",
    "CutInLeader",
    "Leader",
    "SineLeader",
    "StopAndGoLeader",
    "Trace",
    "TraceLeader",
    "load_trace",
    "trace_names",
]

FloatArray = npt.NDArray[np.float64]

MAX_SPEED = 100.0  # m/s, upper bound accepted for any leader speed
MAX_DECEL = 15.0  # m/s^2
MAX_ACCEL = 10.0  # m/s^2
MPH = 0.44704  # m/s per mph
KPH = 1.0 / 3.6  # m/s per km/h


# --------------------------------------------------------------------------
# validation helpers


def _num(field_name: str, value: Any, allowed: str) -> float:
    """Return ``value`` as a finite float or raise :class:`ProblemError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ProblemError(field_name, value, allowed, reason="must be a real number")
    out = float(value)
    if not math.isfinite(out):
        raise ProblemError(field_name, value, allowed, reason="must be finite")
    return out


def _in_range(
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
    out = _num(field_name, value, allowed)
    if out < lo or out > hi or (lo_open and out == lo):
        raise ProblemError(field_name, value, allowed)
    return out


# --------------------------------------------------------------------------
# base class and piecewise-constant-acceleration machinery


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


def _check_t(t: float) -> float:
    return _num("t", t, "finite s")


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
        _in_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        _in_range("leader.accel", self.accel, -MAX_DECEL, MAX_ACCEL, "m/s^2")

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = _check_t(t)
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
        v = _in_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        _in_range("leader.start", self.start, 0.0, 1e9, "s")
        _in_range("leader.decel", self.decel, 0.0, MAX_DECEL, "m/s^2", lo_open=True)
        _in_range("leader.final_speed", self.final_speed, 0.0, v, "m/s (<= leader.speed)")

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
        return self._segments.eval(_check_t(t))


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
        _in_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s", lo_open=True)
        _in_range("leader.cruise", self.cruise, 0.0, 1e9, "s")
        _in_range("leader.decel", self.decel, 0.0, MAX_DECEL, "m/s^2", lo_open=True)
        _in_range("leader.dwell", self.dwell, 0.0, 1e9, "s")
        _in_range("leader.accel", self.accel, 0.0, MAX_ACCEL, "m/s^2", lo_open=True)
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
        t = _check_t(t)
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
        v = _in_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        _in_range("leader.amplitude", self.amplitude, 0.0, v, "m/s (<= leader.speed)")
        _in_range("leader.period", self.period, 0.0, 1e9, "s", lo_open=True)

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = _check_t(t)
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
    follower, so the simulation applies it: at the first simulation time
    ``t >= cut_in_time`` (see :meth:`cut_in`), it adds a constant offset to
    the leader position so that the gap equals ``cut_in_gap`` at that time::

        gap = d0 + offset + x_leader(t) - x_follower(t)
        if leader.cut_in(t_prev, t) is not None:
            offset += leader.cut_in_gap - gap   # gap is now cut_in_gap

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
        _in_range("leader.speed", self.speed, 0.0, MAX_SPEED, "m/s")
        _in_range("leader.time", self.time, 0.0, 1e9, "s")
        _in_range("leader.gap", self.gap, 0.0, 1000.0, "m", lo_open=True)
        _in_range("leader.new_speed", self.new_speed, 0.0, MAX_SPEED, "m/s")
        _in_range("leader.accel", self.accel, -MAX_DECEL, MAX_ACCEL, "m/s^2")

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
        t = _check_t(t)
        v0, tc = float(self.speed), float(self.time)
        if t < tc:
            return v0 * t, v0, 0.0
        x, v, a = ConstantSpeedLeader(float(self.new_speed), float(self.accel)).state(t - tc)
        return v0 * tc + x, v, a


# --------------------------------------------------------------------------
# traces


_SHIPPED: dict[str, str] = {
    "udds": "udds.csv",
    "hwfet": "hwfet.csv",
    "us06": "us06.csv",
    "wltc_3b": "wltc_3b.csv",
    "tsdc_trip_42648": "tsdc_trip_42648.csv",
    "cmap_4115766_1_2007-03-28": "cmap_4115766_1_2007-03-28.csv",
}
_ALIASES: dict[str, str] = {
    "wltc": "wltc_3b",
    "real_trip_tsdc": "tsdc_trip_42648",
    "real_trip": "cmap_4115766_1_2007-03-28",
    "cmap": "cmap_4115766_1_2007-03-28",
}

_TIME_COLS = ("t", "time", "time_s", "seconds", "secs")
_SPEED_COLS: tuple[tuple[str, float], ...] = (
    ("v", 1.0),
    ("speed", 1.0),
    ("speed_mps", 1.0),
    ("mps", 1.0),
    ("speed_kph", KPH),
    ("kph", KPH),
    ("speed_kmh", KPH),
    ("kmh", KPH),
    ("speed_mph", MPH),
    ("mph", MPH),
)
GAP_THRESHOLD = 2.0  # s, raw sample intervals longer than this are reported as gaps


def trace_names() -> list[str]:
    """Return the names of the shipped traces (without aliases).

    Returns
    -------
    list of str
        Names accepted by :func:`load_trace`; the aliases ``wltc``,
        ``real_trip_tsdc``, ``real_trip`` and ``cmap`` are also accepted.
    """
    return list(_SHIPPED)


@dataclass(frozen=True, eq=False)
class Trace:
    """A leader speed trace sampled uniformly from ``t = 0``.

    Parameters
    ----------
    name : str
        Trace name (shipped name or file stem).
    t : ndarray
        Sample times, s: ``k * dt``.
    v : ndarray
        Speeds, m/s, ``>= 0``, with finite-difference acceleration within
        the loader's bounds.
    dt : float
        Sample interval, s.
    source_path : str
        The file read.
    repairs : tuple of str
        Human-readable description of every repair applied.
    fmt : str
        Detected format: ``"fastsim"``, ``"tsdc"``, ``"cmap"`` or ``"generic"``.
    n_raw : int
        Number of data rows read from the file.
    """

    name: str
    t: FloatArray  # s
    v: FloatArray  # m/s
    dt: float  # s
    source_path: str
    repairs: tuple[str, ...] = ()
    fmt: str = "generic"
    n_raw: int = 0

    @property
    def duration(self) -> float:
        """Time of the last sample, s."""
        return float(self.t[-1])

    @property
    def accel(self) -> FloatArray:
        """Acceleration on each sample interval, m/s^2 (length ``len(t) - 1``)."""
        return np.diff(self.v) / self.dt

    @property
    def distance(self) -> float:
        """Distance travelled over the trace, m (exact for the linear speed)."""
        return float(np.sum(0.5 * (self.v[1:] + self.v[:-1])) * self.dt)


def _resolve(source: str | Path) -> tuple[str, str, bytes]:
    """Return ``(name, path text, raw bytes)`` of a shipped name or a file path."""
    if isinstance(source, str):
        key = source.strip()
        key = _ALIASES.get(key.lower(), key.lower())
        if key in _SHIPPED:
            res = importlib.resources.files("mpc_acc.data").joinpath("drive_cycles", _SHIPPED[key])
            return key, str(res), res.read_bytes()
    if not isinstance(source, (str, Path)):
        raise InputError(f"trace source {source!r}: must be a shipped trace name or a path")
    path = Path(source)
    shipped = ", ".join([*_SHIPPED, *_ALIASES])
    if not path.exists():
        raise InputError(f"{path}: trace file not found (shipped traces: {shipped})")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a trace file (shipped traces: {shipped})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read trace file ({exc.strerror})") from exc
    return path.stem, str(path), data


def _decode(path: str, data: bytes) -> str:
    if b"\x00" in data:
        raise InputError(f"{path}: binary content (NUL bytes); expected a UTF-8 CSV text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{path}: not UTF-8 text (invalid byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); expected a UTF-8 CSV text file"
        ) from exc


def _detect(path: str, header: list[str]) -> tuple[str, int, int, float]:
    """Return ``(format, time column, speed column, speed scale to m/s)``."""
    cols = [h.strip().lstrip("\ufeff").lower() for h in header]
    idx = {c: i for i, c in reversed(list(enumerate(cols)))}
    if "cycsecs" in idx and "cycmps" in idx:
        return "fastsim", idx["cycsecs"], idx["cycmps"], 1.0
    if "cycle_sec" in idx and "speed_mph" in idx:
        return "cmap", idx["cycle_sec"], idx["speed_mph"], MPH
    if "time_s" in idx and "mps" in idx:
        return "tsdc", idx["time_s"], idx["mps"], 1.0
    t_col = next((idx[c] for c in _TIME_COLS if c in idx), None)
    found = ", ".join(repr(h.strip()) for h in header) or "none"
    if t_col is None:
        raise InputError(
            f"{path}: no time column (columns found: {found}; accepted: "
            f"{', '.join(_TIME_COLS)}, or cycSecs / cycle_sec)"
        )
    for name, scale in _SPEED_COLS:
        if name in idx:
            return "generic", t_col, idx[name], scale
    raise InputError(
        f"{path}: no speed column (columns found: {found}; accepted: {', '.join(n for n, _ in _SPEED_COLS)}, or cycMps)"
    )


def _parse(cell: str) -> float:
    try:
        out = float(cell)
    except ValueError:
        return math.nan
    return out if math.isfinite(out) else math.nan


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _rate_limit(v: FloatArray, dt: float, max_accel: float, max_decel: float) -> FloatArray:
    """Lower ``v`` minimally so that its finite differences lie in the bounds.

    A forward pass enforces ``v[k+1] - v[k] <= max_accel dt``, then a backward
    pass enforces ``v[k] - v[k+1] <= max_decel dt``.  Both only lower values,
    and the backward pass preserves the forward bound, so both hold at the
    end.  The bounds are tightened by 1e-9 (relative) to absorb rounding.
    """
    up = max_accel * dt * (1.0 - 1e-9)
    down = max_decel * dt * (1.0 - 1e-9)
    k = np.arange(v.size, dtype=float)
    fwd = np.minimum.accumulate(v - up * k) + up * k
    rev = (fwd + down * k)[::-1]
    out = np.minimum.accumulate(rev)[::-1] - down * k
    out = np.minimum(out, fwd)
    return np.maximum(out, 0.0)


def load_trace(
    source: str | Path,
    dt: float,
    *,
    max_accel: float = 4.0,
    max_decel: float = 9.0,
) -> Trace:
    """Load a leader speed trace, repair it and resample it uniformly.

    Parameters
    ----------
    source : str or Path
        A shipped trace name (see :func:`trace_names`; aliases ``wltc``,
        ``real_trip_tsdc``, ``real_trip``, ``cmap``) or the path of a CSV file.
        The format is detected from the header: fastsim cycles (``cycSecs``,
        ``cycMps``), TSDC (``time_s``, ``mps``), CMAP GPS logs
        (``cycle_sec``, ``speed_mph``), or generic columns: time among
        ``t, time, time_s, seconds, secs`` and speed among ``v, speed,
        speed_mps, mps`` (m/s), ``speed_kph, kph, speed_kmh, kmh`` (km/h),
        ``speed_mph, mph`` (mph).  Column names are case-insensitive; a UTF-8
        byte-order mark and CRLF line ends are accepted.
    dt : float
        Output sample interval, s, finite and ``> 0``.
    max_accel, max_decel : float, optional
        Bounds of the implied acceleration, m/s^2 (both positive): the
        resampled speed is rate-limited so that ``-max_decel <= diff(v)/dt
        <= max_accel``.

    Returns
    -------
    Trace
        Uniformly sampled trace starting at ``t = 0``; ``repairs`` lists what
        was done to the data.

    Raises
    ------
    InputError
        Missing, empty, binary or non-UTF-8 file; no usable time or speed
        column; fewer than 2 usable rows.
    ProblemError
        ``dt``, ``max_accel`` or ``max_decel`` out of range.

    Notes
    -----
    Repairs, in order: rows with an unreadable or blank time are dropped;
    rows with an unreadable or blank speed are dropped (the speed is then
    linearly interpolated); negative speeds are set to 0; duplicate and
    decreasing timestamps are dropped (the first occurrence is kept); time is
    shifted to start at 0; gaps longer than 2 s are bridged by linear
    interpolation; the trace is resampled to ``dt`` by linear interpolation;
    the implied acceleration is bounded.
    """
    src = str(source)
    dt_f = _num("trace.dt", dt, "finite > 0 s")
    if dt_f <= 0.0:
        raise ProblemError("trace.dt", dt, "finite > 0 s", source=src)
    a_max = _num("trace.max_accel", max_accel, "finite > 0 m/s^2")
    d_max = _num("trace.max_decel", max_decel, "finite > 0 m/s^2")
    if a_max <= 0.0:
        raise ProblemError("trace.max_accel", max_accel, "finite > 0 m/s^2", source=src)
    if d_max <= 0.0:
        raise ProblemError("trace.max_decel", max_decel, "finite > 0 m/s^2", source=src)

    name, path, data = _resolve(source)
    text = _decode(path, data)
    rows = [r for r in csv.reader(io.StringIO(text, newline="")) if any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{path}: empty file (expected a header row and at least 2 data rows)")
    fmt, t_col, v_col, scale = _detect(path, rows[0])
    body = rows[1:]
    n_raw = len(body)
    t_cells = [r[t_col] if t_col < len(r) else "" for r in body]
    v_cells = [r[v_col] if v_col < len(r) else "" for r in body]
    t_raw = np.array([_parse(c) for c in t_cells], dtype=float)
    v_raw = np.array([_parse(c) for c in v_cells], dtype=float) * scale
    header = rows[0]
    t_name, v_name = header[t_col].strip().lstrip("\ufeff"), header[v_col].strip()
    repairs: list[str] = []

    bad_t = np.isnan(t_raw)
    if bad_t.any():
        repairs.append(f"{_plural(int(bad_t.sum()), 'row')} with blank or invalid time dropped")
    bad_v = np.isnan(v_raw) & ~bad_t
    if bad_v.any():
        repairs.append(f"{_plural(int(bad_v.sum()), 'blank or invalid speed')} filled by linear interpolation")
    keep = ~(bad_t | np.isnan(v_raw))
    t_raw, v_raw = t_raw[keep], v_raw[keep]

    neg = v_raw < 0.0
    if neg.any():
        repairs.append(
            f"{_plural(int(neg.sum()), 'negative speed')} set to 0 (most negative {float(v_raw.min()):.3g} m/s)"
        )
        v_raw = np.where(neg, 0.0, v_raw)

    if t_raw.size:
        keep_idx: list[int] = [0]
        n_dup = n_back = 0
        last = t_raw[0]
        for i in range(1, t_raw.size):
            ti = t_raw[i]
            if ti > last:
                keep_idx.append(i)
                last = ti
            elif ti == last:
                n_dup += 1
            else:
                n_back += 1
        if n_dup:
            repairs.append(f"{_plural(n_dup, 'duplicate timestamp')} dropped")
        if n_back:
            repairs.append(f"{_plural(n_back, 'decreasing timestamp')} dropped")
        t_raw, v_raw = t_raw[keep_idx], v_raw[keep_idx]

    if t_raw.size < 2:
        raise InputError(
            f"{path}: {t_raw.size} usable rows in columns {t_name!r}, {v_name!r} "
            f"(allowed: at least 2 rows with a valid time and speed)"
        )
    if t_raw[0] != 0.0:
        repairs.append(f"time shifted by {-t_raw[0]:g} s to start at 0")
        t_raw = t_raw - t_raw[0]

    steps = np.diff(t_raw)
    gaps = steps > GAP_THRESHOLD
    if gaps.any():
        i_long = int(np.argmax(steps))
        repairs.append(
            f"{_plural(int(gaps.sum()), 'gap')} > {GAP_THRESHOLD:g} s bridged by linear "
            f"interpolation (longest {steps[i_long]:g} s at t={t_raw[i_long]:g} s)"
        )
    if steps.min() < 0.999 * steps.max() and not gaps.any():
        repairs.append(
            f"irregular sampling (intervals {steps.min():g} to {steps.max():g} s) resampled by linear interpolation"
        )

    duration = float(t_raw[-1])
    n = math.floor(duration / dt_f + 1e-9) + 1
    if n < 2:
        raise ProblemError("trace.dt", dt, f"<= the trace duration {duration:g} s", source=path)
    t = np.arange(n, dtype=float) * dt_f
    v = np.interp(t, t_raw, v_raw)
    v_lim = _rate_limit(v, dt_f, a_max, d_max)
    changed = np.abs(v_lim - v) > 1e-6  # ignore the 1e-9 rounding margin
    if changed.any():
        repairs.append(
            f"implied acceleration clipped to [-{d_max:g}, {a_max:g}] m/s^2 at "
            f"{_plural(int(changed.sum()), 'sample')} (largest speed change "
            f"{float(np.max(np.abs(v_lim - v))):.3g} m/s)"
        )
    t.setflags(write=False)
    v_lim.setflags(write=False)
    return Trace(
        name=name,
        t=t,
        v=v_lim,
        dt=dt_f,
        source_path=path,
        repairs=tuple(repairs),
        fmt=fmt,
        n_raw=n_raw,
    )


@dataclass(frozen=True)
class TraceLeader(Leader):
    """Leader driving a recorded speed trace.

    The speed is the piecewise-linear interpolation of the trace samples, the
    position its exact integral (the trapezoid rule is exact for a
    piecewise-linear speed) and the acceleration the slope on each sample
    interval (right-continuous: at a sample time, the slope of the interval
    that starts there).  After the end of the trace the leader keeps the
    last speed with zero acceleration.

    Parameters
    ----------
    trace : Trace
        The trace, e.g. from :func:`load_trace`.
    name : str, optional
        Label; the trace name by default.
    """

    trace: Trace
    name: str = field(default="", kw_only=True)
    _x: FloatArray = field(init=False, repr=False, compare=False)  # m, position at samples

    def __post_init__(self) -> None:
        if not isinstance(self.trace, Trace):
            raise ProblemError("leader.trace", self.trace, "a Trace from load_trace()")
        if not self.name:
            object.__setattr__(self, "name", self.trace.name)
        tr = self.trace
        x = np.concatenate([[0.0], np.cumsum(0.5 * (tr.v[1:] + tr.v[:-1]) * tr.dt)])
        x.setflags(write=False)
        object.__setattr__(self, "_x", x)

    @classmethod
    def from_source(
        cls, source: str | Path, dt: float, *, max_accel: float = 4.0, max_decel: float = 9.0
    ) -> TraceLeader:
        """Load a trace with :func:`load_trace` and wrap it."""
        return cls(load_trace(source, dt, max_accel=max_accel, max_decel=max_decel))

    def state(self, t: float) -> tuple[float, float, float]:
        """Return ``(x m, v m/s, a m/s^2)`` at time ``t`` s."""
        t = _check_t(t)
        tr = self.trace
        xs = self._x
        if t < 0.0:
            v0 = float(tr.v[0])
            return v0 * t, v0, 0.0
        k = math.floor(t / tr.dt + 1e-9)
        last = tr.v.size - 1
        if k >= last:
            v_end = float(tr.v[-1])
            return float(xs[-1]) + v_end * (t - tr.duration), v_end, 0.0
        tau = t - k * tr.dt
        slope = float(tr.v[k + 1] - tr.v[k]) / tr.dt
        v = max(0.0, float(tr.v[k]) + slope * tau)
        return float(xs[k]) + float(tr.v[k]) * tau + 0.5 * slope * tau * tau, v, slope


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
        _in_range("leader.speed", self.speed, 0.0, self.v_max, "m/s")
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
        t = _check_t(t)
        if t < 0.0:
            return self.speed * t, float(self.speed), 0.0
        k = bisect.bisect_right([kn[0] for kn in self._knots], t) - 1
        t0, x0, v0, a = self._knots[k]
        tau = t - t0
        return x0 + v0 * tau + 0.5 * a * tau * tau, max(v0 + a * tau, 0.0), a
