"""One exception hierarchy for mpc-acc.

Every error the library raises on purpose derives from :class:`MpcAccError`.
User-input errors also derive from :class:`ValueError`, solver and runtime
failures from :class:`RuntimeError`, so callers may catch either the project's
own class or the built-in one.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "InputError",
    "MpcAccError",
    "OptionError",
    "OutputError",
    "ParameterError",
    "ProblemError",
    "RunError",
    "SolverError",
    "shorten",
]

_VALUE_CHARS = 60
"""Longest shown form of a refused value: a megabyte-long string stays a one-line message."""


def shorten(text: str) -> str:
    """``text`` cut to a length fit for a one-line message (the length is then said)."""
    return text if len(text) <= _VALUE_CHARS else f"{text[:_VALUE_CHARS]}... ({len(text)} characters)"


def _shown(value: Any) -> str:
    return shorten(repr(value))


class MpcAccError(Exception):
    """Base class of every error raised on purpose by mpc-acc."""


class InputError(MpcAccError, ValueError):
    """Bad user input: a file that cannot be read, a malformed option."""


class OutputError(InputError):
    """An output file that cannot be written: a bad path, or the system refused the write."""


class ProblemError(InputError):
    """A field of a problem or scenario is missing or out of its range.

    Parameters
    ----------
    field : str
        Dotted name of the field, e.g. ``"leader.gap"``.
    value : Any
        The value that arrived (``None`` when the field is missing).
    allowed : str
        Human-readable description of what is allowed, e.g. ``"> 0 m"``.
    source : str, optional
        The file (or ``"--set"``) the value came from.
    reason : str, optional
        Replaces the default "must be" wording when given.
    """

    def __init__(
        self,
        field: str,
        value: Any,
        allowed: str,
        source: str | None = None,
        reason: str | None = None,
    ) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.source = source
        self.reason = reason
        where = f"{source}: " if source else ""
        if reason is not None:
            msg = f"{where}{field} = {_shown(value)}: {reason} (allowed: {allowed})"
        elif value is None:
            msg = f"{where}missing field {field} (allowed: {allowed})"
        else:
            msg = f"{where}{field} = {_shown(value)} is out of range (allowed: {allowed})"
        super().__init__(msg)


class ParameterError(InputError):
    """A model or controller parameter is out of its range."""


class SolverError(MpcAccError, RuntimeError):
    """A numerical solver failed in a way the caller must handle."""


class RunError(MpcAccError, RuntimeError):
    """A closed-loop run that cannot go on: a vehicle's state became non-finite."""


class OptionError(ProblemError, ParameterError):
    """A controller option is unknown, of the wrong type or out of its range.

    Both a :class:`ProblemError` (it names the field ``controller.options.NAME``,
    the value and the allowed range, and a file when it came from one) and a
    :class:`ParameterError`.
    """
