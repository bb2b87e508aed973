"""Readers of real car-following data: OpenACC platoon files and generic leader-follower pair CSVs.

::

    run = load_run("openacc_vicolungo")            # a shipped extract, or a path
    pair = follower_pair(run, 3)                    # vehicle 3 behind vehicle 2, gap IVS2

**OpenACC** (JRC; Makridis et al. 2021, CC BY 4.0): five metadata lines
(``Date``, ``Vehicle_order``, ``Number_of_vehicles``, ``ACC``,
``Distance_setting``; trailing empty cells allowed), then a header and one row
every 0.1 s. Columns are read by name (``Time``, ``Speedk``, ``IVSk``,
``Driverk``), never by position, because every campaign orders them
differently. **Pair CSV**: a header with a time column, the leader's and the
follower's speeds and the gap (accepted names below; a unit suffix ``_mps``,
``_kph``/``_kmh`` or ``_mph`` on a speed column, m/s without one); it is a
two-vehicle run, follower 2.

Repairs, all reported in :attr:`Run.repairs` / :attr:`PairRecord.repairs`: a
non-zero time origin is shifted to 0; rows without a readable time are dropped;
sampling that is not uniform to 1 % is resampled linearly to the median
interval; in the columns a pair uses, empty or unreadable cells at the ends cut
those rows, inner ones are interpolated linearly (at most
:data:`MAX_EMPTY_SHARE` of a column and no run longer than :data:`MAX_EMPTY_S`).
Refused, one line each (:class:`~mpc_acc.errors.ProblemError` or
:class:`~mpc_acc.errors.InputError`): a file of neither layout, time that does
not increase, a column beyond those bounds (e.g. all NaN), a gap that is not
positive, a follower index out of range.
"""

from __future__ import annotations

import csv
import importlib.resources
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpc_acc.calibration.records import FloatArray, PairRecord, Run
from mpc_acc.calibration.smoothing import WINDOW_S, savgol, window_samples
from mpc_acc.closedloop.leaders.trace_files import KPH, MPH, decode_text, parse_cell
from mpc_acc.errors import InputError, ProblemError

__all__ = [
    "MAX_EMPTY_S",
    "MAX_EMPTY_SHARE",
    "SHIPPED_RUNS",
    "follower_pair",
    "load_run",
    "run_names",
]

MAX_EMPTY_SHARE = 0.05
"""Largest share of empty or unreadable cells a used column may have (OpenACC: at most 0.25 %)."""

MAX_EMPTY_S = 2.0  # [s]
"""Longest run of empty cells bridged by linear interpolation (a braking onset is shorter than that)."""

JUMP_M = 0.5  # [m]
"""A gap change in one sample this much beyond the speeds' (5 m/s at 10 Hz) is reported as a glitch."""

UNIFORM_TOL = 0.01
"""Sample intervals within 1 % of the median count as uniform."""

SHIPPED_RUNS: dict[str, str] = {
    # name -> file in mpc_acc/data/openacc/ (extracts: see its README.md)
    "openacc_vicolungo": "vicolungo_280219_part3.csv",
    "openacc_zalazone_part4": "zalazone_dynamic_part4.csv",
    "openacc_casale": "casale_part3.csv",
}

_TIME_NAMES = ("time", "t", "time_s", "seconds", "secs")
_UNITS = {"": 1.0, "_mps": 1.0, "_ms": 1.0, "_kph": KPH, "_kmh": KPH, "_mph": MPH}
_LEADER_NAMES = ("v_l", "vl", "v_leader", "leader_speed", "speed_leader", "leader_v")
_FOLLOWER_NAMES = ("v_f", "vf", "v_follower", "follower_speed", "speed_follower", "follower_v", "v", "speed")
_GAP_NAMES = ("gap", "gap_m", "spacing", "spacing_m", "ivs", "ivs_m", "headway_m")
_SPEED_RE = re.compile(r"^speed(\d+)$", re.IGNORECASE)


def run_names() -> list[str]:
    """Names of the shipped runs (OpenACC extracts), accepted by :func:`load_run`."""
    return list(SHIPPED_RUNS)


@dataclass(frozen=True)
class _Table:
    """A CSV read as text: header cells, body rows, the file line of the first body row."""

    path: str
    meta: dict[str, list[str]]
    header: list[str]
    rows: list[list[str]]
    first_line: int

    def index(self) -> dict[str, int]:
        return {h.strip().lstrip("\ufeff").lower(): i for i, h in reversed(list(enumerate(self.header)))}

    def column(self, i: int) -> FloatArray:
        return np.array([parse_cell(r[i]) if i < len(r) else math.nan for r in self.rows], dtype=float)

    def cells(self, i: int) -> list[str]:
        return [r[i].strip() if i < len(r) else "" for r in self.rows]


def _read_table(source: str | Path) -> tuple[str, _Table]:
    """The file's name and its table; shipped names are looked up first."""
    if isinstance(source, str) and source.strip().lower() in SHIPPED_RUNS:
        key = source.strip().lower()
        res = importlib.resources.files("mpc_acc.data").joinpath("openacc", SHIPPED_RUNS[key])
        name, path, data = key, str(res), res.read_bytes()
    else:
        p = Path(source)
        if not p.exists():
            raise InputError(f"{p}: data file not found (shipped runs: {', '.join(SHIPPED_RUNS)})")
        if p.is_dir():
            raise InputError(f"{p}: is a directory, not a data file")
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{p}: cannot read ({exc.strerror})") from exc
        name, path = p.stem, str(p)
    text = decode_text(path, data)
    rows = list(csv.reader(io.StringIO(text, newline="")))
    meta: dict[str, list[str]] = {}
    k = 0
    # OpenACC: metadata lines (a key, then values) until the header that starts with "Time".
    while k < len(rows) and k < 10 and rows[k] and rows[k][0].strip().lower() not in _TIME_NAMES:
        meta[rows[k][0].strip()] = [c.strip() for c in rows[k][1:] if c.strip()]
        k += 1
    if k >= len(rows) or k >= 10:
        meta, k = {}, 0
    while k < len(rows) and not any(c.strip() for c in rows[k]):
        k += 1
    if k >= len(rows):
        raise InputError(f"{path}: empty file (expected an OpenACC file or a leader-follower pair CSV)")
    body = [r for r in rows[k + 1:] if any(c.strip() for c in r)]
    return name, _Table(path, meta, rows[k], body, k + 2)


def _time(tab: _Table, col: int, repairs: list[str]) -> tuple[FloatArray, float, np.ndarray, bool]:
    """Time from 0 [s], the interval, the rows kept and whether the sampling needs resampling."""
    t = tab.column(col)
    name = tab.header[col].strip()
    keep = np.isfinite(t)
    if (~keep).any():
        repairs.append(f"{int((~keep).sum())} rows without a readable {name} dropped")
    lines = np.flatnonzero(keep) + tab.first_line
    t = t[keep]
    if t.size < 3:
        raise ProblemError(f"column {name}", f"{t.size} rows", "at least 3 rows with a time", source=tab.path,
                           reason="too short")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise ProblemError(f"column {name}", f"{t[i + 1]:g} at line {lines[i + 1]} after {t[i]:g}",
                           "strictly increasing times", source=tab.path, reason="time does not increase")
    if t[0] != 0.0:
        repairs.append(f"time origin {t[0]:.10g} s shifted to 0")
        t = t - t[0]
    dt = float(np.median(steps))
    dt = round(dt, 6) if abs(dt - round(dt, 6)) < 1e-9 * max(dt, 1.0) + 1e-12 else dt  # 0.1, not 0.1000000000000009
    irregular = bool(np.max(np.abs(steps - dt)) > UNIFORM_TOL * dt)
    if irregular:
        repairs.append(f"irregular sampling ({steps.min():.3g} to {steps.max():.3g} s) resampled to {dt:.3g} s")
    return t, dt, keep, irregular


def _uniform(t: FloatArray, dt: float, irregular: bool) -> FloatArray:
    if not irregular:  # jitter below 1 %: the samples are k dt
        return np.arange(t.size, dtype=float) * dt
    return np.arange(math.floor(t[-1] / dt + 1e-9) + 1, dtype=float) * dt


def _as_run(name: str, tab: _Table, fmt: str, cols: dict[int, tuple[str, int, float]],
            drivers: tuple[str, ...], vehicles: tuple[str, ...], repairs: list[str], time_col: int) -> Run:
    """Build a :class:`Run`; ``cols`` maps ``(kind, index)`` -> the table column and unit scale."""
    t_raw, dt, keep, irregular = _time(tab, time_col, repairs)
    t = _uniform(t_raw, dt, irregular)
    speeds: dict[int, FloatArray] = {}
    spacings: dict[int, FloatArray] = {}
    labels: dict[str, str] = {}
    for c, (kind, k, scale) in cols.items():
        y = tab.column(c)[keep] * scale
        if irregular:
            ok = np.isfinite(y)
            y = np.interp(t, t_raw[ok], y[ok]) if ok.sum() >= 2 else np.full(t.size, math.nan)
        (speeds if kind == "speed" else spacings)[k] = y
        labels[f"{kind}{k}"] = tab.header[c].strip()
    n = max(speeds) if speeds else 0
    nan = np.full(t.size, math.nan)
    return Run(
        name=name, source=tab.path, fmt=fmt, t=t, dt=dt,
        speeds=tuple(speeds.get(k, nan) for k in range(1, n + 1)),
        spacings=tuple(spacings.get(k, nan) for k in range(1, n)),
        drivers=drivers, vehicles=vehicles, repairs=tuple(repairs),
        columns=tuple(labels.get(f"speed{k}", "") for k in range(1, n + 1))
        + tuple(labels.get(f"spacing{k}", "") for k in range(1, n)),
    )


def _openacc(name: str, tab: _Table) -> Run:
    idx = tab.index()
    cols: dict[int, tuple[str, int, float]] = {}
    for i, h in enumerate(tab.header):
        m = _SPEED_RE.match(h.strip())
        if m:
            cols[i] = ("speed", int(m.group(1)), 1.0)
        elif h.strip().lower().startswith("ivs") and h.strip()[3:].isdigit():
            cols[i] = ("spacing", int(h.strip()[3:]), 1.0)
    if not any(kind == "speed" for kind, _, _ in cols.values()):
        raise InputError(f"{tab.path}: OpenACC metadata but no Speed1, Speed2, ... columns in the header")
    n = max(k for kind, k, _ in cols.values() if kind == "speed")
    drivers = []
    for k in range(1, n + 1):
        c = idx.get(f"driver{k}")
        if c is None:
            drivers.append("ACC" if tab.meta.get("ACC", [""])[:1] == ["1"] else "unknown")
            continue
        vals = [x for x in tab.cells(c) if x]
        drivers.append(max(set(vals), key=vals.count) if vals else "unknown")
    order = tab.meta.get("Vehicle_order", [])
    vehicles = tuple(order[k] if k < len(order) else f"vehicle {k + 1}" for k in range(n))
    return _as_run(name, tab, "openacc", cols, tuple(drivers), vehicles, [], idx["time"])


def _find(idx: dict[str, int], names: tuple[str, ...]) -> tuple[int, float] | None:
    for base in names:
        for suffix, scale in _UNITS.items():
            if base + suffix in idx:
                return idx[base + suffix], scale
    return None


def _pair(name: str, tab: _Table) -> Run:
    idx = tab.index()
    found = ", ".join(repr(h.strip()) for h in tab.header) or "none"
    t_col = next((idx[c] for c in _TIME_NAMES if c in idx), None)
    leader, follower, gap = _find(idx, _LEADER_NAMES), _find(idx, _FOLLOWER_NAMES), _find(idx, _GAP_NAMES)
    if t_col is None or leader is None or follower is None or gap is None:
        raise InputError(
            f"{tab.path}: neither an OpenACC file (5 metadata lines, then Time, Speed1, ..., IVS1, ...) nor a "
            f"leader-follower pair CSV (columns: a time among {', '.join(_TIME_NAMES)}; leader speed among "
            f"{', '.join(_LEADER_NAMES)}; follower speed among {', '.join(_FOLLOWER_NAMES)}; gap among "
            f"{', '.join(_GAP_NAMES)}; speeds in m/s or with _kph/_mph); columns found: {found}")
    cols = {leader[0]: ("speed", 1, leader[1]), follower[0]: ("speed", 2, follower[1]), gap[0]: ("spacing", 1, 1.0)}
    c = idx.get("driver")
    drv = "unknown"
    if c is not None:
        vals = [x for x in tab.cells(c) if x]
        drv = max(set(vals), key=vals.count) if vals else "unknown"
    return _as_run(name, tab, "pair", cols, ("unknown", drv), ("leader", "follower"), [], t_col)


def load_run(source: str | Path) -> Run:
    """Read an OpenACC file or a leader-follower pair CSV.

    Parameters
    ----------
    source : str or Path
        A shipped run (:func:`run_names`) or the path of a CSV file.

    Returns
    -------
    Run
        Time from 0, every vehicle's speed and every spacing, with the repairs made.

    Raises
    ------
    InputError
        Missing or unreadable file; neither layout.
    ProblemError
        Time that does not increase; fewer than 3 rows.
    """
    name, tab = _read_table(source)
    if (tab.meta and "Vehicle_order" in tab.meta) or any(_SPEED_RE.match(h.strip()) for h in tab.header):
        return _openacc(name, tab)
    return _pair(name, tab)


def _repair(path: str, label: str, y: FloatArray, dt: float, notes: list[str]) -> tuple[FloatArray, int, int]:
    """Inner empty cells interpolated; returns the column and its first and last valid rows."""
    ok = np.isfinite(y)
    n_bad = int((~ok).sum())
    allowed = f"at most {MAX_EMPTY_SHARE:.0%} empty or unreadable cells, no run longer than {MAX_EMPTY_S:g} s"
    if ok.sum() < 3 or n_bad > MAX_EMPTY_SHARE * y.size:
        raise ProblemError(f"column {label}", f"{n_bad} of {y.size} cells empty or not a number", allowed,
                           source=path, reason="too many empty cells")
    if not n_bad:
        return y, 0, y.size - 1
    first, last = int(np.argmax(ok)), int(y.size - 1 - np.argmax(ok[::-1]))
    inner = ~ok[first:last + 1]
    if inner.any():
        edges = np.diff(np.concatenate([[0], inner.astype(np.int8), [0]]))
        longest = int(np.max(np.flatnonzero(edges < 0) - np.flatnonzero(edges > 0)))
        if longest * dt > MAX_EMPTY_S + 1e-9:
            raise ProblemError(f"column {label}", f"{longest} empty cells in a row ({longest * dt:g} s)", allowed,
                               source=path, reason="too long a run of empty cells")
        k = np.arange(y.size)
        y = y.copy()
        y[~ok] = np.interp(k[~ok], k[ok], y[ok])
        notes.append(f"{label}: {int(inner.sum())} empty cells interpolated (longest run {longest * dt:g} s)")
    return y, first, last


def follower_pair(run: Run, k: int, window_s: float = WINDOW_S) -> PairRecord:
    """Follower ``k`` of ``run``: vehicle ``k`` behind vehicle ``k - 1``, gap ``IVS(k-1)``.

    Parameters
    ----------
    run : Run
        From :func:`load_run`.
    k : int
        Vehicle index of the follower, ``2 <= k <= run.n_vehicles``.
    window_s : float, optional
        Savitzky-Golay window of the speed derivatives [s]
        (:data:`~mpc_acc.calibration.smoothing.WINDOW_S`).

    Returns
    -------
    PairRecord
        The kinematically consistent pair (see :class:`PairRecord`).

    Raises
    ------
    ProblemError
        ``k`` out of range; a column too empty; a gap that is not positive.
    """
    n = run.n_vehicles
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 2 <= k <= n:
        raise ProblemError("--follower", k, f"an integer in [2, {n}] (the vehicles behind the leader in this file)",
                           source=run.source)
    k = int(k)
    window_samples(window_s, run.dt)
    labels = run.columns
    names = (labels[k - 2] or f"Speed{k - 1}", labels[k - 1] or f"Speed{k}", labels[n + k - 2] or f"IVS{k - 1}")
    notes: list[str] = list(run.repairs)
    cols = []
    lo, hi = 0, run.t.size - 1
    for label, y in zip(names, (run.speeds[k - 2], run.speeds[k - 1], run.spacings[k - 2]), strict=True):
        y, first, last = _repair(run.source, label, y, run.dt, notes)
        cols.append(y)
        lo, hi = max(lo, first), min(hi, last)
    if lo > 0 or hi < run.t.size - 1:
        notes.append(f"{lo} rows at the start and {run.t.size - 1 - hi} at the end cut (empty cells there)")
    v_l_raw, v, gap = (c[lo:hi + 1] for c in cols)
    t = run.t[lo:hi + 1] - run.t[lo]
    if t.size < window_samples(window_s, run.dt) + 2:
        raise ProblemError("rows", t.size, f">= {window_samples(window_s, run.dt) + 2} usable rows", source=run.source,
                           reason="too short for the smoother")
    for label, y in ((names[0], v_l_raw), (names[1], v)):
        if (y < 0.0).any():
            notes.append(f"{label}: {int((y < 0).sum())} negative speeds set to 0 (least {y.min():.3g} m/s)")
    v_l_raw, v = np.maximum(v_l_raw, 0.0), np.maximum(v, 0.0)
    if (gap <= 0.0).any():
        i = int(np.argmin(gap))
        raise ProblemError(f"column {names[2]}", float(gap[i]), "> 0 m (a bumper-to-bumper gap)", source=run.source,
                           reason=f"not positive at t = {t[i]:g} s")
    dt = run.dt
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    x_l = x + gap
    v_l = np.maximum(savgol(x_l, dt, window_s, deriv=1), 0.0)
    drv = run.drivers[k - 1] if k - 1 < len(run.drivers) else "unknown"
    d = v_l - v_l_raw
    notes.append(f"leader speed from the spacing: mean {np.mean(d):+.3f} m/s, rms {np.sqrt(np.mean(d * d)):.3f} m/s "
                 "from the recorded one")
    jumps = np.flatnonzero(np.abs(np.diff(gap) - dt * 0.5 * ((v_l_raw - v)[1:] + (v_l_raw - v)[:-1])) > JUMP_M)
    if jumps.size:
        notes.append(f"{names[2]}: {jumps.size} steps where the gap moves more than {JUMP_M:g} m beyond the recorded "
                     f"speeds (t = {t[jumps[0]]:.1f} to {t[jumps[-1] + 1]:.1f} s): GNSS glitches, kept")
    return PairRecord(
        name=f"{run.name}:{k}", source=run.source, follower=k, t=t, gap=gap, v=v,
        a=savgol(v, dt, window_s, deriv=1), v_smooth=savgol(v, dt, window_s), x=x, x_l=x_l, v_l=v_l,
        a_l=savgol(x_l, dt, window_s, deriv=2), v_l_raw=v_l_raw, driver=drv, window_s=float(window_s),
        repairs=tuple(notes),
    )
