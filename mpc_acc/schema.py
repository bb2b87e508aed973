"""Field specifications and validation for TOML problem and scenario files.

A schema maps ``section -> field -> Field``. Loading a file checks every
section and field against it: unknown keys, wrong types, non-finite numbers
and values outside their range all raise :class:`~mpc_acc.errors.ProblemError`
naming the file, the field, the value and the allowed range.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mpc_acc.errors import InputError, ProblemError, shorten
from mpc_acc.io import read_input

__all__ = ["TOML_MAX_BYTES", "Field", "Schema", "apply_overrides", "parse_override", "read_toml", "validate"]

TOML_MAX_BYTES = 1_000_000
"""Largest problem or scenario file read [bytes]: a problem is a few dozen lines (the shipped ones are
under 1 kB), so a megabyte is a thousand times any real one and still reads in milliseconds."""

_MISSING: Any = object()


@dataclass(frozen=True)
class Field:
    """One field of a problem file.

    Attributes
    ----------
    kind : {"float", "int", "str", "bool", "table"}
        The TOML type expected (an integer is accepted for a float); a
        ``"table"`` is a sub-table of free keys that its consumer validates
        (``[controller.options]``), set from the command line as
        ``--set section.field.key=value``.
    lo, hi : float
        Range of a number; ``lo_open`` / ``hi_open`` make the ends exclusive.
    unit : str
        Unit, shown in error messages.
    default : Any
        Value used when the field is absent; absent and no default = required.
    choices : tuple of str
        Allowed strings (empty = any).
    min_nonzero : float
        Smallest magnitude of a value other than 0 (0: no such bound), for a
        quantity that is either absent (0) or physical (an actuator lag of
        5e-324 s is neither).
    """

    kind: str = "float"
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    default: Any = _MISSING
    choices: tuple[str, ...] = ()
    min_nonzero: float = 0.0

    @property
    def required(self) -> bool:
        """Whether the field must be given."""
        return self.default is _MISSING

    def allowed(self) -> str:
        """A human-readable description of the allowed values."""
        if self.kind == "str":
            return "one of " + ", ".join(self.choices) if self.choices else "a string"
        if self.kind == "bool":
            return "true or false"
        if self.kind == "table":
            return "a table of key = value"
        unit = f" {self.unit}" if self.unit else ""
        what = "an integer" if self.kind == "int" else "a finite number"
        lo_b = "(" if self.lo_open else "["
        hi_b = ")" if self.hi_open else "]"
        lo = "-inf" if self.lo == -math.inf else f"{self.lo:g}"
        hi = "inf" if self.hi == math.inf else f"{self.hi:g}"
        if self.min_nonzero > 0.0:
            return f"0 or {what} in [{self.min_nonzero:g}, {hi}{hi_b}{unit}"
        return f"{what} in {lo_b}{lo}, {hi}{hi_b}{unit}"

    def check(self, name: str, value: Any, source: str | None) -> Any:
        """Return ``value`` converted to the field's type, or raise."""
        if self.kind == "str":
            if not isinstance(value, str):
                raise ProblemError(name, value, self.allowed(), source, reason="expected a string")
            if self.choices and value not in self.choices:
                raise ProblemError(name, value, self.allowed(), source, reason="unknown value")
            return value
        if self.kind == "table":
            if not isinstance(value, dict):
                raise ProblemError(name, value, self.allowed(), source, reason="expected a table")
            return dict(value)
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ProblemError(name, value, self.allowed(), source, reason="expected true or false")
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ProblemError(name, value, self.allowed(), source, reason="expected a number")
        if self.kind == "int" and not (isinstance(value, int) or float(value).is_integer()):
            raise ProblemError(name, value, self.allowed(), source, reason="expected an integer")
        x = float(value)
        if not math.isfinite(x):
            raise ProblemError(name, value, self.allowed(), source, reason="not finite")
        below = x <= self.lo if self.lo_open else x < self.lo
        above = x >= self.hi if self.hi_open else x > self.hi
        if below or above or (x != 0.0 and abs(x) < self.min_nonzero):
            raise ProblemError(name, value, self.allowed(), source)
        return int(x) if self.kind == "int" else x


Schema = Mapping[str, Mapping[str, Field]]


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning every failure into a one-line :class:`InputError`.

    Only a regular file of at most :data:`TOML_MAX_BYTES` is read
    (:func:`mpc_acc.io.read_input`); nesting too deep for the parser is refused.
    """
    p = Path(path)
    raw = read_input(p, TOML_MAX_BYTES, "a TOML problem file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not UTF-8 text (byte {exc.start}); expected a TOML file") from None
    if not text.strip():
        raise InputError(f"{p}: empty file; expected a TOML problem file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else "invalid TOML"
        raise InputError(f"{p}: malformed TOML: {msg}") from None
    except RecursionError:
        raise InputError(f"{p}: arrays or tables nested too deeply for a problem file") from None


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``section.field=value`` into its parts; the value is read as TOML.

    A value that is not a TOML literal (``none``, ``udds``) is taken as a string.
    The field may itself be dotted (``controller.options.w_u=2`` gives field
    ``options.w_u``) for a field of kind ``"table"``.
    """
    src = f"--set {shorten(text)}"
    key, sep, value = text.partition("=")
    key = key.strip()
    section, dot, field = key.partition(".")
    if not sep or not dot or not section or not field or field.count(".") > 1 or field.endswith("."):
        raise InputError(f"{src}: expected section.field=value, e.g. driver.p=2.0")
    value = value.strip()
    if value == "":
        raise InputError(f"{src}: empty value for {key}")
    try:
        parsed: Any = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    except RecursionError:
        raise InputError(f"{src}: value nested too deeply") from None
    return section, field, parsed


def apply_overrides(
    data: dict[str, Any],
    overrides: list[str] | tuple[str, ...],
    schema: Schema,
    exclusive: Mapping[tuple[str, str], tuple[str, str]] | None = None,
) -> dict[str, Any]:
    """Return a copy of ``data`` with ``--set`` overrides applied.

    Parameters
    ----------
    data : dict
        The parsed TOML file.
    overrides : list of str
        ``section.field=value`` items, applied in order.
    schema : Schema
        Known sections and fields; unknown keys are refused.
    exclusive : mapping, optional
        Pairs of fields of which one replaces the other (``driver.p`` and
        ``driver.tf``): setting one removes its partner.
    """
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for given in overrides:
        section, field, value = parse_override(given)
        item = shorten(given)
        field, _, sub = field.partition(".")
        if section not in schema:
            raise InputError(
                f"--set {item}: unknown section '{section}' (known: {', '.join(schema)})"
            )
        if field not in schema[section]:
            raise InputError(
                f"--set {item}: unknown field '{section}.{field}' "
                f"(known in [{section}]: {', '.join(schema[section])})"
            )
        if sub and schema[section][field].kind != "table":
            raise InputError(f"--set {item}: '{section}.{field}' is not a table (expected section.field=value)")
        if not sub and schema[section][field].kind == "table":
            raise InputError(f"--set {item}: '{section}.{field}' is a table: set one key, "
                             f"e.g. --set {section}.{field}.NAME=value")
        sec = out.get(section)
        if not isinstance(sec, dict):
            sec = {}
            out[section] = sec
        if sub:
            table = sec.get(field)
            table = dict(table) if isinstance(table, dict) else {}
            table[sub] = value
            sec[field] = table
        else:
            sec[field] = value
        if exclusive and (section, field) in exclusive:
            other_sec, other_field = exclusive[(section, field)]
            other = out.get(other_sec)
            if isinstance(other, dict):
                other.pop(other_field, None)
    return out


def validate(
    data: Mapping[str, Any], schema: Schema, source: str | None
) -> dict[str, dict[str, Any]]:
    """Check ``data`` against ``schema``; return every field, defaults filled in.

    Fields absent and without a default are left out of the result only when
    they are optional (``default=None``); a required field that is absent
    raises :class:`ProblemError`.
    """
    for key, value in data.items():
        if key not in schema:
            raise InputError(
                f"{source}: unknown section [{shorten(key)}] (known: {', '.join(schema)})"
            )
        if not isinstance(value, dict):
            raise InputError(f"{source}: '{key}' must be a table [{key}], got {shorten(repr(value))}")
    out: dict[str, dict[str, Any]] = {}
    for section, fields in schema.items():
        given = data.get(section, {})
        for key in given:
            if key not in fields:
                raise InputError(
                    f"{source}: unknown field {section}.{shorten(key)} "
                    f"(known in [{section}]: {', '.join(fields)})"
                )
        sec: dict[str, Any] = {}
        for name, spec in fields.items():
            full = f"{section}.{name}"
            if name in given:
                sec[name] = spec.check(full, given[name], source)
            elif spec.required:
                raise ProblemError(full, None, spec.allowed(), source)
            else:
                sec[name] = spec.default
        out[section] = sec
    return out
