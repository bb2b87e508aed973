"""The closed loop: leaders, the follower plant, the sensor, scenarios, the simulation and its metrics.

============== ===================================================================
module         what
============== ===================================================================
``leaders``    the vehicle ahead: analytic profiles and recorded traces
``plant``      the follower, an exactly integrated triple integrator (:class:`Follower`)
``sensor``     each step's observation, true and as the controller gets it (:class:`Sensor`)
``faults``     sensor fault models for tests and stress runs
``scenario``   a run's definition, from a TOML file (:func:`load_scenario`)
``simulation`` the loop (:func:`simulate`)
``platoon``    a string of followers (:func:`simulate_platoon`), reusing the loop
``string_ratios`` time-domain string-stability ratios of a platoon run
``result``     :class:`SimResult`
``metrics``    safety and comfort metrics, solver statistics
============== ===================================================================

Data flows one way: ``simulation`` uses all the others, ``result`` and
``metrics`` use no other module of the loop.  The names below are imported
on first use, so ``import mpc_acc.closedloop`` is cheap and never loads a solver::

    from mpc_acc.closedloop import load_scenario, simulate
    res = simulate(load_scenario("leader_brake"))
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mpc_acc.closedloop.faults import FAULT_KINDS, RandomFaults, ScheduledFaults, SensorFaults
    from mpc_acc.closedloop.leaders import (
        BrakingLeader,
        ConstantSpeedLeader,
        CutInLeader,
        Leader,
        PiecewiseAccelLeader,
        SineLeader,
        StopAndGoLeader,
        Trace,
        TraceLeader,
        load_trace,
        trace_names,
    )
    from mpc_acc.closedloop.metrics import compute_metrics, solver_stats
    from mpc_acc.closedloop.plant import Follower, FollowerState
    from mpc_acc.closedloop.platoon import Platoon, PlatoonResult, load_platoon, simulate_platoon
    from mpc_acc.closedloop.result import SimResult
    from mpc_acc.closedloop.scenario import Scenario, load_scenario, scenario_from_dict
    from mpc_acc.closedloop.sensor import Sensor
    from mpc_acc.closedloop.simulation import simulate

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("FAULT_KINDS", "RandomFaults", "ScheduledFaults", "SensorFaults"), "faults"),
    **dict.fromkeys(("BrakingLeader", "ConstantSpeedLeader", "CutInLeader", "Leader", "PiecewiseAccelLeader",
                     "SineLeader", "StopAndGoLeader", "Trace", "TraceLeader", "load_trace", "trace_names"),
                    "leaders"),
    **dict.fromkeys(("compute_metrics", "solver_stats"), "metrics"),
    **dict.fromkeys(("Follower", "FollowerState"), "plant"),
    **dict.fromkeys(("Platoon", "PlatoonResult", "load_platoon", "simulate_platoon"), "platoon"),
    "SimResult": "result",
    **dict.fromkeys(("Scenario", "load_scenario", "scenario_from_dict"), "scenario"),
    "Sensor": "sensor",
    "simulate": "simulation",
}
"""Public name -> the module of this package that defines it."""

__all__ = [
    "FAULT_KINDS",
    "BrakingLeader",
    "ConstantSpeedLeader",
    "CutInLeader",
    "Follower",
    "FollowerState",
    "Leader",
    "PiecewiseAccelLeader",
    "Platoon",
    "PlatoonResult",
    "RandomFaults",
    "Scenario",
    "ScheduledFaults",
    "Sensor",
    "SensorFaults",
    "SimResult",
    "SineLeader",
    "StopAndGoLeader",
    "Trace",
    "TraceLeader",
    "compute_metrics",
    "load_platoon",
    "load_scenario",
    "load_trace",
    "scenario_from_dict",
    "simulate",
    "simulate_platoon",
    "solver_stats",
    "trace_names",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:  # also lets ``from mpc_acc.closedloop import leaders`` import the subpackage
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # once imported, a plain module attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
