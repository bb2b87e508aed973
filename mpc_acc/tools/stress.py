"""Stress runs: random leaders inside the safety envelope, observation faults, and a summary table.

Inside the envelope (see :mod:`mpc_acc.controllers.safety`): the leader's
acceleration stays in ``[-D_l, 2]`` m/s^2 with ``D_l = -a_min``, speeds
0..40 m/s, and the initial state is safe (braking margin >= ``s_min + 0.5``).
The claim checked on every step: no collision, commanded and realised
acceleration and jerk within the profile, speed >= 0, no NaN, no emergency,
and the time gap back above the profile's after a bounded recovery.

With an actuator lag (``stress(..., lag=0.3)``) the plant lags and the
controller compensates (:mod:`mpc_acc.controllers.lag`); the initial state is
safe for the lag model (:func:`model_margin`).

With ``faults=True`` the sensor corrupts what the controller sees
(:class:`mpc_acc.closedloop.faults.RandomFaults`: NaN bursts, dropouts, gap
jumps, a NaN own acceleration); those runs are counted, not judged.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_acc.closedloop.faults import RandomFaults
from mpc_acc.closedloop.leaders import BrakingLeader, PiecewiseAccelLeader
from mpc_acc.closedloop.result import SimResult
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, make_controller
from mpc_acc.controllers.base import Controller
from mpc_acc.controllers.lag import lagged_limits
from mpc_acc.controllers.safety import ShieldConfig, braking_margin
from mpc_acc.limits import PROFILES, LimitProfile

__all__ = ["RECOVERY_BOUND_S", "VIOLATION_KINDS", "boundary_case", "check_run", "model_margin", "random_case",
           "stress"]

RECOVERY_BOUND_S = 15.0  # [s] longest stretch below the time gap allowed after it was established

VIOLATION_KINDS = ("commanded_accel", "commanded_jerk", "realised_accel", "realised_jerk")
"""The limit-violation counts of :func:`~mpc_acc.closedloop.metrics.compute_metrics` the table reports."""


def model_margin(gap: float, v: float, a: float, v_l: float, limits: LimitProfile, lag: float = 0.0,
                 dt: float = 0.1) -> float:
    """The shield's braking margin of a follower at rest on its command (``a_cmd = a``) under ``lag`` [m].

    :func:`~mpc_acc.controllers.safety.braking_margin` of the lag model's state
    (:mod:`mpc_acc.controllers.lag`: gap ``gap - lag v``, speed ``v + lag a``,
    acceleration ``a``) with the controller's limits
    (:func:`~mpc_acc.controllers.lag.lagged_limits`) against a leader braking at
    ``-a_min``: the initial state is inside the envelope when this is at least
    ``s_min``. Without lag it is the plain margin.
    """
    lim = lagged_limits(limits, lag, dt)
    return braking_margin(gap - lag * v, v + lag * a, a, v_l, lim, -limits.a_min)


def boundary_case(v0: float, a0: float, dt: float, limits: LimitProfile, lag: float = 0.0,
                  controller: str = "mpc-qp", v_l0: float = 40.0, decel: float = 3.0,
                  duration: float | None = None, horizon: int = 50) -> Scenario:
    """A follower exactly on the envelope's boundary behind a leader braking at ``decel`` from ``t = 0``.

    The gap makes :func:`model_margin` equal ``s_min`` (the margin is the gap
    plus a term that does not depend on it). The run lasts until the leader
    has stopped plus 5 s unless ``duration`` is given.
    """
    s_min = ShieldConfig().s_min
    gap0 = s_min - model_margin(0.0, v0, a0, v_l0, limits, lag, dt)
    if duration is None:
        duration = v_l0 / decel + 5.0
    cfg = ControllerConfig(dt=dt, horizon=horizon, limits=limits, v_set=40.0, detection_range=250.0,
                           actuator_lag=lag)
    return Scenario(name="boundary", v0=v0, a0=a0, gap0=gap0, leader=BrakingLeader(v_l0, 0.0, decel),
                    duration=duration, dt=dt, lag=lag, limits=limits, controller=controller, config=cfg)


def random_case(rng: np.random.Generator, limits: LimitProfile, duration: float = 30.0, dt: float = 0.1,
                controller: str = "mpc-qp", horizon: int = 50, lag: float = 0.0) -> Scenario:
    """A random leader inside the envelope and a random safe initial state (under an actuator ``lag``, s)."""
    D_l = -limits.a_min
    s_min = ShieldConfig().s_min
    v_l0 = float(rng.choice([0.0, rng.uniform(0.0, 40.0)], p=[0.1, 0.9]))
    n = int(rng.integers(1, 7))
    cuts = np.sort(rng.uniform(0.5, duration - 0.5, n - 1)) if n > 1 else np.zeros(0)
    times = (0.0, *(float(c) for c in cuts))
    kinds = rng.choice(["brake", "accel", "cruise", "hard"], size=n, p=[0.35, 0.3, 0.2, 0.15])
    accels = tuple(float(-D_l if k == "hard" else rng.uniform(-D_l, 0) if k == "brake" else
                         rng.uniform(0, 2.0) if k == "accel" else 0.0) for k in kinds)
    leader = PiecewiseAccelLeader(v_l0, times, accels, v_max=40.0)
    for _ in range(100):
        v0 = float(rng.uniform(0.0, 40.0))
        a0 = float(rng.uniform(-1.0, 1.0)) if v0 > 1.0 else 0.0
        gap0 = float(rng.uniform(3.0, 150.0))
        if model_margin(gap0, v0, a0, v_l0, limits, lag, dt) >= s_min + 0.5 and gap0 >= limits.time_gap * v0:
            break
    else:  # fall back to a comfortable state behind the leader
        v0, a0, gap0 = v_l0, 0.0, 10.0 + (2.0 + lag) * v_l0
    cfg = ControllerConfig(dt=dt, horizon=horizon, limits=limits, v_set=40.0, detection_range=250.0,
                           actuator_lag=lag)
    return Scenario(name="random", v0=v0, a0=a0, gap0=gap0, leader=leader, duration=duration, dt=dt,
                    lag=lag, limits=limits, controller=controller, config=cfg)


def check_run(res: SimResult, ctrl: Controller | None = None) -> dict[str, Any]:
    """The per-run tallies of the stress table."""
    m = res.metrics
    lv = m["limit_violations"]
    nan = int(not (np.all(np.isfinite(res.gap)) and np.all(np.isfinite(res.accel_cmd)) and np.all(np.isfinite(res.a))
                   and np.all(np.isfinite(np.nan_to_num(res.jerk_cmd, nan=0.0)))))
    return {
        "steps": int(res.solver.get("steps", res.t.size)),
        "collisions": int(res.collision),
        "limit_violations": int(lv["commanded_accel"] + lv["commanded_jerk"] + lv["speed_negative"]),
        **{k: int(lv[k]) for k in VIOLATION_KINDS},
        "emergencies": int(res.solver.get("emergencies", 0)),
        "failures": int(res.solver.get("failures", 0)),
        "fallbacks": int(res.solver.get("fallbacks", 0)),
        "deadline_misses": int(res.solver.get("deadline_misses", 0)),
        "max_step_s": float(res.solver.get("max_step_s", 0.0)),
        "nan": nan,
        "slow_recovery": int(m.get("longest_time_gap_deficit_s", 0.0) > RECOVERY_BOUND_S),
    }


@dataclass
class _Tally:
    cases: int = 0
    steps: int = 0
    collisions: int = 0
    limit_violations: int = 0
    """Commanded acceleration and jerk violations plus negative speeds (the steps' sum)."""
    commanded_accel: int = 0
    commanded_jerk: int = 0
    realised_accel: int = 0
    realised_jerk: int = 0
    emergencies: int = 0
    failures: int = 0
    fallbacks: int = 0
    deadline_misses: int = 0
    max_step_s: float = 0.0
    """The longest controller step over every case (the others are sums)."""
    nan: int = 0
    slow_recovery: int = 0
    crashes: int = 0
    seconds: float = 0.0

    def add(self, d: dict[str, Any]) -> None:
        self.cases += 1
        for k, v in d.items():
            if k == "max_step_s":
                self.max_step_s = max(self.max_step_s, v)
            else:
                setattr(self, k, getattr(self, k) + v)


_BUILT: dict[tuple[str, str], Controller] = {}


def _controller(name: str, config: ControllerConfig) -> Controller:
    """One controller per name and settings in each worker, reset for every case (solvers are built once)."""
    key = (name, repr(config))
    if key not in _BUILT:
        _BUILT[key] = make_controller(name, config)
    return _BUILT[key]


def _one(args: tuple[str, int, float, bool, float]) -> dict[str, Any]:
    name, seed, duration, faults, lag = args
    rng = np.random.default_rng(seed)
    sc = random_case(rng, PROFILES["jis-d0801"], duration=duration, controller=name, lag=lag)
    try:
        ctrl = _controller(name, sc.config_for(name))
        # the sensor corrupts what the controller sees (NaN bursts, dropouts, gap jumps, a NaN own
        # state), drawing from the case's generator after the case itself
        res = simulate(sc, ctrl, faults=RandomFaults(rng) if faults else None)
        out = check_run(res, ctrl)
        if faults:  # faults are outside the envelope: count, do not judge, collisions and emergencies
            out = {"steps": out["steps"], "nan": out["nan"], "failures": out["failures"],
                   "fallbacks": out["fallbacks"], "limit_violations": 0, "collisions": out["collisions"],
                   "emergencies": out["emergencies"], "slow_recovery": 0}
        return out
    except Exception:
        return {"crashes": 1}


def stress(controllers: Sequence[str], cases: int, seed: int = 0, duration: float = 30.0, faults: bool = False,
           workers: int = 1, lag: float = 0.0) -> dict[str, dict[str, Any]]:
    """Run ``cases`` random cases per controller; return a tally per controller.

    Parameters
    ----------
    controllers : sequence of str
        Registry names.
    cases : int
        Random cases per controller (seeds ``seed, seed + 1, ...``).
    seed : int
        First seed.
    duration : float
        Length of each run [s].
    faults : bool
        Corrupt the observations (counted, not judged).
    workers : int
        Processes; 1 runs in this one.
    lag : float
        Actuator lag of the follower, and the one its controller assumes [s].

    Returns
    -------
    dict
        Controller name -> tally: ``cases``, ``steps``, ``collisions``, the
        violation counts (``limit_violations``: commanded and negative speed;
        ``commanded_accel``, ``commanded_jerk``, ``realised_accel``,
        ``realised_jerk``: steps by kind), ``emergencies``, ``failures``,
        ``fallbacks``, ``deadline_misses``, ``nan``, ``slow_recovery``,
        ``crashes`` (exceptions), ``max_step_s`` and ``seconds``.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in controllers:
        jobs = [(name, seed + i, duration, faults, lag) for i in range(cases)]
        t0 = time.perf_counter()
        if workers > 1:
            from multiprocessing import get_context

            with get_context("spawn").Pool(workers) as pool:
                results = pool.map(_one, jobs, chunksize=8)
        else:
            results = [_one(j) for j in jobs]
        tally = _Tally()
        for r in results:
            tally.add(r)
        tally.seconds = time.perf_counter() - t0
        out[name] = tally.__dict__.copy()
    return out
