"""libsumo (or TraCI) loop overhead per step and per vehicle, beside the controllers.

    python scripts/sumo_bench.py [--backend libsumo|traci] [--repeat 3]

Runs the all-Krauss ring (22 vehicles SUMO drives: reads and records only), the
ring with every vehicle the library's ``idm`` (the cheapest controller: reads,
plant, write-back) and the lone mpc-qp follower behind UDDS, and prints the
median and p99 of the per-step overhead (everything but the controllers'
``step``) and the part of it beyond SUMO's own ``simulationStep``, per vehicle.
"""

from __future__ import annotations

import argparse

import numpy as np

from mpc_acc.sumo.bridge import run_sumo
from mpc_acc.sumo.scenario import load_sumo_scenario

CASES = (
    ("ring, 22 Krauss", "ring", ["sumo.control_every=0", "simulation.duration=120"], None),
    ("ring, 22 library idm", "ring", ["sumo.control_every=1", "simulation.duration=120"], "idm"),
    ("straight, 1 mpc-qp behind UDDS", "straight_udds", ["simulation.duration=300"], None),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("libsumo", "traci"), default="libsumo")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"backend {args.backend}; median over {args.repeat} runs of each run's median / p99 [us]")
    print("| case | vehicles | step | controllers | SUMO step | overhead (p99) | overhead per vehicle |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, name, overrides, ctrl in CASES:
        sc = load_sumo_scenario(name, overrides)
        runs = [run_sumo(sc, controller=ctrl, backend=args.backend) for _ in range(args.repeat)]

        def med(key: str, runs: list = runs) -> float:
            return float(np.median([r.timing[key] for r in runs]))

        n = len(runs[0].vehicles)
        print(f"| {label} | {n} | {med('step_us'):.0f} | {med('controller_us'):.0f} | {med('sumo_step_us'):.0f} "
              f"| {med('overhead_us'):.0f} ({med('overhead_p99_us'):.0f}) | {med('overhead_per_vehicle_us'):.1f} |")


if __name__ == "__main__":
    main()
