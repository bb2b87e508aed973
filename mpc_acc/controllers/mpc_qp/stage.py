"""How much of a step's QP a solve path needs built."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["Stage"]


class Stage(IntEnum):
    """How much of a step's QP a path needs built (:class:`~mpc_acc.controllers.mpc_qp.data.StepData`).

    The chain builds each stage once, just before the first path that needs it: a
    parametric step stops after the grid, a closed-form one after the bounds.
    """

    GRID = 0
    """Stage grid, headway slope and tracked stages."""
    BOUNDS = 1
    """Leader prediction, target trajectory and row bounds."""
    MATRICES = 2
    """P and A values and the bounds in deviation coordinates."""
