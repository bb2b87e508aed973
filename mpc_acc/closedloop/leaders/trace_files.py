"""Trace files: the shipped drive cycles, CSV decoding, and column and unit detection.

The shipped cycles are package data of :mod:`mpc_acc.data` (``drive_cycles/``),
read through :mod:`importlib.resources` so that they are found from a wheel as
well as from a checkout.
"""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path

from mpc_acc.errors import InputError
from mpc_acc.io import read_input

__all__ = [
    "KPH",
    "MPH",
    "SHIPPED_TRACES",
    "TRACE_ALIASES",
    "TRACE_MAX_BYTES",
    "TRACE_MAX_DURATION_S",
    "TRACE_MAX_ROWS",
    "TRACE_MAX_SAMPLES",
    "decode_text",
    "detect_columns",
    "parse_cell",
    "read_source",
    "trace_names",
]

MPH = 0.44704  # m/s per mph
KPH = 1.0 / 3.6  # m/s per km/h

# What a trace may ask for, checked before anything proportional to it is allocated (a 17-byte
# trace ending at t = 1e7 s once asked for 1e8 samples, 6.3 GB).
TRACE_MAX_BYTES = 32 * 1024 * 1024
"""Largest trace file [bytes]: 35 times the largest shipped trace (a 10 h GPS log, 0.9 MB) and enough
for a day at 10 Hz; parsing it stays within a few hundred MB."""
TRACE_MAX_ROWS = 1_000_000
"""Most data rows in a trace file (a day at 10 Hz is 864,000; the shipped 10 h log has 16,255)."""
TRACE_MAX_DURATION_S = 86_400.0
"""Longest time span of a trace [s]: a day (the longest shipped trace spans 10.1 h)."""
TRACE_MAX_SAMPLES = 4_000_000
"""Most samples of a resampled trace (32 MB an array): the 10 h log at dt = 0.01 s is 3.6 million."""

SHIPPED_TRACES: dict[str, str] = {
    # name -> file in mpc_acc/data/drive_cycles/
    "udds": "udds.csv",
    "hwfet": "hwfet.csv",
    "us06": "us06.csv",
    "wltc_3b": "wltc_3b.csv",
    "tsdc_trip_42648": "tsdc_trip_42648.csv",
    "cmap_4115766_1_2007-03-28": "cmap_4115766_1_2007-03-28.csv",
    # the leaders of three OpenACC ZalaZONE platoon runs (JRC, CC BY 4.0: see OPENACC_NOTICE)
    "zalazone_part1": "zalazone_dynamic_part1_leader.csv",
    "zalazone_part2": "zalazone_dynamic_part2_leader.csv",
    "zalazone_part4": "zalazone_dynamic_part4_leader.csv",
}
TRACE_ALIASES: dict[str, str] = {
    # alias -> shipped name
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


def trace_names() -> list[str]:
    """Return the names of the shipped traces (without aliases).

    Returns
    -------
    list of str
        Names accepted by :func:`load_trace`; the aliases ``wltc``,
        ``real_trip_tsdc``, ``real_trip`` and ``cmap`` are also accepted.
    """
    return list(SHIPPED_TRACES)


def read_source(source: str | Path) -> tuple[str, str, bytes]:
    """Read a shipped trace by name (or alias) or a trace file by path.

    Parameters
    ----------
    source : str or Path
        A shipped name (case-insensitive) or the path of a CSV file.

    Returns
    -------
    tuple
        ``(name, path text, raw bytes)``; the name is the shipped name or the
        file stem.

    Raises
    ------
    InputError
        A missing, unreadable or directory path, or a source of the wrong type.
    """
    if isinstance(source, str):
        key = source.strip()
        key = TRACE_ALIASES.get(key.lower(), key.lower())
        if key in SHIPPED_TRACES:
            res = importlib.resources.files("mpc_acc.data").joinpath("drive_cycles", SHIPPED_TRACES[key])
            return key, str(res), res.read_bytes()
    if not isinstance(source, (str, Path)):
        raise InputError(f"trace source {source!r}: must be a shipped trace name or a path")
    path = Path(source)
    shipped = ", ".join([*SHIPPED_TRACES, *TRACE_ALIASES])
    if not path.exists():
        raise InputError(f"{path}: trace file not found (shipped traces: {shipped})")
    data = read_input(path, TRACE_MAX_BYTES, "a trace CSV file", hint=f"shipped traces: {shipped}")
    return path.stem, str(path), data


def decode_text(path: str, data: bytes) -> str:
    """Decode a trace file's bytes as UTF-8 (a byte-order mark is dropped); ``path`` names it in errors."""
    if b"\x00" in data:
        raise InputError(f"{path}: binary content (NUL bytes); expected a UTF-8 CSV text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{path}: not UTF-8 text (invalid byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); expected a UTF-8 CSV text file"
        ) from exc


def detect_columns(path: str, header: list[str]) -> tuple[str, int, int, float]:
    """Find the format and the time and speed columns from a CSV header row.

    Parameters
    ----------
    path : str
        The file, named in errors.
    header : list of str
        The header cells (case and surrounding blanks do not matter).

    Returns
    -------
    tuple
        ``(format, time column, speed column, speed scale to m/s)``.

    Raises
    ------
    InputError
        No time or no speed column; the message lists the columns found and
        the accepted names.
    """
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


def parse_cell(cell: str) -> float:
    """A CSV cell as a float, ``nan`` when it is blank, unreadable or not finite (a repair drops it)."""
    try:
        out = float(cell)
    except ValueError:
        return math.nan
    return out if math.isfinite(out) else math.nan
