r"""String stability in the frequency domain: the small-signal gain between consecutive vehicles.

:func:`sweep` drives a platoon (2 followers by default) behind a leader whose
speed oscillates ``v + A sin(2 pi t / T)`` with a small amplitude ``A``, for
each period ``T``, and measures the amplitude of every vehicle's speed at the
forcing frequency once the transients have died (a least-squares fit of
``c0 + c1 t + b sin(w t) + c cos(w t)`` over whole periods: the response at
other frequencies, a drift and the sampling do not bias it).  The gain
``|Gamma(T)|`` is the ratio of the amplitudes of the two followers (the vehicle
behind over the vehicle ahead; a platoon of one: the follower over the leader).
A string is strictly string stable when ``|Gamma| <= 1`` at every period.

For the car-following laws that are linear around an equilibrium (``gm``,
``helly`` with ``gamma = 0``, ``idm`` linearised) :func:`linear_law` gives the
law as ``a_cmd(t + tau) = k_s ds + k_dv (dv_l - dv) - k_v dv`` and
:func:`linear_gain` its transfer function between consecutive vehicles,

.. math:: \Gamma = \frac{P_v D (k_s \Sigma + k_{dv})}{1 + P_v D (k_s \Sigma + k_{dv} + k_v)},

with :math:`P_v` the plant from the commanded acceleration to the speed,
:math:`\Sigma` from the speed to the position, :math:`D` the reaction delay:
in continuous time :math:`1/(s (1 + \tau_a s))`, :math:`1/s`,
:math:`e^{-s \tau}`, or exactly as the simulation samples them (acceleration
held over each step, the plant integrated in closed form, the delay buffer of
:mod:`mpc_acc.controllers.drivers.delay`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.closedloop.leaders import SineLeader
from mpc_acc.closedloop.platoon import Platoon, equilibrium_gap, simulate_platoon
from mpc_acc.closedloop.scenario import Scenario, scenario_from_dict
from mpc_acc.errors import InputError

__all__ = [
    "DEFAULT_AMPLITUDE",
    "DEFAULT_PERIODS",
    "DEFAULT_SPEED",
    "GAIN_TOLERANCE",
    "LinearLaw",
    "default_scenario",
    "default_scenario_data",
    "fit_amplitude",
    "linear_gain",
    "linear_law",
    "sweep",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_PERIODS: tuple[float, ...] = tuple(float(p) for p in np.geomspace(2.0, 80.0, 24))
"""24 log-spaced periods from 2 to 80 s."""
DEFAULT_AMPLITUDE = 0.2  # [m/s] small enough for no limit to bind, large enough to dwarf rounding
DEFAULT_SPEED = 20.0  # [m/s] the equilibrium speed of the default scenario
SETTLE_MIN_S = 80.0  # [s] transients are discarded over max(this, 2 periods)
MEASURE_MIN_S = 60.0  # [s] the fit spans whole periods, at least this long and at least 3 periods
GAIN_TOLERANCE = 2e-3
"""Measurement tolerance of ``max_gain <= 1`` [-] (``string_stable``): the fit reproduces the exact gain of a
linear law to 1e-5, and mpc-qp's measured gain changes by up to ~1e-3 with the amplitude (0.05-0.5 m/s) and
between the pairs of a string, through its piecewise-affine regimes."""
PERIOD_RANGE = (0.5, 1000.0)  # [s] allowed periods
AMPLITUDE_RANGE = (1e-3, 5.0)  # [m/s] allowed amplitudes


def default_scenario_data(controller: str = "mpc-qp") -> dict[str, Any]:
    """The TOML tables of :func:`default_scenario` (``--set`` applies to them)."""
    return {
        "problem": {"name": "string_stability", "description": "leader at 20 m/s for a frequency sweep"},
        "follower": {"speed": DEFAULT_SPEED},
        "leader": {"profile": "constant", "gap": 30.0, "speed": DEFAULT_SPEED},
        "driver": {"P": 6.0, "tau_d": 1.0, "p": 2.367},
        "limits": {"profile": "jis-d0801"},
        "simulation": {"duration": 100.0, "dt": 0.1},
        "controller": {"name": controller, "horizon": 50},
    }


def default_scenario(controller: str = "mpc-qp") -> Scenario:
    """The sweep's default: a leader at 20 m/s, the first follower at its speed, JIS D 0801 limits.

    Parameters
    ----------
    controller : str
        Registry name of the scenario's controller.

    Returns
    -------
    Scenario
        The run (its leader is replaced by each period's sine in :func:`sweep`).
    """
    return scenario_from_dict(default_scenario_data(controller), source="string-stability default",
                              name="string_stability")


def fit_amplitude(t: FloatArray, y: FloatArray, omega: float) -> tuple[float, float, float]:
    """Amplitude and phase of ``y`` at the angular frequency ``omega``, by least squares.

    Parameters
    ----------
    t, y : ndarray
        Samples.
    omega : float
        Angular frequency [rad/s].

    Returns
    -------
    tuple of float
        ``(amplitude, phase [rad], relative rms residual)`` of
        ``y ~ c0 + c1 t + amplitude sin(omega t + phase)``.
    """
    tc = t - t.mean()
    basis = np.column_stack([np.ones_like(t), tc, np.sin(omega * t), np.cos(omega * t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    amp = float(math.hypot(coef[2], coef[3]))
    resid = y - basis @ coef
    rel = float(np.sqrt(np.mean(resid * resid)) / amp) if amp > 0.0 else math.inf
    return amp, float(math.atan2(coef[3], coef[2])), rel


@dataclass(frozen=True)
class LinearLaw:
    """A car-following law linear around an equilibrium: ``a_cmd(t + tau) = k_s ds + k_dv (dv_l - dv) - k_v dv``.

    Attributes
    ----------
    k_s : float
        Gain on the gap deviation [1/s^2].
    k_dv : float
        Gain on the relative speed [1/s].
    k_v : float
        Gain on the own speed deviation [1/s].
    tau : float
        Reaction delay [s].
    """

    k_s: float
    k_dv: float
    k_v: float
    tau: float = 0.0


def linear_law(controller: str, scenario: Scenario, speed: float, gap: float) -> LinearLaw | None:
    """The linearisation of a driver model around the equilibrium ``(speed, gap)``, or None.

    Parameters
    ----------
    controller : str
        ``gm``, ``helly`` (with ``gamma = 0``) or ``idm``; any other gives None.
    scenario : Scenario
        Supplies the model's parameters (:meth:`Scenario.config_for`).
    speed, gap : float
        The equilibrium [m/s, m].
    """
    from mpc_acc.controllers import make_controller

    if controller not in ("gm", "helly", "idm"):
        return None
    params: Any = getattr(make_controller(controller, scenario.config_for(controller)), "params")  # noqa: B009
    if controller == "gm":
        return LinearLaw(0.0, params.c * speed**params.m / gap**params.l, 0.0, params.tau_d)
    if controller == "helly":
        if params.gamma != 0.0:
            return None
        return LinearLaw(params.c2, params.c1, params.c2 * params.beta, params.tau_d)
    from mpc_acc.controllers.drivers.idm import idm_accel

    h = 1e-5  # central differences of a smooth function: error ~h^2
    f_s = (idm_accel(params, speed, speed, gap + h) - idm_accel(params, speed, speed, gap - h)) / (2 * h)
    f_vl = (idm_accel(params, speed, speed + h, gap) - idm_accel(params, speed, speed - h, gap)) / (2 * h)
    f_v = (idm_accel(params, speed + h, speed, gap) - idm_accel(params, speed - h, speed, gap)) / (2 * h)
    return LinearLaw(f_s, f_vl, -(f_v + f_vl), 0.0)


def linear_gain(law: LinearLaw, periods: Sequence[float] | FloatArray, dt: float | None = None,
                lag: float = 0.0) -> FloatArray:
    """``|Gamma|`` of a linear law between two followers at each period.

    Parameters
    ----------
    law : LinearLaw
        The law.
    periods : sequence of float
        Periods [s].
    dt : float, optional
        Sample the plant and the delay as the simulation does at this step [s]
        (acceleration held over the step; a delay that is not a multiple of
        ``dt`` interpolated between the two samples around it); None:
        continuous time.
    lag : float
        Actuator time constant of the plant [s].

    Returns
    -------
    ndarray
        The gain at each period.
    """
    w = 2.0 * np.pi / np.asarray(periods, dtype=float)
    if dt is None:
        s = 1j * w
        p_v = 1.0 / (s * (1.0 + lag * s))
        sig = 1.0 / s
        d = np.exp(-s * law.tau)
    else:
        z = np.exp(1j * w * dt)
        e = math.exp(-dt / lag) if lag > 0.0 else 0.0
        a_over_u = (1.0 - e) / (z - e) if lag > 0.0 else np.ones_like(z)
        g1 = lag * (1.0 - e)
        g2 = lag * lag * (dt / lag - (1.0 - e)) if lag > 0.0 else 0.0
        p_v = (dt + g1 * (a_over_u - 1.0)) / (z - 1.0)
        p_x = (dt * p_v + dt * dt / 2.0 + g2 * (a_over_u - 1.0)) / (z - 1.0)
        sig = p_x / p_v
        steps = law.tau / dt
        n = math.ceil(steps - 1e-9)
        frac = n - steps if abs(steps - round(steps)) >= 1e-9 else 0.0
        d = (1.0 - frac) * z ** (-n) + frac * z ** (-(n - 1))
    num = p_v * d * (law.k_s * sig + law.k_dv)
    den = 1.0 + p_v * d * (law.k_s * sig + law.k_dv + law.k_v)
    return np.abs(num / den)


def _window(period: float) -> tuple[float, float]:
    settle = max(SETTLE_MIN_S, 2.0 * period)
    cycles = max(3, math.ceil(MEASURE_MIN_S / period))
    return settle, cycles * period


def _check(periods: Sequence[float], amplitude: float, size: int) -> list[float]:
    out = []
    for p in periods:
        if isinstance(p, bool) or not isinstance(p, int | float) or not PERIOD_RANGE[0] <= p <= PERIOD_RANGE[1]:
            raise InputError(f"--periods {p!r} out of range (allowed: periods in [{PERIOD_RANGE[0]:g}, "
                             f"{PERIOD_RANGE[1]:g}] s)")
        out.append(float(p))
    if not out:
        raise InputError("--periods: no period given (allowed: one or more periods in s)")
    if not AMPLITUDE_RANGE[0] <= amplitude <= AMPLITUDE_RANGE[1]:
        raise InputError(f"--amplitude {amplitude!r} out of range (allowed: [{AMPLITUDE_RANGE[0]:g}, "
                         f"{AMPLITUDE_RANGE[1]:g}] m/s)")
    if not 1 <= size <= 10:
        raise InputError(f"--size {size!r} out of range (allowed: integer in [1, 10])")
    return out


def sweep(
    scenario: Scenario,
    controller: str,
    periods: Sequence[float] = DEFAULT_PERIODS,
    amplitude: float = DEFAULT_AMPLITUDE,
    size: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Measure the small-signal gain between consecutive vehicles over a range of periods.

    Parameters
    ----------
    scenario : Scenario
        The equilibrium: its leader's initial speed, its settings, limits and
        lag (the leader is replaced by a sine about that speed, the followers
        start at that speed at their equilibrium gaps).
    controller : str
        Registry name of every follower's controller.
    periods : sequence of float
        Periods [s] in [0.5, 1000].
    amplitude : float
        Speed amplitude of the leader [m/s] in [0.001, 5].
    size : int
        Followers (1-10); the gain is that of the last pair.
    progress : callable, optional
        Called as ``progress(done, total)`` after each period.

    Returns
    -------
    dict
        ``controller``, ``speed`` [m/s], ``amplitude`` [m/s], ``lag`` [s], ``periods_s``,
        ``gain``, ``max_gain``, ``period_of_max_s``, ``string_stable``
        (``max_gain <= 1 + GAIN_TOLERANCE`` and no collision), ``tolerance``,
        ``pair_gains`` (each pair's gain at each period, leader pair first),
        ``fit_residual`` (the largest relative rms residual of the fits),
        ``collisions``, and for a linear law ``analytic_gain`` (sampled as the
        simulation samples) and ``analytic_gain_continuous``.
    """
    periods_f = _check(periods, amplitude, size)
    speed = scenario.leader.state(0.0)[1]
    gap0 = equilibrium_gap(scenario, controller, speed)
    base = replace(scenario, v0=speed, a0=0.0, gap0=gap0, controller=controller,
                   config=scenario.config_for(controller))
    gains: list[float] = []
    pair_gains: list[list[float]] = []
    worst_resid = 0.0
    collisions = 0
    for k, period in enumerate(periods_f):
        settle, span = _window(period)
        sc = replace(base, leader=SineLeader(speed, amplitude, period), duration=settle + span)
        res = simulate_platoon(Platoon(scenario=sc, controllers=(controller,) * size), step_budget_s=None)
        collisions += sum(int(r.collision) for r in res.vehicles)
        t = res.t
        keep = t >= settle - 1e-9
        w = 2.0 * math.pi / period
        amps = []
        for v in res.speeds():
            if v.size < t.size:  # a collision: no steady state
                amps.append(math.nan)
                continue
            amp, _, rel = fit_amplitude(t[keep], v[keep], w)
            amps.append(amp)
            worst_resid = max(worst_resid, rel)
        ratios = [amps[i] / amps[i - 1] for i in range(1, len(amps))]
        pair_gains.append(ratios)
        gains.append(ratios[-1])
        if progress is not None:
            progress(k + 1, len(periods_f))
    g = np.asarray(gains)
    finite = np.where(np.isfinite(g), g, np.inf)
    i_max = int(np.argmax(finite))
    out: dict[str, Any] = {
        "controller": controller, "speed": speed, "amplitude": amplitude, "lag": scenario.lag, "size": size,
        "periods_s": periods_f, "gain": gains, "max_gain": float(finite[i_max]),
        "period_of_max_s": periods_f[i_max],
        "string_stable": bool(finite[i_max] <= 1.0 + GAIN_TOLERANCE and collisions == 0),
        "tolerance": GAIN_TOLERANCE, "pair_gains": pair_gains, "fit_residual": worst_resid,
        "collisions": collisions,
    }
    law = linear_law(controller, base, speed, gap0)
    if law is not None:
        out["analytic_gain"] = linear_gain(law, periods_f, dt=scenario.dt, lag=scenario.lag).tolist()
        out["analytic_gain_continuous"] = linear_gain(law, periods_f, lag=scenario.lag).tolist()
        out["linear_law"] = {"k_s": law.k_s, "k_dv": law.k_dv, "k_v": law.k_v, "tau": law.tau}
    return out
