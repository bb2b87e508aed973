"""The Helly car-following model (Helly 1959), Eq. 2 of Hiraoka et al.

    a(t + tau_d) = c1 (v_l(t) - v(t)) + c2 ((x_l(t) - x(t)) - D(t + tau_d))
    D(t + tau_d) = alpha + beta v(t) + gamma a(t)

Commands acceleration; not clipped to the limit profile (violations are
counted in the metrics).
"""

from __future__ import annotations

from dataclasses import dataclass

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.drivers.delay import DelayBuffer
from mpc_acc.controllers.drivers.params import ParamRange, check_ranges
from mpc_acc.controllers.options import Options, option

__all__ = ["HellyController", "HellyParams", "helly_accel"]

_RANGES: dict[str, ParamRange] = {
    "c1": (0.0, 10.0, True),
    "c2": (0.0, 10.0, True),
    "alpha": (0.0, 100.0, True),
    "beta": (0.0, 10.0, True),
    "gamma": (-10.0, 10.0, True),
    "tau_d": (0.0, 5.0, True),
}


@dataclass(frozen=True)
class HellyParams(Options):
    """Parameters of the Helly model.

    Source: W. Helly (1959), "Simulation of bottlenecks in single lane traffic
    flow", Proc. Symp. Theory of Traffic Flow, pp. 207-238; the gains
    c1 = 0.5 1/s and c2 = 0.125 1/s^2 are the values usually quoted from it.
    The desired headway D defaults to the paper's proper headway with
    d = d_l: alpha = P = 6 m, beta = tau_d = 1 s, gamma = 0.

    Attributes
    ----------
    c1 : float
        Relative-speed gain [1/s], >= 0.
    c2 : float
        Headway gain [1/s^2], >= 0.
    alpha : float
        Desired headway at standstill [m], >= 0.
    beta : float
        Desired time headway [s], >= 0.
    gamma : float
        Acceleration term of D [s^2].
    tau_d : float
        Reaction delay [s], in [0, 5].
    """

    c1: float = option(0.5, lo=0.0, hi=10.0, doc="relative-speed gain [1/s]")
    c2: float = option(0.125, lo=0.0, hi=10.0, doc="headway gain [1/s^2]")
    alpha: float = option(6.0, lo=0.0, hi=100.0, doc="desired headway at standstill [m] (default: driver.P)")
    beta: float = option(1.0, lo=0.0, hi=10.0, doc="desired time headway [s] (default: driver.tau_d)")
    gamma: float = option(0.0, lo=-10.0, hi=10.0, doc="acceleration term of the desired headway [s^2]")
    tau_d: float = option(0.249, lo=0.0, hi=5.0, doc="reaction delay [s] (default in a scenario: driver.tau_d)")

    def __post_init__(self) -> None:
        check_ranges("Helly", vars(self), _RANGES)


def helly_accel(p: HellyParams, v: float, a: float, v_l: float, gap: float) -> float:
    """The Helly model's acceleration."""
    return p.c1 * (v_l - v) + p.c2 * (gap - (p.alpha + p.beta * v + p.gamma * a))


class HellyController(Controller):
    """Helly model as a controller; ``config.options`` holds :class:`HellyParams` fields.

    ``alpha`` and ``beta`` default to ``config.P`` and ``config.tau_d``.
    """

    Options = HellyParams

    name = "helly"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        p = HellyParams.from_mapping(config.options, owner=self.name,
                                     defaults={"alpha": config.P, "beta": config.tau_d})
        self.params = p
        self.delay = DelayBuffer(p.tau_d, config.dt)

    def reset(self, obs: Observation) -> None:
        """Fill the delay buffer with the initial acceleration."""
        self.delay.reset(obs.a)

    def step(self, obs: Observation) -> Command:
        """The delayed Helly acceleration (0 without a usable leader)."""
        now = helly_accel(self.params, obs.v, obs.a, obs.v_l, obs.gap) if obs.has_leader else 0.0
        return Command(accel=self.delay.push(now), mode="follow" if obs.has_leader else "free")
