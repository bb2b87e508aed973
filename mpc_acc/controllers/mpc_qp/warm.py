"""The last solution of mpc-qp's QP: warm start, active-set guess and factorisation key.

Every path that answers a step records here what the next step may use:

* the primal and dual (OSQP's warm start; the banded path's active-set guess
  when it did not find the last solution itself). The parametric path records
  them lazily: its map builds them only if a later step asks;
* :attr:`SolutionMemory.active`: the active acceleration, speed and jerk bounds
  when the banded, parametric or closed-form path found the solution (None
  otherwise: the guess then comes from the dual);
* :attr:`SolutionMemory.soft_active`: the active set of every inequality row when
  the soft banded path found the solution (any other path's answer clears it);
* :attr:`SolutionMemory.stable`: ``(A key, P values)`` of the last solve, so that
  the cached-KKT path factorises an active set only once P and A have stayed the
  same for two solves (never on every step of an approach).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.mpc_qp.layout import QpLayout

if TYPE_CHECKING:
    from mpc_acc.controllers.mpc_qp.data import StepData
    from mpc_acc.controllers.mpc_qp.parametric import ParametricMap

__all__ = ["ActiveSet", "SolutionMemory"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ActiveSet = tuple[BoolArray, BoolArray]
"""Active lower and upper bounds of the bound rows (``QpLayout.bound_rows`` order)."""


def _at(step: StepData, t: float) -> bool:
    """Whether ``t`` is ``step``'s time (within 1e-6 of its dt; False for NaN)."""
    return abs(step.t0 - t) < 1e-6 * step.dt


class SolutionMemory:
    """What the last solved step leaves for the next one.

    Parameters
    ----------
    layout : QpLayout
        The QP's structure (sizes and the one-stage shift).

    Attributes
    ----------
    t0 : float
        Observation time of the recorded primal [s].
    uniform : bool
        Whether its grid had every stage one ``dt`` (the shift then applies).
    active : tuple of ndarray or None
        Active bounds of the last solution, when a direct path found it.
    soft_active : tuple of ndarray or None
        Active lower and upper inequality rows (``SoftBandedLayout.cand_rows`` order) of the
        last solution, when the soft banded path found it; cleared by every record.
    stable : tuple or None
        ``(A key, P values)`` of the last solve.
    hard_at : float
        The time of a prepared next step whose QP only the interior point answered, and
        whose active set (the one its dual shows) the exact solve did not certify (NaN:
        none): the banded paths, which failed on that QP, leave that step to the
        interior point, warm from the prepared answer (which it first tests as it is:
        ``ipm_certify``).
    predicted : tuple or None
        ``(t, gap, a_l)`` of the next observation as the preparation predicted it
        (None: no prediction, or no leader in it).
    ahead_at : float
        The time of the last step whose QP the preparation solved ahead, from its
        predicted observation (NaN: none yet). Set once that solve has answered: while
        it runs, it holds the step before.
    miss_gap, miss_accel : float
        A step whose observed gap or leader acceleration differs from the predicted
        ones by more than these (``miss_gap``, ``miss_accel``) is left to the interior
        point too: the leader braking hard from a constant speed, or a car cutting in,
        changes the active set beyond what the banded paths' guesses and updates reach.
    """

    __slots__ = ("_lazy", "_y", "_z", "active", "ahead_at", "empty", "hard_at", "layout", "miss_accel", "miss_gap",
                 "predicted", "soft_active", "stable", "t0", "uniform")

    def __init__(self, layout: QpLayout, miss_gap: float = math.inf, miss_accel: float = math.inf) -> None:
        self.layout = layout
        self._z: FloatArray | None = None
        self._y: FloatArray | None = None
        self._lazy: tuple[ParametricMap, FloatArray, FloatArray] | None = None
        self.t0 = np.nan
        self.uniform = False
        self.active: ActiveSet | None = None
        self.soft_active: ActiveSet | None = None
        self.stable: tuple[float, FloatArray] | None = None
        self.hard_at = math.nan
        self.predicted: tuple[float, float, float] | None = None
        self.ahead_at = math.nan
        self.miss_gap = miss_gap
        self.miss_accel = miss_accel
        nb = layout.bound_rows.size
        self.empty: ActiveSet = (np.zeros(nb, dtype=bool), np.zeros(nb, dtype=bool))
        """No bound active (the closed form's set)."""

    def _materialise(self) -> None:
        if self._lazy is not None:
            pm, out, th = self._lazy
            self._lazy = None
            self._z, self._y = pm.primal(out), pm.dual(th)

    @property
    def primal(self) -> FloatArray | None:
        """The last primal (absolute coordinates), or None before the first solve."""
        self._materialise()
        return self._z

    @property
    def dual(self) -> FloatArray | None:
        """The last dual, or None."""
        self._materialise()
        return self._y

    def left_to_ipm(self, step: StepData) -> bool:
        """Whether the banded paths leave ``step`` to the interior point.

        The prepared step whose QP no exact solve answered (:meth:`prepared_hard`), or
        a step whose observation missed the preparation's prediction by more than
        :attr:`miss_gap` or :attr:`miss_accel`.
        """
        if self.prepared_hard(step):
            return True
        pred = self.predicted
        if pred is None or not step.leader or not _at(step, pred[0]):
            return False
        return abs(step.gap0 - pred[1]) > self.miss_gap or abs(step.a_l - pred[2]) > self.miss_accel

    def solved_ahead(self, step: StepData) -> bool:
        """Whether the preparation solved a QP for ``step``'s time ahead (see :attr:`ahead_at`)."""
        return _at(step, self.ahead_at)

    def prepared_hard(self, step: StepData) -> bool:
        """Whether ``step`` is the prepared step whose QP no exact solve answered (see :attr:`hard_at`)."""
        return _at(step, self.hard_at)

    def record(self, z: FloatArray, y: FloatArray | None, t0: float, uniform: bool) -> None:
        """Keep a step's primal and dual (``y = None`` keeps the previous dual: no dual known)."""
        if y is None:
            self._materialise()
        self._lazy = None
        self.soft_active = None
        self._z = z
        if y is not None:
            self._y = y
        self.t0, self.uniform = t0, uniform

    def record_lazy(self, pm: ParametricMap, out: FloatArray, th: FloatArray, t0: float, uniform: bool) -> None:
        """Keep a parametric step: its map builds primal and dual on first use."""
        self._lazy = (pm, out, th)
        self.soft_active = None
        self.t0, self.uniform = t0, uniform

    def warm_start(self, step: StepData) -> tuple[FloatArray, FloatArray]:
        """The last solution in the step's deviation coordinates (zeros before the first).

        Advanced by one stage when both grids are uniform and exactly one step has
        elapsed (built only when OSQP is called).
        """
        zp, yp = self.primal, self.dual
        if zp is None or yp is None:
            return np.zeros(self.layout.n), np.zeros(self.layout.m)
        dt = step.dt
        if self.uniform and step.h == dt and abs(step.t0 - self.t0 - dt) < 1e-6 * dt:
            return zp[self.layout.perm_x] - step.z_ref, yp[self.layout.perm_y]
        return zp - step.z_ref, yp
