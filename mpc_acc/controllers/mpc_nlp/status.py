"""IPOPT calls of mpc-nlp and their statuses: one call, and a warm start retried cold.

A call never raises: an exception becomes a failed outcome whose status is
the exception's text, and a "successful" call with a non-finite point or cost
is a failure too. The status strings are IPOPT's own return statuses with the
controller's additions (:class:`NlpStatus`); simulate counts steps by them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["NlpStatus", "SolveOutcome", "call_ipopt", "solve_warm_then_cold"]

FloatArray = npt.NDArray[np.float64]


class NlpStatus(StrEnum):
    """Statuses of mpc-nlp steps (str-valued: ``Command.info["status"]`` holds the string).

    Beside these, a status is any other IPOPT return status, ``"exception: <type>: <text>"``
    when the call raised, and the suffixes of :meth:`non_finite` and :meth:`cold_retry`.
    """

    SOLVED = "Solve_Succeeded"
    """IPOPT converged to ``tol``."""
    ACCEPTABLE = "Solved_To_Acceptable_Level"
    """IPOPT stopped at its acceptable tolerances."""
    MAX_ITER = "Maximum_Iterations_Exceeded"
    """IPOPT hit ``max_iter``."""
    CPU_TIME = "Maximum_CpuTime_Exceeded"
    """IPOPT ran out of ``max_cpu_time`` (the step's budget)."""
    UNKNOWN = "unknown"
    """The solver reported no status."""
    OWN_STATE_NOT_FINITE = "own state not finite"
    """The follower's own speed, acceleration or time was not finite: nothing was solved."""

    @staticmethod
    def exception(exc: BaseException) -> str:
        """Status of a call that raised."""
        return f"exception: {type(exc).__name__}: {exc}"

    @staticmethod
    def non_finite(status: str) -> str:
        """Status of a call that reported success with a non-finite point or cost."""
        return status + " (non-finite solution)"

    @staticmethod
    def cold_retry(status: str, warm_status: str) -> str:
        """Status of the cold retry after the warm-started call failed with ``warm_status``."""
        return f"{status} (cold retry after warm {warm_status})"


@dataclass(frozen=True)
class SolveOutcome:
    """What one step's IPOPT call(s) gave.

    Attributes
    ----------
    status : str
        The status (see :class:`NlpStatus`).
    ok : bool
        IPOPT succeeded with a finite point and cost.
    iterations : int
        IPOPT iterations (summed over a retry; -1 when unknown).
    w : ndarray
        The primal solution (NaN when the call raised).
    objective : float
        The cost at ``w``.
    multipliers : mapping of str to ndarray
        ``lam_x`` and ``lam_g`` (empty when the call raised).
    elapsed : float
        Wall time of the calls [s].
    retried : bool
        Whether the warm start failed and this is the cold retry's outcome.
    """

    status: str
    ok: bool
    iterations: int
    w: FloatArray
    objective: float
    multipliers: Mapping[str, FloatArray] = field(default_factory=dict)
    elapsed: float = 0.0
    retried: bool = False


def call_ipopt(solver: Any, args: Mapping[str, Any], nw: int) -> SolveOutcome:
    """One IPOPT call with ``args`` (``x0``, ``p``, bounds, optional multipliers); never raises.

    Parameters
    ----------
    solver : casadi.Function
        An ``nlpsol`` instance (or anything with the same call and ``stats()``).
    args : mapping
        Keyword arguments of the call.
    nw : int
        Length of the decision vector (for the NaN point of a call that raised).
    """
    status, ok, iters, obj = NlpStatus.UNKNOWN.value, False, -1, math.nan
    wopt = np.full(nw, np.nan)
    mult: dict[str, FloatArray] = {}
    t0 = time.perf_counter()
    try:
        sol = solver(**args)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", NlpStatus.UNKNOWN.value))
        ok = bool(stats.get("success", False))
        iters = int(stats.get("iter_count", -1))
        wopt = np.asarray(sol["x"], dtype=float).ravel()
        obj = float(sol["f"])
        mult = {
            "lam_x": np.asarray(sol["lam_x"], dtype=float).ravel(),
            "lam_g": np.asarray(sol["lam_g"], dtype=float).ravel(),
        }
    except Exception as exc:  # a solver problem must never escape the step
        elapsed = time.perf_counter() - t0
        status = NlpStatus.exception(exc)
        ok = False
    if ok and not (np.all(np.isfinite(wopt)) and math.isfinite(obj)):
        ok, status = False, NlpStatus.non_finite(status)
    return SolveOutcome(status, ok, iters, wopt, obj, mult, elapsed)


def solve_warm_then_cold(
    cold: Any, warm: Any, args: Mapping[str, Any], nw: int, multipliers: Mapping[str, FloatArray] | None
) -> SolveOutcome:
    """The warm-started call (from the previous solution's ``multipliers``), retried cold on failure.

    The warm start (tiny ``mu_init`` and bound pushes) is fragile when the
    problem changed abruptly (a leader starts braking, a cut-in): measured on
    leader_brake, ``max_iter`` from the warm start where a cold start from the
    same primal guess converges in ~20 iterations. Hence one cold retry. With
    ``multipliers`` None (no previous solution) there is only the cold call.

    Parameters
    ----------
    cold, warm : casadi.Function
        The two IPOPT instances.
    args : mapping
        The call's arguments without multipliers.
    nw : int
        Length of the decision vector.
    multipliers : mapping or None
        ``lam_x0``, ``lam_g0`` for the warm call (empty mapping: the warm
        instance from the primal guess only), or None for a cold start.
    """
    if multipliers is None:
        return call_ipopt(cold, args, nw)
    first = call_ipopt(warm, {**args, **multipliers}, nw)
    if first.ok:
        return first
    second = call_ipopt(cold, args, nw)
    return SolveOutcome(
        status=NlpStatus.cold_retry(second.status, first.status),
        ok=second.ok,
        iterations=first.iterations + max(second.iterations, 0),
        w=second.w,
        objective=second.objective,
        multipliers=second.multipliers,
        elapsed=first.elapsed + second.elapsed,
        retried=True,
    )
