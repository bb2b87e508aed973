"""Calling compiled (numba) functions without numba's dispatch, where the argument types never change.

Used by mpc-qp's parametric path (the maps' certificate) and the safety shield (its cheap
and exact tests): each runs once or twice on every step, with the same argument types.
"""

from __future__ import annotations

from typing import Any

__all__ = ["direct"]


def direct(fn: Any) -> Any:
    """A compiled function's code for the one signature it was compiled for, called without numba's dispatch.

    numba's dispatcher types each call's arguments to pick the machine code before
    running it: about half of a call with twelve floats (0.87 us against 0.41 us for
    the code's entry point, measured on the 2-core test machine). With exactly one
    signature compiled (the warm-up call's), its entry point is returned, which runs
    the same machine code without that step; otherwise ``fn`` itself. The entry
    point does not check its arguments' types: only for callers whose arguments are
    always those of the warm-up call (scalars, or arrays of the same dtype,
    dimensions and layout).
    """
    sigs = getattr(fn, "signatures", None)
    if sigs is None or len(sigs) != 1:
        return fn
    return getattr(fn.overloads[sigs[0]], "entry_point", fn)
