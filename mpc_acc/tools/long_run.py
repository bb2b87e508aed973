r"""Long run: hours of driving behind the shipped drive cycles, checked for drift.

The shipped cycles (and the real trip) are joined back to back into one leader
trace and driven at 10 Hz with one controller. The checks: no fallback that the
controller did not count, no collision, no growth of traced memory
(:mod:`tracemalloc`) and step times that do not grow (the median of the last
tenth against the first)::

    report = long_run(hours=1.0, controller="mpc-qp")
    print("\n".join(report.lines()))
"""

from __future__ import annotations

import tracemalloc
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_acc.closedloop.leaders import Trace, TraceLeader, load_trace

__all__ = ["CYCLES", "LongRunReport", "back_to_back", "long_run"]

CYCLES = ("udds", "us06", "hwfet", "wltc_3b", "tsdc_trip_42648")
"""The shipped traces joined by :func:`back_to_back`, in order."""


def back_to_back(dt: float, seconds: float) -> Trace:
    """The shipped cycles joined end to end (each starts and ends at rest), repeated and cut to ``seconds``.

    Parameters
    ----------
    dt : float
        Sample step [s].
    seconds : float
        Length of the trace [s].
    """
    parts = [load_trace(name, dt).v for name in CYCLES]
    v = np.concatenate(parts)
    while v.size * dt < seconds:
        v = np.concatenate([v, *parts])
    v = v[: round(seconds / dt) + 1]
    t = np.arange(v.size, dtype=np.float64) * dt
    return Trace(name="back_to_back", t=t, v=v, dt=dt, source_path="shipped cycles", repairs=(), fmt="generic",
                 n_raw=int(v.size))


@dataclass(frozen=True)
class LongRunReport:
    """What a :func:`long_run` measured.

    Attributes
    ----------
    controller : str
        Registry name of the controller.
    steps : int
        Samples of the run.
    dt : float
        Step [s].
    metrics : dict
        ``SimResult.metrics`` (collisions, limit violations, min gap, ...).
    solver : dict
        ``SimResult.solver`` (failures, fallbacks, modes, step times, ...).
    uncounted_fallbacks : int
        Steps in fallback mode beyond the controller's own fallback count.
    collision : bool
        Whether the follower hit the leader.
    step_median_first_s, step_median_last_s : float
        Median step time of the first and of the last tenth of the run [s].
    memory_bytes : tuple of int
        Traced memory, sampled every twentieth of the run [bytes].
    """

    controller: str
    steps: int
    dt: float
    metrics: dict[str, Any]
    solver: dict[str, Any]
    uncounted_fallbacks: int
    collision: bool
    step_median_first_s: float
    step_median_last_s: float
    memory_bytes: tuple[int, ...]

    @property
    def ok(self) -> bool:
        """No uncounted fallback and no collision."""
        return self.uncounted_fallbacks == 0 and not self.collision

    def lines(self) -> list[str]:
        """The report as printed by ``scripts/long_run.py``."""
        m, s = self.metrics, self.solver
        first, last = self.step_median_first_s, self.step_median_last_s
        out = [
            f"simulated {self.steps * self.dt:.0f} s in {self.steps} steps with {self.controller}",
            f"collisions {m['collisions']}, commanded limit violations "
            f"{m['limit_violations']['commanded_accel'] + m['limit_violations']['commanded_jerk']}, "
            f"min gap {m['min_gap']:.3f} m, min time gap (established) {m['min_time_gap_settled']}",
            f"solver failures {s['failures']}, fallbacks {s['fallbacks']}, uncounted fallbacks "
            f"{self.uncounted_fallbacks}, shield overrides {s['shield_overrides']}, emergencies {s['emergencies']}, "
            f"modes {s['modes']}",
            f"step time median first tenth {first * 1e6:.0f} us, last tenth {last * 1e6:.0f} us, "
            f"ratio {last / first:.2f}; max {s['max_step_s'] * 1e3:.2f} ms",
        ]
        mem = self.memory_bytes
        if len(mem) >= 4:
            q = len(mem) // 4
            out.append(f"traced memory: {mem[q] / 1e6:.2f} MB at 25 %, {mem[-1] / 1e6:.2f} MB at the end "
                       "(the result arrays are allocated before the loop)")
        return out


def long_run(hours: float = 1.0, controller: str = "mpc-qp", dt: float = 0.1) -> LongRunReport:
    """Drive ``hours`` of :func:`back_to_back` cycles with ``controller`` (N = 50, JIS D 0801 limits).

    Parameters
    ----------
    hours : float
        Length of the run [h].
    controller : str
        Registry name of the controller.
    dt : float
        Step [s].
    """
    from mpc_acc.closedloop.scenario import Scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import ControllerConfig, make_controller
    from mpc_acc.limits import PROFILES

    seconds = 3600.0 * hours
    lim = PROFILES["jis-d0801"]
    cfg = ControllerConfig(dt=dt, horizon=50, limits=lim, v_set=40.0, detection_range=250.0)
    leader = TraceLeader(back_to_back(dt, seconds))
    sc = Scenario(name="hour", v0=0.0, a0=0.0, gap0=8.0, leader=leader, duration=seconds, dt=dt, limits=lim,
                  controller=controller, config=cfg)
    ctrl = make_controller(controller, cfg)
    mem: list[int] = []
    tracemalloc.start()

    def progress(k: int, n: int) -> None:
        if k % max(n // 20, 1) == 0:
            mem.append(tracemalloc.get_traced_memory()[0])

    try:
        res = simulate(sc, ctrl, progress=progress)
    finally:
        tracemalloc.stop()
    st = res.step_time
    tenth = max(st.size // 10, 1)
    uncounted = sum(1 for mo in res.modes if mo == "fallback") - res.solver["fallbacks"]
    return LongRunReport(controller=controller, steps=int(res.t.size), dt=dt, metrics=res.metrics, solver=res.solver,
                         uncounted_fallbacks=int(uncounted), collision=bool(res.collision),
                         step_median_first_s=float(np.median(st[:tenth])),
                         step_median_last_s=float(np.median(st[-tenth:])), memory_bytes=tuple(mem))
