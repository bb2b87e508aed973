"""The Intelligent Driver Model (Treiber, Hennecke and Helbing 2000).

    a = a_max [1 - (v / v0)^delta - (s*(v, dv) / s)^2]
    s*(v, dv) = s0 + v T + v dv / (2 sqrt(a_max b)),   dv = v - v_l

Commands acceleration (not clipped; violations are counted in the metrics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.drivers.params import ParamRange, check_ranges
from mpc_acc.controllers.options import Options, option

__all__ = ["IDMController", "IDMParams", "idm_accel", "idm_equilibrium_gap"]

_RANGES: dict[str, ParamRange] = {
    "v0": (0.0, 100.0, False),
    "T": (0.0, 10.0, False),
    "a_max": (0.0, 10.0, False),
    "b": (0.0, 15.0, False),
    "s0": (0.0, 100.0, True),
    "delta": (0.0, 20.0, False),
}


@dataclass(frozen=True)
class IDMParams(Options):
    """IDM parameters.

    Defaults as in Treiber, Hennecke, Helbing (2000), "Congested traffic
    states in empirical observations and microscopic simulations", Phys. Rev.
    E 62, Table I (v0 from the scenario's set speed).

    Attributes
    ----------
    v0 : float
        Desired speed [m/s], > 0.
    T : float
        Safe time headway [s], > 0.
    a_max : float
        Maximum acceleration [m/s^2], > 0.
    b : float
        Comfortable deceleration [m/s^2], > 0.
    s0 : float
        Jam distance [m], >= 0.
    delta : float
        Acceleration exponent, > 0.
    """

    v0: float = option(30.0, lo=0.0, hi=100.0, lo_open=True, doc="desired speed [m/s] (default: controller.v_set)")
    T: float = option(1.5, lo=0.0, hi=10.0, lo_open=True, doc="safe time headway [s]")
    a_max: float = option(1.0, lo=0.0, hi=10.0, lo_open=True, doc="maximum acceleration [m/s^2]")
    b: float = option(1.5, lo=0.0, hi=15.0, lo_open=True, doc="comfortable deceleration [m/s^2]")
    s0: float = option(2.0, lo=0.0, hi=100.0, doc="jam distance [m]")
    delta: float = option(4.0, lo=0.0, hi=20.0, lo_open=True, doc="acceleration exponent [-]")

    def __post_init__(self) -> None:
        check_ranges("IDM", vars(self), _RANGES)


def idm_accel(p: IDMParams, v: float, v_l: float, gap: float) -> float:
    """IDM acceleration; ``gap = inf`` gives the free-road term only."""
    free = 1.0 - (max(v, 0.0) / p.v0) ** p.delta
    if not math.isfinite(gap):
        return p.a_max * free
    s_star = p.s0 + max(0.0, v * p.T + v * (v - v_l) / (2.0 * math.sqrt(p.a_max * p.b)))
    return p.a_max * (free - (s_star / max(gap, 1e-3)) ** 2)


def idm_equilibrium_gap(p: IDMParams, v: float) -> float:
    """The steady-state gap at speed ``v`` < v0: ``(s0 + v T) / sqrt(1 - (v / v0)^delta)``."""
    return (p.s0 + v * p.T) / math.sqrt(1.0 - (v / p.v0) ** p.delta)


class IDMController(Controller):
    """IDM as a controller; ``config.options`` holds :class:`IDMParams` fields (``v0`` defaults to ``config.v_set``)."""

    Options = IDMParams

    name = "idm"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        p = IDMParams.from_mapping(config.options, owner=self.name, defaults={"v0": config.v_set})
        self.params = p

    def reset(self, obs: Observation) -> None:
        """IDM has no memory."""

    def step(self, obs: Observation) -> Command:
        """The IDM acceleration (free road without a usable leader)."""
        gap = obs.gap if obs.has_leader and obs.gap <= self.config.detection_range else math.inf
        mode = "follow" if math.isfinite(gap) else "cruise"
        return Command(accel=idm_accel(self.params, obs.v, obs.v_l, gap), mode=mode)
