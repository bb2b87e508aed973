"""An hour of driving at 10 Hz: the drive cycles and the real trip back to back, with mpc-qp.

    python scripts/long_run.py [--hours 1.0] [--controller mpc-qp]

Checks: zero failures that are not counted, no drift in memory (tracemalloc),
step times that do not grow (median of the last tenth against the first).
"""

from __future__ import annotations

import argparse
import os
import tracemalloc

import numpy as np

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.closedloop.leaders import Trace, TraceLeader, load_trace
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, make_controller
from mpc_acc.limits import PROFILES

CYCLES = ("udds", "us06", "hwfet", "wltc_3b", "tsdc_trip_42648")


def back_to_back(dt: float, seconds: float) -> Trace:
    """The shipped cycles joined end to end (each starts and ends at rest), cut to ``seconds``."""
    parts = [load_trace(name, dt).v for name in CYCLES]
    v = np.concatenate(parts)
    while v.size * dt < seconds:
        v = np.concatenate([v, *parts])
    v = v[: round(seconds / dt) + 1]
    return Trace(name="back_to_back", t=np.arange(v.size) * dt, v=v, dt=dt, source_path="shipped cycles",
                 repairs=(), fmt="generic", n_raw=int(v.size))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--controller", default="mpc-qp")
    ap.add_argument("--dt", type=float, default=0.1)
    args = ap.parse_args()
    seconds = 3600.0 * args.hours
    lim = PROFILES["jis-d0801"]
    cfg = ControllerConfig(dt=args.dt, horizon=50, limits=lim, v_set=40.0, detection_range=250.0)
    leader = TraceLeader(back_to_back(args.dt, seconds))
    sc = Scenario(name="hour", v0=0.0, a0=0.0, gap0=8.0, leader=leader, duration=seconds, dt=args.dt, limits=lim,
                  controller=args.controller, config=cfg)
    ctrl = make_controller(args.controller, cfg)
    mem: list[int] = []
    tracemalloc.start()

    def progress(k: int, n: int) -> None:
        if k % max(n // 20, 1) == 0:
            mem.append(tracemalloc.get_traced_memory()[0])

    res = simulate(sc, ctrl, progress=progress)
    tracemalloc.stop()
    st = res.step_time
    tenth = max(st.size // 10, 1)
    first, last = float(np.median(st[:tenth])), float(np.median(st[-tenth:]))
    m, s = res.metrics, res.solver
    modes = s["modes"]
    uncounted = sum(1 for mo in res.modes if mo == "fallback") - s["fallbacks"]
    print(f"simulated {res.t.size * args.dt:.0f} s in {res.t.size} steps with {args.controller}")
    print(f"collisions {m['collisions']}, commanded limit violations "
          f"{m['limit_violations']['commanded_accel'] + m['limit_violations']['commanded_jerk']}, "
          f"min gap {m['min_gap']:.3f} m, min time gap (established) {m['min_time_gap_settled']}")
    print(f"solver failures {s['failures']}, fallbacks {s['fallbacks']}, uncounted fallbacks {uncounted}, "
          f"shield overrides {s['shield_overrides']}, emergencies {s['emergencies']}, modes {modes}")
    print(f"step time median first tenth {first * 1e6:.0f} us, last tenth {last * 1e6:.0f} us, "
          f"ratio {last / first:.2f}; max {s['max_step_s'] * 1e3:.2f} ms")
    if len(mem) >= 4:
        q = len(mem) // 4
        print(f"traced memory: {mem[q] / 1e6:.2f} MB at 25 %, {mem[-1] / 1e6:.2f} MB at the end "
              "(the result arrays are allocated before the loop)")
    return 0 if uncounted == 0 and not res.collision else 1


if __name__ == "__main__":
    raise SystemExit(main())
