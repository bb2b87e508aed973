"""Run every controller on every shipped scenario; write figures and a metrics table.

    python scripts/closed_loop_demo.py [--out DIR] [--duration S] [--controllers a,b] [--scenarios x,y]

``--duration`` cuts every run short (CI uses a few seconds).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.catalog import shipped_path
from mpc_acc.tools.compare import compare

SCENARIOS = ("closed_loop_approach", "leader_brake", "stop_and_go", "sine_leader", "cut_in", "udds", "us06",
             "real_trip")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="out/closed_loop")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--controllers", default=None, help="comma-separated registry names (default: all)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = ap.parse_args()
    files = [shipped_path(s) for s in args.scenarios.split(",")]
    ctrls = args.controllers.split(",") if args.controllers else None
    rows = compare(files, ctrls, args.out, duration=args.duration)
    for r in rows:
        print(f"{r['scenario']:22s} {r['controller']:8s} collisions {r['collisions']}  min gap {r['min_gap']:.3g} m"
              f"  violations {r['violations_commanded']}  median step {r['median_step_us']:.0f} us")
    print(f"wrote {args.out}/metrics.md, metrics.csv and one figure per scenario")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
