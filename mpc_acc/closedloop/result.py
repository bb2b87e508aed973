"""The result of a closed-loop run: :class:`SimResult`, its arrays, metrics and solver statistics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.approach.headway import target_headway
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.controllers.base import ControllerConfig

__all__ = ["MAX_FAILURE_SHARE", "SimResult", "proper_headway"]

FloatArray = npt.NDArray[np.float64]

MAX_FAILURE_SHARE = 0.01
"""Largest share of a run's steps on which the controller's solver may fail for the run to count as its own.

A failed step is handled (the controller commands its certified fallback: the
last plan shifted, or the bounded braking law), so a few are not an error; but
beyond 1 % the run shows the fallback more than the controller, and
``mpc-acc simulate`` exits with status 3 (inside the envelope the aim is at most
1 failure in 10^4 steps for mpc-qp). Deadline misses are not failures: the
solver was stopped on time, by design."""


def proper_headway(config: ControllerConfig, v: FloatArray, v_l: FloatArray) -> FloatArray:
    """The proper headway S of Eq. 12 for arrays of speeds [m].

    Parameters
    ----------
    config : ControllerConfig
        Supplies ``P`` [m], ``tau_d`` [s], ``d`` and ``d_l`` [m/s^2].
    v, v_l : ndarray
        Follower and leader speeds [m/s].

    Returns
    -------
    ndarray
        ``P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)``.
    """
    c = config
    return target_headway(v, v_l, c.P, c.tau_d, c.d, c.d_l)


@dataclass(frozen=True)
class SimResult:
    """A closed-loop run, sampled at every control step.

    Built once, at the end of :func:`~mpc_acc.closedloop.simulation.simulate`,
    with its metrics and solver statistics.

    Attributes
    ----------
    scenario : Scenario
        What was run.
    controller : str
        Controller name.
    t, x, v, a : ndarray
        Time [s] and follower position, speed, acceleration at each step start.
    gap, x_l, v_l, a_l : ndarray
        Headway [m] and leader position, speed, acceleration.
    jerk_cmd : ndarray
        Commanded jerk over each step [m/s^3] (``nan`` for acceleration commands).
    accel_cmd : ndarray
        Commanded acceleration: for jerk commands, the acceleration the command
        reaches at the end of the step [m/s^2].
    step_time : ndarray
        Wall time of each controller step [s].
    modes : tuple of str
        Controller mode at each step (a collision's sample, the arrays' last, has none).
    collision : bool
        Whether the gap reached zero (the run stops there; that sample is the arrays' last).
    collision_time : float or None
        When it did [s].
    metrics : dict
        Safety and comfort metrics (:func:`mpc_acc.closedloop.metrics.compute_metrics`).
    solver : dict
        Solver statistics (:func:`~mpc_acc.closedloop.metrics.solver_stats`: counters,
        median, p95, p99, p99.9 and max step time, the steps over the step budget), the held/lost
        leader steps, and ``statuses``: how many steps reported each solver
        status (for mpc-qp the path that answered: ``"solved (closed form)"``,
        ``"solved (parametric KKT)"``, ``"solved (banded KKT)"``,
        ``"solved (cached KKT)"``, ``"solved"`` for OSQP); with sensor faults,
        ``sensor_faults``: the corrupted steps by kind.
    notes : tuple of str
        What the loader repaired, collisions, and similar remarks.
    """

    scenario: Scenario
    controller: str
    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    gap: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    jerk_cmd: FloatArray
    accel_cmd: FloatArray
    step_time: FloatArray
    modes: tuple[str, ...]
    collision: bool
    collision_time: float | None
    metrics: dict[str, Any] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def target_gap(self) -> FloatArray:
        """The proper headway S of Eq. 12 at each step [m]."""
        return proper_headway(self.scenario.config, self.v, self.v_l)

    def columns(self) -> dict[str, FloatArray]:
        """Named columns for CSV output."""
        return {
            "t_s": self.t, "x_m": self.x, "v_mps": self.v, "a_mps2": self.a, "gap_m": self.gap,
            "target_gap_m": self.target_gap(), "x_leader_m": self.x_l, "v_leader_mps": self.v_l,
            "a_leader_mps2": self.a_l, "jerk_cmd_mps3": np.nan_to_num(self.jerk_cmd),
            "accel_cmd_mps2": self.accel_cmd, "step_time_s": self.step_time,
        }

    def to_dict(self) -> dict[str, Any]:
        """The run's summary as plain JSON types (the object of ``mpc-acc simulate --json``).

        Returns
        -------
        dict
            ``scenario``, ``controller``, ``steps`` (controller steps; a collision's
            sample is one more), ``dt`` [s], ``duration`` [s],
            ``collision``, ``collision_time`` [s], ``metrics``, ``solver``, ``solver_ok``
            (:attr:`solver_ok`), ``notes``
            (not the arrays: :meth:`columns` has those).
        """
        return {
            "scenario": self.scenario.name, "controller": self.controller, "steps": len(self.modes),
            "dt": self.scenario.dt, "duration": self._duration(),
            "collision": self.collision, "collision_time": self.collision_time,
            "metrics": self.metrics, "solver": self.solver, "solver_ok": self.solver_ok, "notes": list(self.notes),
        }

    @property
    def solver_ok(self) -> bool:
        """Whether the solver failed on at most :data:`MAX_FAILURE_SHARE` of the steps."""
        steps = int(self.solver.get("steps", 0))
        return int(self.solver.get("failures", 0)) <= MAX_FAILURE_SHARE * steps

    def _duration(self) -> float:
        """How long the run lasted [s]: to the collision, or to the end of the last step."""
        if self.collision_time is not None:
            return float(self.collision_time)
        return float(self.t[-1] + self.scenario.dt) if self.t.size else 0.0

    def summary(self) -> dict[str, Any]:
        """Alias of :meth:`to_dict` (the CLI's name)."""
        return self.to_dict()
