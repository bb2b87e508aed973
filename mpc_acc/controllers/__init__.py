"""Controllers behind one interface, and a registry by name.

========== =====================================================================
name       what
========== =====================================================================
minjerk    the minimum-jerk driver model: Eq. 14's approach, minimum-jerk following
mpc-qp     receding-horizon minimum-jerk QP (OSQP directly, or any qpsolvers backend)
mpc-nlp    the same problem with the exact Eq. 12 headway, CasADi + IPOPT
gm         GM car following (Gazis, Herman, Rothery 1961), Eq. 1
helly      Helly (1959), Eq. 2
idm        Intelligent Driver Model (Treiber, Hennecke, Helbing 2000)
========== =====================================================================
"""

from __future__ import annotations

import importlib
from dataclasses import replace

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.options import Options
from mpc_acc.errors import OptionError, ParameterError

__all__ = [
    "DESCRIPTIONS",
    "REGISTRY",
    "Command",
    "Controller",
    "ControllerConfig",
    "Observation",
    "Options",
    "controller_class",
    "controller_names",
    "make_controller",
    "options_class",
    "validate_solver",
    "without_time_budget",
]

REGISTRY: dict[str, str] = {
    "minjerk": "mpc_acc.controllers.drivers.minjerk:MinJerkController",
    "mpc-qp": "mpc_acc.controllers.mpc_qp.controller:MpcQpController",
    "mpc-nlp": "mpc_acc.controllers.mpc_nlp.controller:MpcNlpController",
    "gm": "mpc_acc.controllers.drivers.gm:GMController",
    "helly": "mpc_acc.controllers.drivers.helly:HellyController",
    "idm": "mpc_acc.controllers.drivers.idm:IDMController",
}
"""Controller name -> ``module:class`` (imported on first use)."""

DESCRIPTIONS: dict[str, str] = {
    "minjerk": "the minimum-jerk driver model: Eq. 14's approach, minimum-jerk following",
    "mpc-qp": "receding-horizon minimum-jerk QP (OSQP directly, or any qpsolvers backend); shielded",
    "mpc-nlp": "the same problem with the exact Eq. 12 headway, CasADi + IPOPT; shielded",
    "gm": "GM car following (Gazis, Herman, Rothery 1961), Eq. 1",
    "helly": "Helly (1959), Eq. 2",
    "idm": "Intelligent Driver Model (Treiber, Hennecke, Helbing 2000)",
}
"""Controller name -> one line (``mpc-acc list``)."""

DEFAULT_SOLVER = {"mpc-qp": "ipm", "mpc-nlp": "ipopt"}


def controller_names() -> list[str]:
    """Registered controller names."""
    return list(REGISTRY)


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name`` (imported on first use).

    Raises
    ------
    ParameterError
        If no controller has that name.
    """
    if name not in REGISTRY:
        raise ParameterError(f"unknown controller {name!r} (known: {', '.join(REGISTRY)})")
    module, cls = REGISTRY[name].split(":")
    return getattr(importlib.import_module(module), cls)


def options_class(name: str) -> type[Options]:
    """The typed options class of the controller registered as ``name``."""
    return controller_class(name).Options


def qp_solver_names() -> list[str]:
    """QP backends mpc-qp accepts: ``ipm`` (built in), ``osqp`` (direct) and every installed qpsolvers backend."""
    import qpsolvers

    return ["ipm", "osqp", *("osqp-qpsolvers" if s == "osqp" else s for s in sorted(qpsolvers.available_solvers))]


def validate_solver(controller: str, solver: str) -> str:
    """The solver name to use for ``controller`` (``""`` picks its default).

    Raises
    ------
    ParameterError
        If the solver is not available for that controller.
    """
    if controller not in REGISTRY:
        raise ParameterError(f"unknown controller {controller!r} (known: {', '.join(REGISTRY)})")
    default = DEFAULT_SOLVER.get(controller, "none")
    name = solver or default
    if controller == "mpc-qp":
        import qpsolvers

        # "ipm" is the built-in banded interior point (the default), "osqp" OSQP used
        # directly (both after the exact direct paths); "osqp-qpsolvers" (or
        # "qpsolvers:osqp") is OSQP through qpsolvers; any other qpsolvers backend by its
        # own name (solved cold, alone).
        if name in ("ipm", "osqp"):
            return name
        bare = name.removeprefix("qpsolvers:").removesuffix("-qpsolvers")
        if bare in qpsolvers.available_solvers:
            return "osqp-qpsolvers" if bare == "osqp" else bare
        raise ParameterError(
            f"solver {solver!r} is not available for mpc-qp (available: ipm, osqp, "
            + ", ".join(sorted(qpsolvers.available_solvers)) + ")"
        )
    if name != default:
        raise ParameterError(f"controller {controller} takes solver {default!r}, not {solver!r}")
    return name


SHIELDED = ("mpc-qp", "mpc-nlp")
"""Controllers wrapped in the safety shield by default (``options["shield"] = False`` turns it off)."""


def without_time_budget(name: str, config: ControllerConfig) -> ControllerConfig:
    """``config`` with no step time budget for controller ``name``, unless it sets one itself.

    The MPCs' budget (``step_budget``) makes a step's answer depend on the machine's
    load (a deadline miss commands the fallback); offline studies that must be
    bit-reproducible (the regression harness, ``mpc-acc sweep``) run without it.
    Controllers without a budget get ``config`` back unchanged.
    """
    if "step_budget" not in options_class(name).field_types() or "step_budget" in config.options:
        return config
    return replace(config, options={**config.options, "step_budget": 0.0})


def make_controller(name: str, config: ControllerConfig) -> Controller:
    """Build the controller registered as ``name``.

    The MPC laws come wrapped in :class:`~mpc_acc.controllers.safety.SafetyShield`
    (the braking certificate and emergency mode) unless ``config.options["shield"]``
    is false; ``options["shield"]`` may also be a
    :class:`~mpc_acc.controllers.safety.ShieldConfig`. With an actuator lag
    (``config.actuator_lag > 0``) the MPC laws are built with
    :func:`~mpc_acc.controllers.lag.lagged_limits` and wrapped, outermost, in
    :class:`~mpc_acc.controllers.lag.LagCompensation`; the driver models are
    never wrapped.
    """
    from mpc_acc.controllers.lag import LagCompensation, lagged_limits
    from mpc_acc.controllers.safety import SafetyShield, ShieldConfig

    shield = config.options.get("shield", name in SHIELDED)
    if not isinstance(shield, bool | ShieldConfig) and shield is not None:
        raise OptionError("controller.options.shield", shield, "true, false or a ShieldConfig",
                          reason=f"wrong type for {name}")
    lag = config.actuator_lag if name in SHIELDED else 0.0
    if lag > 0.0:
        config = replace(config, limits=lagged_limits(config.limits, lag, config.dt))
    ctrl = controller_class(name)(config)
    if shield is not False and shield is not None:
        ctrl = SafetyShield(ctrl, shield if isinstance(shield, ShieldConfig) else None)
    return LagCompensation(ctrl, lag) if lag > 0.0 else ctrl
