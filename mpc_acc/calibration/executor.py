"""Where independent tasks run: in this process, on local processes, or on a Dask cluster.

::

    ex = make_executor(workers=2)                  # or scheduler="tcp://host:8786"
    results = ex.map(task, [args1, args2, ...])    # in the order of the arguments

Every task of this package is a top-level function of plain, picklable
arguments that seeds its own randomness, so the results do not depend on where
or in which order the tasks ran: serial, process and Dask runs are identical
(tested). Dask is the optional extra ``dask`` (``pip install 'mpc-acc[dask]'``)
and is imported only when a scheduler address is given.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from mpc_acc.errors import InputError, ProblemError

__all__ = ["DaskExecutor", "Executor", "ProcessExecutor", "SerialExecutor", "make_executor"]


class Executor(Protocol):
    """Runs ``fn(*args)`` for every ``args`` and returns the results in order."""

    name: str

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``[fn(*args) for args in items]``, possibly in parallel."""
        ...  # pragma: no cover


class SerialExecutor:
    """In this process, one task after the other."""

    name = "serial"

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``[fn(*args) for args in items]``."""
        return [fn(*args) for args in items]


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return fn(*args)


class ProcessExecutor:
    """On ``workers`` local processes (:class:`concurrent.futures.ProcessPoolExecutor`)."""

    name = "processes"

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]) -> list[Any]:
        """The tasks on the pool, results in order; one task or one worker runs here."""
        if self.workers <= 1 or len(items) <= 1:
            return SerialExecutor().map(fn, items)
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(self.workers, len(items))) as pool:
            return list(pool.map(_call, [fn] * len(items), items))


class DaskExecutor:
    """On a Dask distributed cluster at ``address`` (or an existing ``distributed.Client``)."""

    name = "dask"

    def __init__(self, address: Any) -> None:
        try:
            from distributed import Client
        except ImportError as exc:
            raise InputError("--scheduler needs Dask: pip install 'mpc-acc[dask]' (dask[distributed])") from exc
        if isinstance(address, Client):
            self.client, self._own = address, False
        else:
            try:
                self.client, self._own = Client(address, timeout="10s"), True
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--scheduler {address!r}: cannot connect ({exc})") from exc

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]) -> list[Any]:
        """The tasks on the cluster (pure=False: every task runs), results gathered in order."""
        futures = [self.client.submit(_call, fn, args, pure=False) for args in items]
        return list(self.client.gather(futures))

    def close(self) -> None:
        """Close the client if this executor opened it."""
        if self._own:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: Any = None) -> SerialExecutor | ProcessExecutor | DaskExecutor:
    """The executor of ``--workers N`` (local processes) or ``--scheduler ADDRESS`` (Dask); serial by default.

    Raises
    ------
    ProblemError
        ``workers`` not an integer in [1, 256], or both given.
    """
    if scheduler is not None and workers not in (None, 1):
        raise ProblemError("--workers", workers, "1 or absent with --scheduler (Dask sizes its own workers)")
    if scheduler is not None:
        return DaskExecutor(scheduler)
    if workers is None:
        return SerialExecutor()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
        raise ProblemError("--workers", workers, "an integer in [1, 256]")
    return ProcessExecutor(workers) if workers > 1 else SerialExecutor()


