"""Output files written atomically: a temporary file beside the target, then a rename.

An interrupted run leaves either the previous file or a complete new one.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from mpc_acc.errors import InputError

__all__ = ["atomic_write", "dumps_json", "to_jsonable", "write_csv", "write_json"]


def atomic_write(path: str | Path, writer: Callable[[IO[Any]], object], binary: bool = False) -> Path:
    """Call ``writer(handle)`` on a temporary file, then rename it onto ``path``."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{target}: folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        fh: IO[Any]
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")) as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return target


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars and arrays to plain Python; non-finite floats become ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def dumps_json(obj: Any) -> str:
    """JSON text of ``obj``; never writes ``NaN`` or ``Infinity``."""
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically."""
    text = dumps_json(obj) + "\n"
    def writer(fh: IO[Any]) -> None:
        fh.write(text)

    return atomic_write(path, writer)


def write_csv(path: str | Path, columns: Mapping[str, Any]) -> Path:
    """Write equal-length columns to a CSV file atomically (``%.10g``)."""
    names = list(columns)
    data = [np.asarray(columns[n], dtype=float) for n in names]

    def writer(fh: IO[Any]) -> None:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*data, strict=True):
            w.writerow([f"{x:.10g}" for x in row])

    return atomic_write(path, writer)
