"""Typed controller options: frozen dataclasses whose fields carry a range and a docstring.

Every controller declares its options as a subclass of :class:`Options`; each
field is made with :func:`option`, which records the allowed range (or
choices) and a one-line description with the unit::

    @dataclass(frozen=True)
    class MyOptions(Options):
        w_u: float = option(1.0, lo=0.0, doc="weight of the squared jerk [-]")
        banded: bool = option(True, doc="use the banded KKT path")

    MyOptions.from_mapping({"w_u": 2}, owner="mpc-qp")     # MyOptions(w_u=2.0, banded=True)
    MyOptions.from_mapping({"no_such": 1}, owner="mpc-qp") # ParameterError, one line

Values are checked by the field's annotated type: ``bool`` takes only
``True``/``False`` (and the integers 0 and 1), ``int`` takes integers (and
integral floats), ``float`` takes finite real numbers, ``str`` takes one of
its ``choices``. A string from the command line (``--set
controller.options.w_u=2``) arrives already parsed as TOML.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, Self

from mpc_acc.errors import OptionError, ParameterError

__all__ = ["Options", "option"]


def option(default: Any, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False, choices: tuple[str, ...] | None = None, doc: str = "") -> Any:
    """A dataclass field of an :class:`Options` class with its range and description.

    Parameters
    ----------
    default : object
        The default value (immutable).
    lo, hi : float, optional
        Bounds of a number; ``None`` leaves that side open to infinity.
    lo_open, hi_open : bool
        Exclude the bound itself.
    choices : tuple of str, optional
        The allowed values of a string option.
    doc : str
        One line: what the option does, with its unit.
    """
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "choices": choices, "doc": doc}
    return dataclasses.field(default=default, metadata=meta)


def _allowed(kind: type, meta: Mapping[str, Any]) -> str:
    if kind is bool:
        return "true or false"
    if kind is str or meta.get("choices"):
        return "one of " + ", ".join(meta["choices"] or ())
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if (lo is None or meta.get("lo_open")) else "["
    right = ")" if (hi is None or meta.get("hi_open")) else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    what = "integer" if kind is int else "finite number"
    return f"{what} in {left}{lo_s}, {hi_s}{right}"


@dataclasses.dataclass(frozen=True)
class Options:
    """Base of the typed option groups of the controllers (subclasses are frozen dataclasses)."""

    extra_keys: ClassVar[tuple[str, ...]] = ("shield",)
    """Keys accepted beside the fields and handled elsewhere: ``shield`` belongs to
    :func:`~mpc_acc.controllers.make_controller`, which wraps the law in the safety shield."""

    @classmethod
    def field_types(cls) -> dict[str, type]:
        """Field name -> its type (``bool``, ``int``, ``float``, ``str`` or another class)."""
        hints = typing.get_type_hints(cls)
        return {f.name: hints[f.name] for f in dataclasses.fields(cls)}

    @classmethod
    def describe(cls) -> list[tuple[str, str, Any, str, str]]:
        """``(name, type, default, allowed, doc)`` of every option, in declaration order."""
        types = cls.field_types()
        out = []
        for f in dataclasses.fields(cls):
            kind = types[f.name]
            out.append((f.name, getattr(kind, "__name__", str(kind)), f.default, _allowed(kind, f.metadata),
                        f.metadata.get("doc", "")))
        return out

    @classmethod
    def check(cls, name: str, value: Any, owner: str) -> Any:
        """``value`` converted to option ``name``'s type, or :class:`ParameterError` naming the range."""
        types = cls.field_types()
        field = f"controller.options.{name}"
        if name not in types:
            known = ", ".join(sorted(types)) or "none"
            raise OptionError(field, value, known, reason=f"unknown option for {owner}")
        kind = types[name]
        meta = next(f.metadata for f in dataclasses.fields(cls) if f.name == name)
        bad = OptionError(field, value, _allowed(kind, meta), reason=f"out of range for {owner}")
        if kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, int | float) and value in (0, 1):
                return bool(value)
            raise bad
        if kind is str:
            if not isinstance(value, str) or (meta.get("choices") and value not in meta["choices"]):
                raise bad
            return value
        if kind in (int, float):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise bad
            if kind is int:
                if value != int(value):
                    raise bad
                value = int(value)
            else:
                value = float(value)
            lo, hi = meta.get("lo"), meta.get("hi")
            if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
                raise bad
            if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
                raise bad
            return value
        if isinstance(kind, type) and not isinstance(value, kind):
            raise OptionError(field, value, f"a {kind.__name__}", reason=f"wrong type for {owner}")
        return value

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | Self | None, owner: str,
                     defaults: Mapping[str, Any] | None = None) -> Self:
        """Validated options from a mapping (unknown keys and out-of-range values raise).

        Parameters
        ----------
        values : mapping or Options or None
            Option name -> value; an instance of this class is returned as it is.
        owner : str
            The controller's name, for messages.
        defaults : mapping, optional
            Defaults that depend on the run (e.g. Helly's standstill gap from
            ``driver.P``), applied beneath ``values``.

        Raises
        ------
        OptionError
            (a :class:`~mpc_acc.errors.ParameterError`) One line naming the
            option, the value and the allowed range.
        """
        base = dict(defaults or {})
        if values is None:
            return cls(**base)
        if isinstance(values, Options):
            if not isinstance(values, cls):
                raise ParameterError(f"options for {owner} must be {cls.__name__}, not {type(values).__name__}")
            return values
        checked = {k: cls.check(k, v, owner) for k, v in values.items() if k not in cls.extra_keys}
        return cls(**{**base, **checked})

    def to_dict(self) -> dict[str, Any]:
        """The options as a plain dict (JSON-ready where the values are)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
