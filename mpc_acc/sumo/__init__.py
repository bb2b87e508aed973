"""SUMO co-simulation: the library's controllers drive vehicles of a SUMO traffic simulation.

An optional layer (``pip install 'mpc-acc[sumo]'``) below the closed loop:
it uses the controllers, the plant and the metrics of :mod:`mpc_acc.closedloop`
and is used only by the command line and the scripts.  Importing it loads no
SUMO module; a run without the extra raises
:class:`~mpc_acc.sumo.backend.SumoMissingError` (one line, exit status 2 from
``mpc-acc sumo``)::

    from mpc_acc.sumo import load_sumo_scenario, run_sumo
    res = run_sumo(load_sumo_scenario("straight_udds"))
    res.vehicle("f1").metrics["min_gap"], res.totals["collisions"]

============ ==================================================================
module       what
============ ==================================================================
``backend``  libsumo or TraCI, the SUMO programs, the missing-extra error
``network``  the generated roads (straight, ring) through netconvert
``routes``   route files of the generated roads
``scenario`` a scenario file's ``[sumo]`` section (:func:`load_sumo_scenario`)
``bridge``   the co-simulation loop (:func:`run_sumo`)
``result``   :class:`SumoResult`, :class:`VehicleRun`
``compare``  SUMO's car-following models against the library's controllers
``plotting`` the time-space diagram
``command``  ``mpc-acc sumo``
============ ==================================================================
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mpc_acc.sumo.backend import SumoMissingError
    from mpc_acc.sumo.bridge import run_sumo
    from mpc_acc.sumo.result import SumoResult, VehicleRun
    from mpc_acc.sumo.scenario import SumoScenario, load_sumo_scenario, sumo_scenario_names

_EXPORTS = {
    "SumoMissingError": "backend",
    "run_sumo": "bridge",
    "SumoResult": "result",
    "VehicleRun": "result",
    "SumoScenario": "scenario",
    "load_sumo_scenario": "scenario",
    "sumo_scenario_names": "scenario",
}

__all__ = ["SumoMissingError", "SumoResult", "SumoScenario", "VehicleRun", "load_sumo_scenario", "run_sumo",
           "sumo_scenario_names"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
