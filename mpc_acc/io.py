"""Input files read safely; output files written atomically (a temporary file beside the target, then a rename).

Reading (:func:`read_input`): only regular files, at most a given number of
bytes, so that a FIFO cannot hang a run and ``/dev/zero`` or a huge file cannot
exhaust memory.

Writing (:func:`atomic_write`): an interrupted run leaves either the previous
file or a complete new one.  The temporary file ``.NAME.XXXXXXXX.tmp`` is
removed when the write fails or is interrupted (SIGINT, and SIGTERM under the
command line, which turns it into an interruption); a SIGKILL cannot be caught
and leaves it behind, so temporaries of the same target older than
:data:`STALE_TEMP_AGE_S` are removed by the next write to that target.  A
replaced file keeps its mode; a new file gets ``0666 & ~umask``.  Every
failure to write is one :class:`~mpc_acc.errors.OutputError` line.
"""

from __future__ import annotations

import csv
import json
import math
import os
import stat
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from mpc_acc.errors import InputError, OutputError

__all__ = [
    "STALE_TEMP_AGE_S",
    "atomic_write",
    "check_output_path",
    "dumps_json",
    "read_input",
    "to_jsonable",
    "write_csv",
    "write_json",
]

STALE_TEMP_AGE_S = 3600.0
"""Age [s] beyond which a temporary file of our pattern beside a target is taken as left by a killed run.

A live write keeps its temporary's modification time current (it writes, then
renames within seconds), so an hour-old one belongs to no running write."""

_TEMP_NAME_KEEP = 200
"""Characters of the target's name kept in its temporary's name (NAME_MAX is 255; mkstemp adds 14)."""

_FILE_KINDS = (
    (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    for test, name in _FILE_KINDS:
        if test(mode):
            return name
    return "not a regular file"


def read_input(path: str | Path, max_bytes: int, what: str, hint: str = "") -> bytes:
    """The bytes of the regular file ``path``, refusing anything else in one line.

    Parameters
    ----------
    path : str or Path
        The file.
    max_bytes : int
        Largest size accepted [bytes].
    what : str
        What the file should be (``"a TOML problem file"``), for the messages.
    hint : str, optional
        Appended to the "not found" and "is a directory" messages.

    Returns
    -------
    bytes
        The file's content.

    Raises
    ------
    InputError
        A missing or unreadable path, a directory, a FIFO, a device or a
        socket (never opened, so a FIFO cannot block), or a file larger than
        ``max_bytes`` (never read beyond ``max_bytes + 1`` bytes).
    """
    p = Path(path)
    extra = f" ({hint})" if hint else ""
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(f"{p}: no such file, expected {what}{extra}") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{p}: is a directory, expected {what}{extra}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: is {_kind(st.st_mode)}, expected {what} (a regular file)")
    limit = f"the limit for {what} is {max_bytes:,} bytes"
    if st.st_size > max_bytes:
        raise InputError(f"{p}: {st.st_size:,} bytes, too large ({limit})")
    try:
        # O_NONBLOCK: should the path have become a FIFO since the stat, opening it does not wait.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise InputError(f"{p}: not a regular file, expected {what}")
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise InputError(f"{p}: more than {max_bytes:,} bytes, too large ({limit})")
    return data


def check_output_path(path: str | Path, option: str = "") -> Path:
    """``path`` as the :class:`Path` of a file that can be written, or a one-line :class:`OutputError`.

    Refused: an empty path, a path ending in a separator (a folder), an
    existing directory or other non-regular file (a device, a FIFO: a rename
    would replace it), and a path whose folder does not exist.

    Parameters
    ----------
    path : str or Path
        The output file.
    option : str, optional
        The option it came from (``"--csv"``), named in the message.
    """
    who = f"{option} " if option else ""
    text = os.fspath(path)
    if text == "":
        raise OutputError(f"{who}'': empty output path (allowed: a file name)")
    if text.endswith(os.sep) or (os.altsep is not None and text.endswith(os.altsep)):
        raise OutputError(f"{who}{text}: ends with '{os.sep}', a folder (allowed: a file name)")
    target = Path(text)
    folder = target.parent if str(target.parent) else Path(".")
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{who}{target}: cannot write: {exc.strerror}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{who}{target}: is a directory (allowed: a file name)")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{who}{target}: is {_kind(st.st_mode)}; it cannot be replaced (allowed: a regular file)")
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise OutputError(f"{who}{target}: folder {folder} {what}")
    return target


def _umask() -> int:
    """The process's umask (read from /proc where it can be, so as not to change it even briefly)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def _remove_stale_temps(folder: Path, prefix: str) -> None:
    """Remove this target's temporaries (``PREFIX XXXXXXXX.tmp``) older than :data:`STALE_TEMP_AGE_S`."""
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(".tmp") and len(name) == len(prefix) + 12):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and now - entry.stat(follow_symlinks=False).st_mtime \
                    > STALE_TEMP_AGE_S:
                os.unlink(entry.path)
        except OSError:
            pass  # another process removed it, or it is not ours to remove


def atomic_write(path: str | Path, writer: Callable[[IO[Any]], object], binary: bool = False) -> Path:
    """Call ``writer(handle)`` on a temporary file, then rename it onto ``path``.

    Parameters
    ----------
    path : str or Path
        The target, checked by :func:`check_output_path`.
    writer : callable
        Writes the content to the handle it is given.
    binary : bool, optional
        Open the temporary in binary mode (else UTF-8 text, no newline translation).

    Returns
    -------
    Path
        The target.

    Raises
    ------
    OutputError
        The path is refused, or the system refuses the write (permissions, a
        read-only or full file system, a file-size limit, a name too long):
        one line naming the file and the reason; the temporary is removed.
    """
    target = check_output_path(path)
    folder = target.parent if str(target.parent) else Path(".")
    prefix = f".{target.name[:_TEMP_NAME_KEEP]}."
    _remove_stale_temps(folder, prefix)
    try:
        old = os.stat(target)
        mode = stat.S_IMODE(old.st_mode)
    except OSError:
        mode = 0o666 & ~_umask()
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write: {exc.strerror}") from None
    try:
        fh: IO[Any]
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")) as fh:
            os.fchmod(fh.fileno(), mode)
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"{target}: cannot write: {exc.strerror or exc}") from None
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
