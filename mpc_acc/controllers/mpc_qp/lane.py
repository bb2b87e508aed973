"""The steady lane: a parametric step of steady following in one pass (``options.steady_lane``).

Most steps of steady following (93-98% of leader_brake, stop_and_go and udds)
are answered by the parametric path at the plain horizon ``N dt``. Through the
general path such a step starts the step's QP (:meth:`StepData.begin
<mpc_acc.controllers.mpc_qp.data.StepData.begin>`), walks the solve chain to the
parametric path, which tests its preconditions again, and records a
:class:`~mpc_acc.controllers.mpc_qp.solution.Solution` and the plan's views. That
bookkeeping was about a third of the controller's step.

:meth:`SteadyLane.try_step` decides the same question from the same values in
one function: the horizon ``N dt`` (no arrival beyond it), the parametric path's
preconditions, the map of the step's key whose certificate holds. It refuses
before it writes anything, so that a step it refuses goes on through the general
path exactly as before. When it accepts, it writes what the general path leaves:
the step's grid and observation in :class:`StepData`, and the parametric path's
count and lazy record (:meth:`ParametricPath.accept
<mpc_acc.controllers.mpc_qp.paths.parametric.ParametricPath.accept>`). The map
search is the path's own (:meth:`ParametricPath.search
<mpc_acc.controllers.mpc_qp.paths.parametric.ParametricPath.search>`).
The plan's arrays are built only when asked for
(:class:`Steady`, read by the controller's ``last_plan``).

The answer is the parametric path's, bit for bit: the same map, the same
``theta``, the same product (tests/controllers/mpc_qp/test_mpc_qp_lane.py compares every step's
state and command with the lane on and off).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.common.horizon import speed_floor
from mpc_acc.controllers.mpc_qp import parametric
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.parametric import ParametricMap
from mpc_acc.controllers.mpc_qp.paths import ParametricPath
from mpc_acc.controllers.mpc_qp.solution import Stage

__all__ = ["Steady", "SteadyLane"]

FloatArray = npt.NDArray[np.float64]

_GRID = Stage.GRID
_regime = parametric.regime
_perf = time.perf_counter
_new = tuple.__new__


class Steady(NamedTuple):
    """A step the lane answered: what its plan is made of (built only when asked for).

    Attributes
    ----------
    pm : ParametricMap
        The map that answered.
    out : ndarray
        Its accepted product ``W theta`` (:meth:`ParametricMap.plan` takes the plan's views of it).
    tk, hs : ndarray
        The grid's stage-end times and stage lengths.
    t0 : float
        The observation time [s].
    solve_time_s : float
        Time from the map search to the accepted product [s].
    """

    pm: ParametricMap
    out: FloatArray
    tk: FloatArray
    hs: FloatArray
    t0: float
    solve_time_s: float


class SteadyLane:
    """The parametric step at the horizon ``N dt``, decided and recorded in one pass.

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    path : ParametricPath
        The parametric path (the first of the chain), whose maps answer.
    """

    def __init__(self, step: StepData, path: ParametricPath) -> None:
        self._step = step
        self._path = path
        # The step's constants (the caches are the step's own dicts: cleared, never replaced).
        self._NT = step._NT
        self._grids = step._grid_cache
        self._P_cache = step.P_cache
        self._dt = step.dt
        self._a_max, self._jl0 = step.a_max, step.jl0
        self._ends = step._ends
        self._t_accel = path._t_accel
        q = step._slope_step
        # Only the plain horizon with one slope speed (vq); an N = 1 horizon with the closed form
        # would be that path's (fast_ok): never the lane's.
        self.enabled = q > 0.0 and not (step.fast_enabled and step.N == 1)
        self.refused_key: tuple[float, int, float, int, float] | None = None
        """The parametric key of the last call when it refused after its map search found no map
        (the parametric path would refuse that step too, after setting it as ``param_key``), else None."""
        self._q = q
        self._inside = step._regulate_inside

    def try_step(self, t: float, v0: float, a0: float, gap: float, v_l: float, a_l: float, t_rem: float,
                 v_set: float, count: bool = True) -> Steady | None:
        """The parametric answer of a step with a leader, or None (nothing written then).

        The arguments are what :meth:`StepData.begin` takes for a leader (finite ``v0``,
        ``a0``; ``t_rem`` the engagement's remaining time); the previous plan is not
        read (the parametric path needs a constant jerk limit). ``count = False``: the
        path's ``hits`` are left as they are (a prepared step's solve is not counted).
        """
        self.refused_key = None
        NT = self._NT
        # begin()'s horizon: t_rem <= 0 (or NaN), or inside N dt with regulate_inside, plan over N dt.
        if t_rem > 0.0 and not (t_rem < NT and self._inside):
            return None
        g = self._grids.get(NT)
        if g is None:
            return None
        hs, tk, reach, h, t_end = g
        d = self._step
        q = self._q
        v_lp = 0.0 if 0.0 > v_l else v_l  # max(v_l, 0.0), written out (begin's and the path's)
        vq = round(v_lp / q) * q
        # ParametricPath.try_solve's preconditions (a leader, n_track = 0 and so not fast_ok).
        path = self._path
        if not path.plain(d, a0, vq, v_set):
            return None
        uniform = h == self._dt
        if a0 < 0.0 and speed_floor(v0, a0, hs, self._a_max, self._jl0, self._dt if uniform else None,
                                    self._ends) is not None:
            return None
        reg = _regime(v_lp, a_l, t_end, self._t_accel, tk)
        if reg is None:
            return None
        key = (NT, 0, vq, reg, v_set)
        if not path.maps:
            return None
        Px = self._P_cache.get((NT, 0, vq))
        t1 = _perf()
        found = path.search(key, Px, gap, v0, a0, v_lp, a_l)
        if found is None:
            self.refused_key = key
            return None
        pm, out, th = found
        # Accepted: what begin() and the parametric path would have left.
        d.t0, d.v0, d.a0, d.gap0, d.v_l, d.a_l = t, v0, a0, gap, v_l, a_l
        d.leader, d.t_rem, d.v_set, d.prev = True, 0.0, v_set, None
        d.T_h, d.hs, d.tk, d.reach, d.h, d.t_end, d.uniform = NT, hs, tk, reach, h, t_end, uniform
        d.vq, d.n_track, d.fast_ok = vq, 0, False
        d.param_key = key
        d.stage = _GRID
        path.accept(pm, out, th, t, uniform, count)
        return _new(Steady, (pm, out, tk, hs, t, _perf() - t1))  # Steady(...) without its __new__'s frame
