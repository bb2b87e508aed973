"""Step time of one controller in two source trees, measured in one run (A/B, interleaved).

    python scripts/ab_step_time.py --a /path/to/old/checkout --b . [--controller mpc-qp]
                                   [--scenarios leader_brake,stop_and_go] [--repeats 7] [--horizon 50]

Each repeat runs every scenario once in a fresh process per tree, alternating
A and B so that the machine's drift hits both alike. Prints, per scenario and
tree, the median over repeats of the per-run median step time, and the p99 and
max over all steps, with the B/A ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

CHILD = r"""
import json, sys
import numpy as np
name, ctrl, horizon = sys.argv[1], sys.argv[2], sys.argv[3]
try:
    from mpc_acc import load_scenario, simulate
    from mpc_acc.catalog import shipped_path
    path = shipped_path(name)
except ImportError:  # a tree from before the layout of issue 11
    from pathlib import Path
    import mpc_acc
    from mpc_acc.scenario import load_scenario
    from mpc_acc.simulate import simulate
    path = Path(mpc_acc.__file__).resolve().parents[1] / "problems" / f"{name}.toml"
res = simulate(load_scenario(path, [f"controller.horizon={horizon}"]), ctrl)
print(json.dumps([float(x) for x in np.asarray(res.step_time)]))
"""


def _run(tree: str, scenario: str, controller: str, horizon: int) -> np.ndarray:
    env = {**os.environ, "PYTHONPATH": os.path.abspath(tree), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", CHILD, scenario, controller, str(horizon)], env=env,
                         capture_output=True, text=True, check=True, cwd=os.path.abspath(tree))
    return np.asarray(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="the baseline tree (a checkout's root)")
    ap.add_argument("--b", required=True, help="the tree to compare")
    ap.add_argument("--controller", default="mpc-qp")
    ap.add_argument("--scenarios", default="leader_brake,stop_and_go")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--horizon", type=int, default=50)
    args = ap.parse_args()
    names = args.scenarios.split(",")
    runs: dict[tuple[str, str], list[np.ndarray]] = {(s, t): [] for s in names for t in "AB"}
    for _ in range(args.repeats):
        for s in names:
            for label, tree in (("A", args.a), ("B", args.b)):
                runs[(s, label)].append(_run(tree, s, args.controller, args.horizon))
    print(f"{args.controller}, N = {args.horizon}, {args.repeats} repeats; step times in us")
    print(f"{'scenario':14s} {'tree':4s} {'median':>8s} {'p99':>8s} {'max':>9s} {'B/A median':>11s}")
    for s in names:
        med = {}
        for label in "AB":
            per_run = [float(np.median(r)) for r in runs[(s, label)]]
            pooled = np.concatenate(runs[(s, label)])
            med[label] = float(np.median(per_run))
            print(f"{s:14s} {label:4s} {med[label] * 1e6:8.1f} {np.percentile(pooled, 99) * 1e6:8.1f} "
                  f"{pooled.max() * 1e6:9.1f}" + (f" {med['B'] / med['A']:11.3f}" if label == "B" else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
