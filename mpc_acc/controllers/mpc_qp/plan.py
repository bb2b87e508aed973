"""One open-loop plan of mpc-qp."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.approach.headway import target_headway

__all__ = ["Plan"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Plan:
    """One open-loop plan of the QP.

    Attributes
    ----------
    t : ndarray, shape (N+1,)
        Stage-end times relative to the observation [s].
    gap, v, a : ndarray, shape (N+1,)
        Planned gap [m], speed [m/s] and acceleration [m/s^2].
    jerk : ndarray, shape (N,)
        Planned jerk per stage [m/s^3].
    v_l, a_l : ndarray, shape (N+1,)
        Predicted leader speed and acceleration.
    h : ndarray, shape (N,)
        Stage lengths [s].
    t0 : float
        Absolute time of the observation [s].
    t_rem : float
        Remaining time to the planned arrival used by this plan [s].
    mode : str
        ``"follow"`` or ``"cruise"``.
    status : str
        Which path answered (a :class:`~mpc_acc.controllers.mpc_qp.solution.SolveStatus`),
        or the solver's status text when it failed.
    ok : bool
        Whether the solver succeeded and the solution is finite.
    iterations : int or None
        Solver iterations (summed over instances and retries) when known.
    solve_time_s : float
        Time spent in the solver calls [s].
    headway_params : tuple of float
        ``(P, tau_d, d, d_l)`` of Eq. 12, for :attr:`headway`.
    """

    t: FloatArray
    gap: FloatArray
    v: FloatArray
    a: FloatArray
    jerk: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    h: FloatArray
    t0: float
    t_rem: float
    mode: str
    status: str
    ok: bool
    iterations: int | None
    solve_time_s: float
    headway_params: tuple[float, float, float, float]

    @classmethod
    def fast(cls, **fields: Any) -> Plan:
        """A plan from every field by keyword, without the frozen dataclass's per-field ``__setattr__``.

        The controller builds one plan a step: the generated frozen ``__init__`` sets
        its 16 fields through ``object.__setattr__`` one by one, which measured 5-9 us
        a step on the 2-core test machine against 1.3-2 us for this. The result is the
        same frozen dataclass (``==``, ``repr``, ``replace`` and the refusal to assign
        a field all work as for ``Plan(...)``); every field must be given.
        """
        plan = object.__new__(cls)
        plan.__dict__.update(fields)
        return plan

    @property
    def headway(self) -> FloatArray:
        """Exact Eq. 12 headway ``S(v_k, v_l,k)`` at the planned speeds [m], shape (N+1,)."""
        return target_headway(self.v, self.v_l, *self.headway_params)
