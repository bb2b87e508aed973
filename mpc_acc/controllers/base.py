"""The controller interface shared by every ACC law and driver model.

A controller is reset once with the first observation, then called every
control step with the newest observation and returns a :class:`Command`::

    ctrl = make_controller("mpc-qp", config)
    ctrl.reset(obs0)
    cmd = ctrl.step(obs)          # jerk (or acceleration) held over dt
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

from mpc_acc.approach.headway import target_headway
from mpc_acc.constants import MAX_ACTUATOR_LAG
from mpc_acc.controllers.options import Options as _Options
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES, LimitProfile

__all__ = ["Command", "Controller", "ControllerConfig", "Observation"]


@dataclass(frozen=True)
class Observation:
    """What the follower knows at one control step (SI units).

    Attributes
    ----------
    t : float
        Time [s].
    v, a : float
        Follower speed [m/s] and acceleration [m/s^2].
    gap : float
        Headway to the vehicle ahead [m]; ``math.inf`` when no vehicle is
        detected (free road) and ``nan`` when the sensor gives nothing.
    v_l, a_l : float
        Speed [m/s] and acceleration [m/s^2] of the vehicle ahead (ignored
        when ``gap`` is not finite).
    a_cmd : float
        The acceleration the actuator is commanded to at ``t`` [m/s^2] (the
        plant's :attr:`~mpc_acc.closedloop.plant.Follower.commanded_accel`);
        ``nan`` when unknown. Without actuator lag it equals ``a``; with lag
        the realised ``a`` follows it (:mod:`mpc_acc.controllers.lag`).
    """

    t: float
    v: float
    a: float
    gap: float
    v_l: float
    a_l: float
    a_cmd: float = math.nan

    @property
    def has_leader(self) -> bool:
        """Whether a vehicle ahead is detected with finite, usable values."""
        return math.isfinite(self.gap) and math.isfinite(self.v_l) and math.isfinite(self.a_l)


@dataclass(frozen=True)
class Command:
    """A controller's output for the next step.

    Exactly one of ``jerk`` and ``accel`` is set: MPC laws command jerk, car
    following models command acceleration.

    Attributes
    ----------
    jerk : float or None
        Jerk to hold over the step [m/s^3].
    accel : float or None
        Acceleration to command [m/s^2].
    mode : str
        ``"follow"``, ``"cruise"``, ``"fallback"``, ``"emergency"`` or a
        model-specific word.
    solver_ok : bool
        Whether the controller's solver (if any) succeeded this step.
    fallback : bool
        Whether a fallback produced this command.
    info : dict
        Extra per-step data (solver status, iterations, planned arrival, ...).
    """

    jerk: float | None = None
    accel: float | None = None
    mode: str = "follow"
    solver_ok: bool = True
    fallback: bool = False
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (self.jerk is None) == (self.accel is None):
            raise ValueError("exactly one of jerk and accel must be given")


@dataclass(frozen=True)
class ControllerConfig:
    """Settings every controller draws from (a scenario supplies them).

    Attributes
    ----------
    dt : float
        Control step [s].
    horizon : int
        Prediction horizon N [steps] (MPC laws).
    limits : LimitProfile
        ACC limits.
    P, tau_d, d, d_l : float
        Driver parameters of Eq. 12 [m, s, m/s^2, m/s^2].
    p : float
        Reaching-time factor, tf = p L / dv.
    v_set : float
        Set speed for free cruise [m/s].
    detection_range : float
        A vehicle beyond this headway is ignored (free cruise) [m].
    solver : str
        QP backend: ``"ipm"`` (the built-in banded interior point, default), ``"osqp"``
        (direct) or any qpsolvers name; NLP: ``"ipopt"``.
    arrival : {"fixed", "replan"}
        Arrival time fixed at engagement (shrinking horizon) or recomputed
        from p every step.
    actuator_lag : float
        Time constant of the follower's first-order actuator lag the controller
        assumes [s], in ``[0, MAX_ACTUATOR_LAG]`` (2 s); 0: none. For the MPC laws
        :func:`~mpc_acc.controllers.make_controller` then adds
        :class:`~mpc_acc.controllers.lag.LagCompensation`.
    options : mapping
        The controller's own options by name, validated by its typed options
        class (``type(controller).Options``; unknown keys raise
        :class:`~mpc_acc.errors.ParameterError`), plus ``shield`` (bool or
        :class:`~mpc_acc.controllers.safety.ShieldConfig`) for
        :func:`~mpc_acc.controllers.make_controller`.
    """

    dt: float = 0.1
    horizon: int = 50
    limits: LimitProfile = PROFILES["jis-d0801"]
    P: float = 6.0
    tau_d: float = 1.0
    d: float = 6.0
    d_l: float = 6.0
    p: float = 2.367
    v_set: float = 30.0
    detection_range: float = 150.0
    solver: str = "ipm"
    arrival: str = "fixed"
    options: dict[str, Any] = field(default_factory=dict)
    actuator_lag: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and 0.0 < self.dt <= 1.0):
            raise ParameterError(f"controller dt = {self.dt!r} out of range (allowed: (0, 1] s)")
        if not (isinstance(self.horizon, int) and 2 <= self.horizon <= 1000):
            raise ParameterError(f"controller.horizon = {self.horizon!r} out of range (allowed: integer in [2, 1000])")
        if self.arrival not in ("fixed", "replan"):
            raise ParameterError(f"controller.arrival = {self.arrival!r} unknown (allowed: fixed, replan)")
        lag = self.actuator_lag
        if isinstance(lag, bool) or not isinstance(lag, int | float) or not 0.0 <= lag <= MAX_ACTUATOR_LAG:
            raise ParameterError(
                f"controller actuator_lag = {lag!r} out of range (allowed: [0, {MAX_ACTUATOR_LAG:g}] s)")

    def headway(self, v: float, v_l: float) -> float:
        """Proper headway S of Eq. 12 [m]: :func:`~mpc_acc.approach.headway.target_headway`."""
        return target_headway(v, v_l, self.P, self.tau_d, self.d, self.d_l)


class Controller(ABC):
    """Base class of every controller.

    Subclasses build anything heavy (solvers) in ``__init__`` and only update
    data in :meth:`step`.
    """

    name: str = "base"
    Options: ClassVar[type[_Options]] = _Options
    """The controller's typed options (:mod:`mpc_acc.controllers.options`); none by default."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config

    @abstractmethod
    def reset(self, obs: Observation) -> None:
        """Start a new run from the first observation."""

    @abstractmethod
    def step(self, obs: Observation) -> Command:
        """The command for the step that starts at ``obs.t``; never NaN."""

    def idle(self, sent: Command | None = None) -> None:  # noqa: B027 - a hook: most controllers have nothing to do
        """Work for later steps that can wait until the command is out (none by default).

        A loop calls it after each step, once the command is sent; a controller
        that does something here (mpc-qp builds its parametric maps and prepares the
        next step's solve) gives commands that are correct whether or not it is called.

        Parameters
        ----------
        sent : Command, optional
            The command that went out, when the loop knows it (a wrapper such as the
            safety shield may have replaced this controller's own); wrappers pass it on.
        """
