r"""The follower vehicle: an exactly integrated triple integrator.

The follower obeys the kinematic chain of the paper,

.. math:: \dot x = v, \quad \dot v = a, \quad \dot a = j,

driven either by a jerk ``j`` (the MPC's input) or by an acceleration command
(for car-following models such as IDM that command acceleration):
:meth:`Follower.apply` takes a controller's :class:`~mpc_acc.controllers.base.Command`
of either kind.  An optional
first-order actuator lag with time constant ``tau`` makes the realised
acceleration follow the commanded one, :math:`\dot a = (a_{cmd} - a)/\tau`.

Every step is integrated in closed form with the command held constant over
the step, so there is no discretisation error.

Standstill
----------
A vehicle cannot reverse.  When the speed reaches zero inside a step (the
stop time is found exactly: analytically located monotone pieces, then a
bracketed root find), the vehicle stays at rest, ``v = 0`` and ``a = 0``, for
the remainder of that step, whatever the command.  A vehicle at rest moves off
again in a later step as soon as the command gives it a positive
acceleration.  Two half steps therefore equal one full step exactly as long as
the vehicle does not stop inside the step.

With lag, a vehicle at rest at the end of a step (stopped inside it, or stayed
at rest) also has a negative commanded acceleration reset to 0, as its
realised acceleration is: the brakes hold a stopped car, and a command that
kept integrating a negative jerk at rest would wind up (to -60 m/s^2 in a
minute of standstill) and delay the next start by as long as it takes to
integrate back.  A positive commanded acceleration is kept: the car moves off
with it in the next step.  Without lag the commanded acceleration is the
realised one and already 0 at rest.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from scipy.optimize import brentq

from mpc_acc.errors import ParameterError, ProblemError

if TYPE_CHECKING:
    from mpc_acc.controllers.base import Command

__all__ = ["Follower", "FollowerState", "collision"]


def _finite(name: str, value: float, allowed: str) -> float:
    """Return ``value`` as float or raise if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(name, value, allowed, reason="must be a real number")
    out = float(value)
    if not math.isfinite(out):
        raise ProblemError(name, value, allowed, reason="must be finite")
    return out


@dataclass(frozen=True)
class FollowerState:
    """State of the follower vehicle.

    Parameters
    ----------
    x : float
        Position, m.
    v : float
        Speed, m/s, never negative.
    a : float
        Realised acceleration, m/s^2.
    """

    x: float  # m
    v: float  # m/s
    a: float  # m/s^2

    def __post_init__(self) -> None:
        _finite("follower.x", self.x, "finite m")
        _finite("follower.v", self.v, ">= 0 m/s")
        _finite("follower.a", self.a, "finite m/s^2")
        if self.v < 0.0:
            raise ProblemError("follower.v", self.v, ">= 0 m/s (a vehicle cannot reverse)")


def collision(gap: float) -> bool:
    """Return whether a bumper-to-bumper gap means a collision.

    Parameters
    ----------
    gap : float
        Gap to the vehicle ahead, m.

    Returns
    -------
    bool
        ``True`` when ``gap <= 0``.  The simulation decides what to do.
    """
    return bool(gap <= 0.0)


# --------------------------------------------------------------------------
# closed-form free motion (no standstill constraint)


def _phi1(s: float) -> float:
    """Return ``1 - exp(-s)`` accurately."""
    return -math.expm1(-s)


def _phi2(s: float) -> float:
    """Return ``s - (1 - exp(-s))`` accurately (series for small ``s``)."""
    if s < 1e-4:
        return s * s / 2.0 - s**3 / 6.0 + s**4 / 24.0
    return s + math.expm1(-s)


@dataclass(frozen=True)
class _Motion:
    """Free motion over one step with a held command.

    Without lag (``tau == 0``) the acceleration is ``a0 + j t``.  With lag the
    commanded acceleration is ``u0 + j t`` and the realised one is
    ``u0 + j t - j tau + d0 exp(-t / tau)`` with ``d0 = a0 - u0 + j tau``.
    """

    x0: float
    v0: float
    a0: float
    u0: float
    j: float
    tau: float

    def eval(self, t: float) -> tuple[float, float, float]:
        """Return (x, v, a) of the free motion at time ``t`` into the step."""
        x0, v0, a0, u0, j, tau = self.x0, self.v0, self.a0, self.u0, self.j, self.tau
        if tau == 0.0:
            a = a0 + j * t
            v = v0 + a0 * t + j * t * t / 2.0
            x = x0 + v0 * t + a0 * t * t / 2.0 + j * t**3 / 6.0
            return x, v, a
        c = u0 - j * tau
        d0 = a0 - c
        s = t / tau
        a = c + j * t + d0 * math.exp(-s)
        v = v0 + c * t + j * t * t / 2.0 + d0 * tau * _phi1(s)
        x = x0 + v0 * t + c * t * t / 2.0 + j * t**3 / 6.0 + d0 * tau * tau * _phi2(s)
        return x, v, a

    def peak_rate(self, t_end: float) -> float:
        """Largest ``|a'|`` over ``[0, t_end]``, m/s^3 (0 when ``t_end`` is 0).

        Without lag ``a' = j``. With lag ``a' = (a_cmd - a) / tau`` and
        ``a_cmd - a = j tau - d0 exp(-t / tau)`` is monotone in ``t``, so the
        largest value is at an end of the interval.
        """
        if t_end <= 0.0:
            return 0.0
        if self.tau == 0.0:
            return abs(self.j)
        a_end = self.eval(t_end)[2]
        return max(abs(self.u0 - self.a0), abs(self.u0 + self.j * t_end - a_end)) / self.tau

    def accel_breaks(self, dt: float) -> list[float]:
        """Return times in (0, dt) splitting [0, dt] into pieces of monotone ``a``."""
        jt = self.j * self.tau
        if self.tau == 0.0 or jt == 0.0:
            return []  # a is linear, or c + d0 exp(-t/tau): monotone (also when j tau underflows)
        d0 = self.a0 - (self.u0 - jt)
        ratio = d0 / jt  # a'(t) = 0 where exp(-t/tau) = j tau / d0
        if ratio <= 1.0:
            return []
        t_star = self.tau * math.log(ratio)
        return [t_star] if 0.0 < t_star < dt else []


def _roots_on_monotone(f: Callable[[float], float], breaks: list[float], t_end: float) -> list[float]:
    """Roots of ``f`` on [0, t_end] where ``f`` is monotone between ``breaks``."""
    grid = [0.0, *breaks, t_end]
    roots: list[float] = []
    for lo, hi in itertools.pairwise(grid):
        f_lo, f_hi = f(lo), f(hi)
        if f_lo * f_hi < 0.0:
            roots.append(float(brentq(f, lo, hi, xtol=1e-15, rtol=1e-15)))
    return roots


def _stop_time(motion: _Motion, dt: float) -> float | None:
    """Return the first time in [0, dt] at which the free speed turns negative."""

    def speed(t: float) -> float:
        return motion.eval(t)[1]

    def accel(t: float) -> float:
        return motion.eval(t)[2]

    a_roots = _roots_on_monotone(accel, motion.accel_breaks(dt), dt)
    grid = [0.0, *a_roots, dt]
    for lo, hi in itertools.pairwise(grid):
        # v is monotone on [lo, hi] and v(lo) >= 0 (else an earlier piece stopped)
        v_lo, v_hi = speed(lo), speed(hi)
        if v_hi >= 0.0:
            continue
        if v_lo <= 0.0:
            return lo
        return float(brentq(speed, lo, hi, xtol=1e-15, rtol=1e-15))
    return None


class Follower:
    r"""Follower vehicle plant with exact integration and optional actuator lag.

    Parameters
    ----------
    state : FollowerState, optional
        Initial state; at rest at the origin by default.
    tau : float, optional
        Actuator time constant, s, ``>= 0``.  With ``tau = 0`` the realised
        acceleration equals the commanded one.

    Notes
    -----
    The plant keeps, besides :attr:`state`, the commanded acceleration
    :attr:`commanded_accel`.  :meth:`step_jerk` integrates it
    (``a_cmd(t) = a_cmd0 + j t``) and, with lag, the realised acceleration
    follows it through :math:`\dot a = (a_{cmd} - a)/\tau`.
    :meth:`step_accel` holds it at the given value.  Without lag the two are
    equal.  The vehicle cannot reverse, and at rest a negative commanded
    acceleration is reset to 0: see the module docstring.
    """

    def __init__(self, state: FollowerState | None = None, tau: float = 0.0) -> None:
        tau_f = _finite("follower.tau", tau, ">= 0 s")
        if tau_f < 0.0:
            raise ParameterError(f"follower.tau = {tau!r} is out of range (allowed: >= 0 s)")
        self._tau = tau_f
        self._state = FollowerState(0.0, 0.0, 0.0)
        self._a_cmd = 0.0
        self._rate = 0.0
        self.reset(state if state is not None else FollowerState(0.0, 0.0, 0.0))

    @property
    def tau(self) -> float:
        """Actuator time constant, s."""
        return self._tau

    @property
    def state(self) -> FollowerState:
        """Current state (x m, v m/s, a m/s^2)."""
        return self._state

    @property
    def accel_rate(self) -> float:
        """Largest ``|a'|`` of the last step while the vehicle moved, m/s^3 (the realised jerk).

        0 before the first step or when the vehicle stayed at rest; the jump
        of ``a`` to 0 at a stop (the standstill rule) is not a rate and not
        counted. NaN after an acceleration step without lag, whose
        acceleration jumps to the command at the step's start.
        """
        return self._rate

    @property
    def commanded_accel(self) -> float:
        """Current commanded acceleration, m/s^2 (equals ``state.a`` without lag)."""
        return self._a_cmd

    def reset(self, state: FollowerState, commanded_accel: float | None = None) -> None:
        """Set the state.

        Parameters
        ----------
        state : FollowerState
            New state.
        commanded_accel : float, optional
            New commanded acceleration, m/s^2; defaults to ``state.a``.
            Ignored without lag.
        """
        if not isinstance(state, FollowerState):
            raise ProblemError("follower.state", state, "a FollowerState")
        self._state = state
        if commanded_accel is None or self._tau == 0.0:
            self._a_cmd = state.a
        else:
            self._a_cmd = _finite("follower.commanded_accel", commanded_accel, "finite m/s^2")

    def apply(self, cmd: Command, dt: float) -> FollowerState:
        """Advance by ``dt`` with a controller's command, jerk or acceleration.

        Parameters
        ----------
        cmd : Command
            A jerk command is held over the step (:meth:`step_jerk`), an
            acceleration command is held as the commanded acceleration
            (:meth:`step_accel`).
        dt : float
            Step length, s, ``> 0``.

        Returns
        -------
        FollowerState
            The new state (also stored in :attr:`state`).

        Raises
        ------
        ParameterError
            If the command carries neither a jerk nor an acceleration.
        """
        if cmd.jerk is not None:
            return self.step_jerk(cmd.jerk, dt)
        if cmd.accel is None:  # Command refuses this; an object that only looks like one may not
            raise ParameterError("the command has neither a jerk nor an acceleration")
        return self.step_accel(float(cmd.accel), dt)

    def step(self, command: float, dt: float) -> FollowerState:
        """Advance by ``dt`` with a jerk command (alias of :meth:`step_jerk`)."""
        return self.step_jerk(command, dt)

    def step_jerk(self, j: float, dt: float) -> FollowerState:
        """Advance by ``dt`` holding the jerk ``j`` constant.

        Parameters
        ----------
        j : float
            Jerk, m/s^3, applied to the commanded acceleration.
        dt : float
            Step length, s, ``> 0``.

        Returns
        -------
        FollowerState
            The new state (also stored in :attr:`state`).
        """
        j_f = _finite("follower.jerk", j, "finite m/s^3")
        dt_f = self._check_dt(dt)
        s = self._state
        u0 = s.a if self._tau == 0.0 else self._a_cmd
        self._advance(_Motion(s.x, s.v, s.a, u0, j_f, self._tau), dt_f)
        if self._tau == 0.0:
            self._a_cmd = self._state.a
        else:
            self._a_cmd = self._no_windup(u0 + j_f * dt_f)
        return self._state

    def step_accel(self, a_cmd: float, dt: float) -> FollowerState:
        """Advance by ``dt`` holding the commanded acceleration ``a_cmd``.

        Parameters
        ----------
        a_cmd : float
            Commanded acceleration, m/s^2.  Without lag the realised
            acceleration jumps to it at the start of the step.
        dt : float
            Step length, s, ``> 0``.

        Returns
        -------
        FollowerState
            The new state (also stored in :attr:`state`).
        """
        u = _finite("follower.accel_command", a_cmd, "finite m/s^2")
        dt_f = self._check_dt(dt)
        s = self._state
        a0 = u if self._tau == 0.0 else s.a
        self._advance(_Motion(s.x, s.v, a0, u, 0.0, self._tau), dt_f)
        if self._tau == 0.0:
            self._rate = math.nan
        self._a_cmd = u if self._tau == 0.0 else self._no_windup(u)
        return self._state

    def _no_windup(self, a_cmd: float) -> float:
        """The commanded acceleration after a step: a negative one is reset to 0 at rest."""
        return max(a_cmd, 0.0) if self._state.v == 0.0 else a_cmd

    @staticmethod
    def _check_dt(dt: float) -> float:
        dt_f = _finite("follower.dt", dt, "finite > 0 s")
        if dt_f <= 0.0:
            raise ProblemError("follower.dt", dt, "finite > 0 s")
        return dt_f

    def _advance(self, motion: _Motion, dt: float) -> None:
        t_stop = _stop_time(motion, dt)
        t_end = dt if t_stop is None else t_stop
        x, v, a = motion.eval(t_end)
        self._rate = motion.peak_rate(t_end)
        if t_stop is None:
            self._state = FollowerState(x, max(v, 0.0), a)
        else:
            self._state = FollowerState(x, 0.0, 0.0)
