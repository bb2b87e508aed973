"""The garbage collector kept out of a closed loop's steps.

CPython's cyclic garbage collector runs when allocations pass its thresholds,
inside whatever code is running then. Its oldest generation holds every
long-lived object of the process, and with numba and CasADi loaded a full
collection scans hundreds of thousands of them: 30-45 ms measured on this
project's machine (2 vCPUs), which, landing inside a controller step, was the
one step of 12,000 taking 30-43 ms on us06 at dt = 0.05 while the others took
at most 2-3 ms.

:func:`frozen_heap` moves the objects that exist when a run starts into the
permanent generation (:func:`gc.freeze`) for the length of the run, so that the
collections during it scan only what the run itself allocates; they are
released when the last nested run ends. Nothing is collected or freed at the
start (a full collection would cost those 30-45 ms per run), so the results and
the memory a run uses are the same; only when the collector does its work
changes. An application that steps a controller in its own loop can do the
same: ``with frozen_heap(): ...``.
"""

from __future__ import annotations

import gc
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["frozen_heap"]

_lock = threading.Lock()
_depth = 0


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Keep the objects that exist now out of the garbage collector's scans until the block ends.

    Reentrant (nested and concurrent runs share one freeze, released by the last to
    end). Yields nothing.
    """
    global _depth
    with _lock:
        if _depth == 0:
            gc.freeze()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                gc.unfreeze()
