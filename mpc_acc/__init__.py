"""mpc-acc: adaptive cruise control on the minimum-jerk driver model.

Two halves, one import each::

    import mpc_acc as acc

    # the approach problem of Hiraoka et al. (2005): closed form and collocation
    ap = acc.load_approach("paper_approach")          # a shipped problem, or a path
    cf = acc.solve_closed_form(ap)                     # the quintic of Eq. 14
    col = acc.solve_collocation(ap)                    # CasADi direct collocation

    # the closed loop: a scenario, a controller, a run
    sc = acc.load_scenario("leader_brake")
    res = acc.simulate(sc, "mpc-qp")                   # SimResult; res.to_dict() for JSON
    pl = acc.simulate_platoon(acc.load_platoon("stop_and_go", ["platoon.size=8"]))  # PlatoonResult

Layers: :mod:`mpc_acc.approach` (problem, closed form, collocation, verify),
:mod:`mpc_acc.controllers` (the ACC laws and driver models behind one
interface), :mod:`mpc_acc.closedloop` (leaders, plant, sensor, scenario,
simulation, metrics), :mod:`mpc_acc.tools` (bench, stress, fuzz, reproduce,
compare), :mod:`mpc_acc.cli`. Names are imported on first use, so ``import
mpc_acc`` does not load CasADi.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from mpc_acc.errors import InputError, MpcAccError, OptionError, ParameterError, ProblemError, SolverError

if TYPE_CHECKING:
    from mpc_acc.approach.closed_form import P_MONOTONE, P_STAR, ClosedForm, solve_closed_form
    from mpc_acc.approach.collocation import CollocationResult, CollocationSettings, solve_collocation
    from mpc_acc.approach.problem import Approach, load_approach
    from mpc_acc.approach.trajectory import Trajectory
    from mpc_acc.approach.verify import verify
    from mpc_acc.catalog import resolve, shipped
    from mpc_acc.closedloop.platoon import Platoon, PlatoonResult, load_platoon, simulate_platoon
    from mpc_acc.closedloop.scenario import Scenario, load_scenario
    from mpc_acc.closedloop.simulation import SimResult, simulate
    from mpc_acc.controllers import controller_names, make_controller
    from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
    from mpc_acc.controllers.options import Options
    from mpc_acc.limits import PROFILES, LimitProfile, get_profile

__version__ = "0.1.0"

_LAZY: dict[str, str] = {
    # the approach problem
    "Approach": "mpc_acc.approach.problem",
    "load_approach": "mpc_acc.approach.problem",
    "ClosedForm": "mpc_acc.approach.closed_form",
    "P_MONOTONE": "mpc_acc.approach.closed_form",
    "P_STAR": "mpc_acc.approach.closed_form",
    "solve_closed_form": "mpc_acc.approach.closed_form",
    "CollocationResult": "mpc_acc.approach.collocation",
    "CollocationSettings": "mpc_acc.approach.collocation",
    "solve_collocation": "mpc_acc.approach.collocation",
    "Trajectory": "mpc_acc.approach.trajectory",
    "verify": "mpc_acc.approach.verify",
    # limits and shipped problems
    "LimitProfile": "mpc_acc.limits",
    "PROFILES": "mpc_acc.limits",
    "get_profile": "mpc_acc.limits",
    "resolve": "mpc_acc.catalog",
    "shipped": "mpc_acc.catalog",
    # controllers
    "Command": "mpc_acc.controllers.base",
    "Controller": "mpc_acc.controllers.base",
    "ControllerConfig": "mpc_acc.controllers.base",
    "Observation": "mpc_acc.controllers.base",
    "Options": "mpc_acc.controllers.options",
    "controller_names": "mpc_acc.controllers",
    "make_controller": "mpc_acc.controllers",
    # the closed loop
    "Scenario": "mpc_acc.closedloop.scenario",
    "load_scenario": "mpc_acc.closedloop.scenario",
    "SimResult": "mpc_acc.closedloop.simulation",
    "simulate": "mpc_acc.closedloop.simulation",
    "Platoon": "mpc_acc.closedloop.platoon",
    "PlatoonResult": "mpc_acc.closedloop.platoon",
    "load_platoon": "mpc_acc.closedloop.platoon",
    "simulate_platoon": "mpc_acc.closedloop.platoon",
}
"""Public name -> the module that defines it (imported on first access)."""

__all__ = [
    "PROFILES",
    "P_MONOTONE",
    "P_STAR",
    "Approach",
    "ClosedForm",
    "CollocationResult",
    "CollocationSettings",
    "Command",
    "Controller",
    "ControllerConfig",
    "InputError",
    "LimitProfile",
    "MpcAccError",
    "Observation",
    "OptionError",
    "Options",
    "ParameterError",
    "Platoon",
    "PlatoonResult",
    "ProblemError",
    "Scenario",
    "SimResult",
    "SolverError",
    "Trajectory",
    "__version__",
    "controller_names",
    "get_profile",
    "load_approach",
    "load_platoon",
    "load_scenario",
    "make_controller",
    "resolve",
    "shipped",
    "simulate",
    "simulate_platoon",
    "solve_closed_form",
    "solve_collocation",
    "verify",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mpc_acc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
