"""The GM car-following model (Gazis, Herman and Rothery 1961), Eq. 1 of Hiraoka et al.

    a(t + tau_d) = c v(t)^m (v_l(t) - v(t)) / (x_l(t) - x(t))^l

Commands acceleration. Not clipped to the limit profile (it is a driver
model, not an ACC law); the run's metrics count its violations.
"""

from __future__ import annotations

from dataclasses import dataclass

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.drivers.delay import DelayBuffer
from mpc_acc.controllers.drivers.params import ParamRange, check_ranges
from mpc_acc.controllers.options import Options, option
from mpc_acc.errors import ParameterError

__all__ = ["GMController", "GMParams", "gm_accel"]

_RANGES: dict[str, ParamRange] = {
    "c": (0.0, 100.0, True),  # c = 0 is refused separately (its message says "> 0")
    "l": (0.0, 3.0, True),
    "m": (0.0, 3.0, True),
    "tau_d": (0.0, 5.0, True),
}


@dataclass(frozen=True)
class GMParams(Options):
    """Parameters of the GM model.

    Defaults are those Hiraoka et al. (2005) used for their driving-simulator
    comparison (Figs. 6-8). Source of the model: Gazis, Herman, Rothery (1961),
    "Nonlinear follow-the-leader models of traffic flow", Oper. Res. 9(4).

    Attributes
    ----------
    c : float
        Sensitivity [m^(l-m) s^(m-1)], > 0.
    l : float
        Headway exponent, in [0, 3]; l = 1 makes the invariant logarithmic.
    m : float
        Speed exponent, in [0, 3].
    tau_d : float
        Reaction delay [s], in [0, 5].
    """

    c: float = option(0.9, lo=0.0, hi=100.0, lo_open=True, doc="sensitivity [m^(l-m) s^(m-1)]")
    l: float = option(1.1, lo=0.0, hi=3.0, doc="headway exponent [-]")  # noqa: E741 - the model's own symbol
    m: float = option(1.0, lo=0.0, hi=3.0, doc="speed exponent [-]")
    tau_d: float = option(0.249, lo=0.0, hi=5.0, doc="reaction delay [s] (default in a scenario: driver.tau_d)")

    def __post_init__(self) -> None:
        check_ranges("GM", vars(self), _RANGES)
        if self.c == 0.0:
            raise ParameterError("GM parameter c = 0 out of range (allowed: > 0)")


def gm_accel(p: GMParams, v: float, v_l: float, gap: float) -> float:
    """The GM model's acceleration for speed ``v``, leader speed ``v_l`` and headway ``gap`` (> 0)."""
    return p.c * max(v, 0.0) ** p.m * (v_l - v) / max(gap, 1e-3) ** p.l


class GMController(Controller):
    """GM model as a controller; ``config.options`` holds :class:`GMParams` fields (``c``, ``l``, ``m``, ``tau_d``)."""

    Options = GMParams

    name = "gm"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        p = GMParams.from_mapping(config.options, owner=self.name)
        self.params = p
        self.delay = DelayBuffer(p.tau_d, config.dt)

    def reset(self, obs: Observation) -> None:
        """Fill the delay buffer with the initial acceleration."""
        self.delay.reset(obs.a)

    def step(self, obs: Observation) -> Command:
        """The delayed GM acceleration (0 without a usable leader)."""
        now = gm_accel(self.params, obs.v, obs.v_l, obs.gap) if obs.has_leader else 0.0
        return Command(accel=self.delay.push(now), mode="follow" if obs.has_leader else "free")
