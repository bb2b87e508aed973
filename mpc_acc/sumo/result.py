"""The result of a SUMO co-simulation: one record per vehicle, the totals and the loop's timing."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from mpc_acc.io import atomic_write

__all__ = ["SumoResult", "VehicleRun"]

FloatArray = npt.NDArray[np.float64]
_SUMMARY_KEYS = ("collisions", "min_gap", "rms_jerk", "max_abs_jerk", "limit_violations")


def _finite_or_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@dataclass(frozen=True)
class VehicleRun:
    """One vehicle of the run, sampled at every step it was on the road.

    Attributes
    ----------
    id, vtype : str
        SUMO's vehicle id and vType.
    controller : str
        The registry name of the library controller that drove it, ``trace:<profile>``
        for a replayed leader, ``sumo:<model>`` for a vehicle SUMO drove.
    t : ndarray
        Time [s] (0 at the first step of the run).
    x : ndarray
        Distance driven since departure [m].
    v, a : ndarray
        Speed [m/s] and acceleration [m/s^2]: the library's plant for its vehicles (exact),
        SUMO's ``getSpeed`` / ``getAcceleration`` for the others.
    gap : ndarray
        Bumper-to-bumper gap to the vehicle ahead [m] (``inf``: none within the look-ahead).
    v_l, a_l : ndarray
        Speed and acceleration of the vehicle ahead (NaN: none).
    jerk_cmd, accel_cmd : ndarray
        Commanded jerk [m/s^3] (NaN for acceleration commands and SUMO's vehicles) and acceleration.
    pos : ndarray
        Position along the ring [m] (a ring), else ``x``.
    collisions : int
        SUMO's collisions in which this vehicle ran into the one ahead.
    emergency_brakes : int
        Steps of emergency braking: the shield's emergency mode for the library's vehicles,
        a deceleration beyond the vType's ``decel`` for SUMO's.
    metrics : dict
        :func:`~mpc_acc.closedloop.metrics.compute_metrics` of the vehicle (as in ``simulate``).
    solver : dict
        :func:`~mpc_acc.closedloop.metrics.solver_stats` (the library's vehicles; else empty).
    """

    id: str
    vtype: str
    controller: str
    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    gap: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    jerk_cmd: FloatArray
    accel_cmd: FloatArray
    pos: FloatArray
    collisions: int
    emergency_brakes: int
    metrics: dict[str, Any]
    solver: dict[str, Any] = field(default_factory=dict)

    @property
    def library(self) -> bool:
        """Whether a library controller drove it."""
        return not self.controller.startswith(("sumo:", "trace:"))

    def summary(self) -> dict[str, Any]:
        """The vehicle's entry of ``mpc-acc sumo --json``."""
        m = self.metrics
        out: dict[str, Any] = {"id": self.id, "controller": self.controller, "vtype": self.vtype,
                               "steps": int(self.t.size)}
        out.update({k: m.get(k) for k in _SUMMARY_KEYS})
        out["collisions"] = self.collisions
        out["emergency_brakes"] = self.emergency_brakes
        out["mean_speed"] = float(np.mean(self.v)) if self.v.size else None
        return _finite_or_none(out)


@dataclass(frozen=True)
class SumoResult:
    """A co-simulation run.

    Attributes
    ----------
    name : str
        The scenario.
    backend : str
        ``libsumo`` or ``traci``.
    dt : float
        Step [s].
    steps : int
        Steps run.
    vehicles : list of VehicleRun
        Every vehicle that was on the road, in order of departure.
    totals : dict
        ``collisions`` (SUMO's collision events), ``library_collisions`` (those of which
        a library vehicle was the collider), ``emergency_brakes``, ``mean_speed`` [m/s],
        ``speed_variance`` [m^2/s^2] (every vehicle and step after the warm-up),
        ``throughput`` [veh/h] (crossings of the detector point after the warm-up),
        ``vehicles``, ``library_vehicles``.
    timing : dict
        Wall time [s] of the run and per step [us]: ``controller_us`` (the controllers'
        ``step``), ``sumo_step_us`` (``simulationStep``), ``overhead_us`` (everything but the
        controllers: SUMO's step, the reads and writes, the plants, the records) and
        ``overhead_per_vehicle_us`` (the overhead beyond SUMO's step per vehicle on the road).
    """

    name: str
    backend: str
    dt: float
    steps: int
    vehicles: list[VehicleRun]
    totals: dict[str, Any]
    timing: dict[str, float]

    def vehicle(self, vid: str) -> VehicleRun:
        """The record of vehicle ``vid``."""
        for run in self.vehicles:
            if run.id == vid:
                return run
        raise KeyError(vid)

    def to_dict(self) -> dict[str, Any]:
        """The object of ``mpc-acc sumo --json``: ``vehicles`` (a list) and ``totals``, plus the run's frame."""
        return {"scenario": self.name, "backend": self.backend, "dt": self.dt, "steps": self.steps,
                "vehicles": [v.summary() for v in self.vehicles], "totals": _finite_or_none(dict(self.totals)),
                "timing": self.timing}

    def write_csv(self, path: str | Path) -> Path:
        """Every vehicle at every step, one row each (``t_s, id, x_m, v_mps, ...``)."""
        cols = ("t", "x", "v", "a", "gap", "v_l", "a_l", "jerk_cmd", "accel_cmd", "pos")
        head = ["t_s", "id", "controller", "x_m", "v_mps", "a_mps2", "gap_m", "v_leader_mps", "a_leader_mps2",
                "jerk_cmd_mps3", "accel_cmd_mps2", "pos_m"]

        def writer(fh: IO[Any]) -> None:
            w = csv.writer(fh)
            w.writerow(head)
            for run in self.vehicles:
                arrays = [getattr(run, c) for c in cols]
                for k in range(run.t.size):
                    vals = [f"{arr[k]:.10g}" for arr in arrays]
                    w.writerow([vals[0], run.id, run.controller, *vals[1:]])

        return atomic_write(path, writer)
