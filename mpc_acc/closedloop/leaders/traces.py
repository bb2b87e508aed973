"""Recorded leader speed traces: loading with repairs, uniform resampling, and the leader that drives one.

Traces are loaded with :func:`load_trace` (shipped names are listed by
:func:`~mpc_acc.closedloop.leaders.trace_files.trace_names`) and driven by
:class:`TraceLeader`.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpc_acc.closedloop.leaders.base import FloatArray, Leader, check_number, check_time
from mpc_acc.closedloop.leaders.trace_files import (
    TRACE_MAX_DURATION_S,
    TRACE_MAX_ROWS,
    TRACE_MAX_SAMPLES,
    decode_text,
    detect_columns,
    parse_cell,
    read_source,
)
from mpc_acc.constants import MAX_SPEED
from mpc_acc.errors import InputError, ProblemError

__all__ = ["GAP_THRESHOLD", "Trace", "TraceLeader", "load_trace", "rate_limit"]

GAP_THRESHOLD = 2.0  # s, raw sample intervals longer than this are reported as gaps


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


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def rate_limit(v: FloatArray, dt: float, max_accel: float, max_decel: float) -> FloatArray:
    """Lower ``v`` minimally so that its finite differences lie in the bounds.

    A forward pass enforces ``v[k+1] - v[k] <= max_accel dt``, then a backward
    pass enforces ``v[k] - v[k+1] <= max_decel dt``.  Both only lower values,
    and the backward pass preserves the forward bound, so both hold at the
    end.  The bounds are tightened by 1e-9 (relative) to absorb rounding.

    Parameters
    ----------
    v : ndarray
        Speeds [m/s] sampled every ``dt`` [s].
    dt : float
        Sample interval [s].
    max_accel, max_decel : float
        Bounds of ``diff(v) / dt`` [m/s^2], both positive.

    Returns
    -------
    ndarray
        The limited speeds, ``>= 0`` and ``<= v``.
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
        A shipped trace name (see
        :func:`~mpc_acc.closedloop.leaders.trace_files.trace_names`; aliases ``wltc``,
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
    dt_f = check_number("trace.dt", dt, "finite > 0 s")
    if dt_f <= 0.0:
        raise ProblemError("trace.dt", dt, "finite > 0 s", source=src)
    a_max = check_number("trace.max_accel", max_accel, "finite > 0 m/s^2")
    d_max = check_number("trace.max_decel", max_decel, "finite > 0 m/s^2")
    if a_max <= 0.0:
        raise ProblemError("trace.max_accel", max_accel, "finite > 0 m/s^2", source=src)
    if d_max <= 0.0:
        raise ProblemError("trace.max_decel", max_decel, "finite > 0 m/s^2", source=src)

    name, path, data = read_source(source)
    text = decode_text(path, data)
    lines = text.count("\n") + text.count("\r")  # an upper bound of the records, counted before parsing
    if lines > TRACE_MAX_ROWS + 1:
        raise InputError(f"{path}: about {lines:,} lines, too many (allowed: at most {TRACE_MAX_ROWS:,} data rows)")
    try:
        rows = [r for r in csv.reader(io.StringIO(text, newline="")) if any(c.strip() for c in r)]
    except csv.Error as exc:  # a cell beyond the csv module's field limit, a stray quote
        raise InputError(f"{path}: not a CSV file: {exc}") from None
    if not rows:
        raise InputError(f"{path}: empty file (expected a header row and at least 2 data rows)")
    fmt, t_col, v_col, scale = detect_columns(path, rows[0])
    body = rows[1:]
    n_raw = len(body)
    t_cells = [r[t_col] if t_col < len(r) else "" for r in body]
    v_cells = [r[v_col] if v_col < len(r) else "" for r in body]
    t_raw = np.array([parse_cell(c) for c in t_cells], dtype=float)
    v_raw = np.array([parse_cell(c) for c in v_cells], dtype=float) * scale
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

    fast = v_raw > MAX_SPEED
    if fast.any():
        i = int(np.argmax(fast))
        raise InputError(
            f"{path}: speed {v_name} = {v_raw[i] / scale:g} at {t_name} = {t_raw[i]:g} is {v_raw[i]:g} m/s "
            f"(allowed: at most {MAX_SPEED:g} m/s, the fastest vehicle)"
        )
    if t_raw.size < 2:
        raise InputError(
            f"{path}: {t_raw.size} usable rows in columns {t_name!r}, {v_name!r} "
            f"(allowed: at least 2 rows with a valid time and speed)"
        )
    span = float(t_raw[-1]) - float(t_raw[0])  # Python floats: an infinite span without an overflow warning
    if not span <= TRACE_MAX_DURATION_S:  # also an infinite span (times near +-1e308)
        raise InputError(
            f"{path}: time {t_name} spans {span:g} s from {t_raw[0]:g} to {t_raw[-1]:g} s "
            f"(allowed: at most {TRACE_MAX_DURATION_S:g} s)"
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
    if n > TRACE_MAX_SAMPLES:
        raise ProblemError("trace.dt", dt, f">= {duration / (TRACE_MAX_SAMPLES - 1):g} s for this {duration:g} s trace",
                           source=path, reason=f"{n:,} samples, more than {TRACE_MAX_SAMPLES:,}")
    t = np.arange(n, dtype=float) * dt_f
    v = np.interp(t, t_raw, v_raw)
    v_lim = rate_limit(v, dt_f, a_max, d_max)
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
        t = check_time(t)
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
