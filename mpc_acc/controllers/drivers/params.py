"""Range checks of the driver models' parameters (GM, Helly, IDM)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from mpc_acc.errors import ParameterError

__all__ = ["ParamRange", "check_ranges"]

ParamRange = tuple[float, float, bool]
"""``(low, high, low_inclusive)``: the allowed interval ``[low, high]``, or ``(low, high]``."""


def check_ranges(model: str, values: Mapping[str, Any], ranges: Mapping[str, ParamRange]) -> None:
    """Check that every parameter named in ``ranges`` is a finite real number inside its interval.

    Parameters are checked in the order of ``ranges``; the first one out of
    range raises. The upper end is always inclusive; booleans, non-numbers,
    NaN and infinities are out of range.

    Parameters
    ----------
    model : str
        Model name used in the message, e.g. ``"GM"``.
    values : mapping
        Parameter name -> value (e.g. ``vars(params)`` of a parameter dataclass).
    ranges : mapping
        Parameter name -> ``(low, high, low_inclusive)``.

    Raises
    ------
    ParameterError
        ``"<model> parameter <name> = <value!r> out of range (allowed: [low, high])"``,
        with ``(`` instead of ``[`` when the lower end is excluded.
    """
    for name, (lo, hi, lo_inclusive) in ranges.items():
        v = values[name]
        bad = isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
        if bad or v > hi or v < lo or (not lo_inclusive and v <= lo):
            lb = "[" if lo_inclusive else "("
            raise ParameterError(f"{model} parameter {name} = {v!r} out of range (allowed: {lb}{lo:g}, {hi:g}])")
