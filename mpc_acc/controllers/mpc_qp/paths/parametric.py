"""The parametric path: a recurring banded solve answered as one mat-vec (``options.parametric``).

When the same banded system (grid, P, bounds, active set) has answered two steps
in a row and the leader prediction is linear in the observation (no stop inside
the horizon), its solution, constraint rows, dual and optimality checks are kept
as a matrix times nine numbers (:mod:`mpc_acc.controllers.mpc_qp.parametric`); a
step is then one mat-vec and one maximum, accepted only if every check holds. The
path runs first, on the grid alone (the prediction and the bounds are not even
built), and only where those would be left as they are: a leader, no closed-form
step, the bounds of steady following already written.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.common.compiled import direct
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_qp import kernels, parametric
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.parametric import ParametricMap
from mpc_acc.controllers.mpc_qp.paths.banded import BandedPath
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["ParametricPath"]

FloatArray = npt.NDArray[np.float64]

_MAPS_KEPT = 4  # maps kept (one per active set seen), the most recent last
_PARAMETRIC = SolveStatus.PARAMETRIC
_STOP = parametric.STOP


class ParametricPath:
    """Parametric maps of recurring banded solves.

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (this path records its answers lazily).
    banded : BandedPath
        The banded path, whose factors the maps are built from.
    t_accel : float
        Longest predicted acceleration phase of the leader [s].
    compiled : bool, optional
        Test the maps' certificate with the compiled kernel (the same decisions).

    Attributes
    ----------
    hits : int
        Steps answered.
    maps : list of ParametricMap
        The maps kept, the most recent last.
    """

    stage: ClassVar[Stage] = Stage.GRID
    status: ClassVar[SolveStatus] = SolveStatus.PARAMETRIC

    def __init__(self, step: StepData, memory: SolutionMemory, banded: BandedPath, t_accel: float,
                 compiled: bool = False) -> None:
        self._step = step
        # The maps' certificate compiled (kernels.nonpositive), loaded now, not in the loop.
        self._nonpositive = kernels.kernels().nonpositive if compiled and kernels.AVAILABLE else None
        if self._nonpositive is not None:
            self._nonpositive(np.zeros(1), 1)  # its machine code for the maps' arrays, loaded now
            # Called without the dispatch: its arguments are always a map's product (float64, 1-D,
            # contiguous) and an int, the types of the call above.
            self._nonpositive = direct(self._nonpositive)
        self._memory = memory
        self._banded = banded
        self._t_accel = t_accel
        self._a_min, self._a_max = step.a_min, step.a_max
        self._seen: tuple[tuple[float, int, float, int, float], FloatArray, bytes] | None = None
        self.maps: list[ParametricMap] = []
        self.hits = 0

    def try_solve(self, step: StepData) -> Solution | None:
        """The plan of a map of this step's key that certifies it, else None (sets ``step.param_key``)."""
        # Preconditions: the bounds the other paths would write are the ones already there,
        # and the prediction is linear in the data.
        a0, vq = step.a0, step.vq
        if not (step.leader and not step.fast_ok and self.plain(step, a0, vq, step.v_set)):
            return None
        if a0 < 0.0 and step.speed_floor() is not None:  # (no floor without a deceleration)
            return None
        v_l = step.v_l
        if 0.0 > v_l:  # max(v_l, 0.0), written out
            v_l = 0.0
        a_l = step.a_l
        reg = parametric.regime(v_l, a_l, step.t_end, self._t_accel, step.tk)
        if reg is None:
            return None
        T_h, n_track = step.T_h, step.n_track
        key = step.param_key = (T_h, n_track, vq, reg, step.v_set)
        maps = self.maps
        if not maps:
            return None
        Px = step.P_cache.get((T_h, n_track, vq))
        t1 = time.perf_counter()
        found = self.search(key, Px, step.gap0, step.v0, a0, v_l, a_l)
        if found is None:
            return None
        pm, out, th = found
        zs, vl, al = pm.plan(out)
        self.accept(pm, out, th, step.t0, step.uniform)
        return Solution(_PARAMETRIC, True, zs, vl, al, 0, time.perf_counter() - t1)

    def plain(self, step: StepData, a0: float, vq: float, v_set: float) -> bool:
        """Whether the bounds the other paths would write for ``(a0, v_set)`` are those ``step`` holds.

        The plain acceleration and speed rows (``a0`` within the limits), the steady
        following's soft rows for ``v_set``, one slope speed ``vq`` (not NaN).
        """
        return (step.acc_plain and step.v_plain and vq == vq and self._a_min <= a0 <= self._a_max
                and step.bounds_key == (True, v_set))

    def accept(self, pm: ParametricMap, out: FloatArray, th: FloatArray, t0: float, uniform: bool,
               count: bool = True) -> None:
        """Count (unless ``count`` is False) and record an answer of :meth:`search` at time ``t0``."""
        if count:
            self.hits += 1
        # The whole primal and the dual are only built if a later step needs a warm start.
        mem = self._memory
        mem.record_lazy(pm, out, th, t0, uniform)
        mem.active, mem.stable = pm.active, (pm.key[0], pm.Px)

    def search(self, key: tuple[float, int, float, int, float], Px: FloatArray | None, gap0: float, v0: float,
               a0: float, v_l: float, a_l: float) -> tuple[ParametricMap, FloatArray, FloatArray] | None:
        """The newest map of ``key`` and P values ``Px`` whose certificate holds: ``(map, W theta, theta)``, or None.

        ``v_l`` is the leader speed floored at 0 (theta's); ``key[3]`` the regime.
        """
        th: FloatArray | None = None
        th_norm = 0.0
        for pm in reversed(self.maps):
            if pm.Px is not Px or pm.key != key:
                continue
            if th is None:
                x_stop = parametric.stop_distance(v_l, a_l) if key[3] >= _STOP else None
                th, th_norm = parametric.theta(gap0, v0, a0, v_l, a_l, x_stop)
            out = pm.evaluate(th, th_norm, self._nonpositive)
            if out is not None:
                return pm, out, th
        return None

    def learn(self, step: StepData, eager: bool = False) -> None:
        """After a banded solve of this step: build its map when the same system answered the last step too.

        ``eager``: build it in any case (the solve of a prepared QP, which predicts the next step's).
        """
        key = step.param_key
        active = self._memory.active
        if key is None or active is None:
            return
        Px = step.Px
        lower, upper = active
        seen = (key, Px, lower.tobytes() + upper.tobytes())
        prev, self._seen = self._seen, seen
        if not eager and (prev is None or prev[0] != seen[0] or prev[1] is not Px or prev[2] != seen[2]):
            return
        if any(pm.key == key and pm.Px is Px and pm.active[0].tobytes() + pm.active[1].tobytes() == seen[2]
               for pm in self.maps):
            return  # built already (its certificate failed on this step's data)
        fac = self._banded.map_factors(key[0], step.A.data, Px, lower | upper)
        if fac is None:
            return
        basis = parametric.prediction_basis(leader_prediction, step.tk, self._t_accel, key[3])
        pm = parametric.build(key, Px, (lower, upper), fac, step, basis)
        if pm is None:
            return
        if len(self.maps) >= _MAPS_KEPT:
            self.maps.pop(0)
        self.maps.append(pm)
