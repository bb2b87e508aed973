"""Stress runs: random leaders inside the safety envelope, observation faults, and a summary table.

Inside the envelope (see :mod:`mpc_acc.controllers.safety`): the leader's
acceleration stays in ``[-D_l, 2]`` m/s^2 with ``D_l = -a_min``, speeds
0..40 m/s, and the initial state is safe (braking margin >= ``s_min + 0.5``).
The claim checked on every step: no collision, commanded acceleration and
jerk within the profile, speed >= 0, no NaN, no emergency, and the time gap
back above the profile's after a bounded recovery.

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
from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
from mpc_acc.closedloop.result import SimResult
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, make_controller
from mpc_acc.controllers.base import Controller
from mpc_acc.controllers.safety import ShieldConfig, braking_margin
from mpc_acc.limits import PROFILES, LimitProfile

__all__ = ["RECOVERY_BOUND_S", "check_run", "random_case", "stress"]

RECOVERY_BOUND_S = 15.0  # [s] longest stretch below the time gap allowed after it was established


def random_case(rng: np.random.Generator, limits: LimitProfile, duration: float = 30.0, dt: float = 0.1,
                controller: str = "mpc-qp", horizon: int = 50) -> Scenario:
    """A random leader inside the envelope and a random safe initial state."""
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
        if braking_margin(gap0, v0, a0, v_l0, limits, D_l) >= s_min + 0.5 and gap0 >= limits.time_gap * v0:
            break
    else:  # fall back to a comfortable state behind the leader
        v0, a0, gap0 = v_l0, 0.0, 10.0 + 2.0 * v_l0
    cfg = ControllerConfig(dt=dt, horizon=horizon, limits=limits, v_set=40.0, detection_range=250.0)
    return Scenario(name="random", v0=v0, a0=a0, gap0=gap0, leader=leader, duration=duration, dt=dt,
                    limits=limits, controller=controller, config=cfg)


def check_run(res: SimResult, ctrl: Controller | None = None) -> dict[str, Any]:
    """The per-run tallies of the stress table."""
    m = res.metrics
    lv = m["limit_violations"]
    nan = int(not (np.all(np.isfinite(res.gap)) and np.all(np.isfinite(res.accel_cmd))
                   and np.all(np.isfinite(np.nan_to_num(res.jerk_cmd, nan=0.0)))))
    return {
        "collisions": int(res.collision),
        "limit_violations": int(lv["commanded_accel"] + lv["commanded_jerk"] + lv["speed_negative"]),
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
    collisions: int = 0
    limit_violations: int = 0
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


def _one(args: tuple[str, int, float, bool]) -> dict[str, Any]:
    name, seed, duration, faults = args
    rng = np.random.default_rng(seed)
    sc = random_case(rng, PROFILES["jis-d0801"], duration=duration, controller=name)
    try:
        ctrl = _controller(name, sc.config_for(name))
        # the sensor corrupts what the controller sees (NaN bursts, dropouts, gap jumps, a NaN own
        # state), drawing from the case's generator after the case itself
        res = simulate(sc, ctrl, faults=RandomFaults(rng) if faults else None)
        out = check_run(res, ctrl)
        if faults:  # faults are outside the envelope: count, do not judge, collisions and emergencies
            out = {"nan": out["nan"], "failures": out["failures"], "fallbacks": out["fallbacks"],
                   "limit_violations": 0, "collisions": out["collisions"], "emergencies": out["emergencies"],
                   "slow_recovery": 0}
        return out
    except Exception:
        return {"crashes": 1}


def stress(controllers: Sequence[str], cases: int, seed: int = 0, duration: float = 30.0, faults: bool = False,
           workers: int = 1) -> dict[str, dict[str, Any]]:
    """Run ``cases`` random cases per controller; return a tally per controller."""
    out: dict[str, dict[str, Any]] = {}
    for name in controllers:
        jobs = [(name, seed + i, duration, faults) for i in range(cases)]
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
