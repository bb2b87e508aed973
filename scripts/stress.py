"""Reliability table: random leaders inside the envelope, observation faults, fuzzed inputs.

    python scripts/stress.py [--cases 2000] [--fault-cases 200] [--fuzz 1000] [--workers 2] [--duration 20]
                             [--lags 0,0.3,0.5]

Prints one table, a row per controller and actuator lag (and writes it as JSON
with --json PATH). Violations are steps: commanded (what the plant receives)
and realised acceleration and jerk; fail/1e4 is solver failures per 10^4 steps;
crashes are exceptions. Observation faults and the fuzzer run at lag 0.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.catalog import shipped_dir
from mpc_acc.cli import main as cli_main
from mpc_acc.tools.fuzz import fuzz
from mpc_acc.tools.stress import stress

COLS = ("cases", "steps", "collisions", "commanded_accel", "commanded_jerk", "realised_accel", "realised_jerk",
        "emergencies", "failures", "fail_per_1e4", "fallbacks", "deadline_misses", "nan", "crashes", "slow_recovery",
        "max_step_s", "seconds")
HEAD = ("cases", "steps", "coll", "cmd_acc", "cmd_jerk", "real_acc", "real_jerk", "emerg", "fail", "fail/1e4",
        "fallb", "deadl", "nan", "crashes", "slow_rec", "max_step_s", "seconds")


def _cell(value: object) -> str:
    return f"{value:10.4g}" if isinstance(value, float) else f"{value:10d}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controllers", default="mpc-qp,mpc-nlp")
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--fault-cases", type=int, default=200)
    ap.add_argument("--fuzz", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--lags", default="0", help="actuator lags [s], comma separated, e.g. 0,0.3,0.5")
    args = ap.parse_args()
    names = args.controllers.split(",")
    lags = [float(x) for x in args.lags.split(",")]
    rows = []
    for lag in lags:
        inside = stress(names, args.cases, args.seed, args.duration, faults=False, workers=args.workers, lag=lag)
        rows += [(f"{n} inside, lag {lag:g} s", inside[n]) for n in names]
    n_inside = len(rows)
    if args.fault_cases:
        faulty = stress(names, args.fault_cases, args.seed + 10**6, args.duration, faults=True, workers=args.workers)
        rows += [(f"{n} observation faults", faulty[n]) for n in names]
    with tempfile.TemporaryDirectory() as tmp:
        fz = fuzz(sorted(shipped_dir().glob("*.toml")), args.fuzz, args.seed, Path(tmp), main=cli_main)
    clean = sum(r.clean for r in fz)
    for _, t in rows:
        t["fail_per_1e4"] = 1e4 * t["failures"] / t["steps"] if t.get("steps") else 0.0
    print(f"{'run':32s} " + " ".join(f"{c:>10s}" for c in HEAD))
    for label, t in rows:
        print(f"{label:32s} " + " ".join(_cell(t.get(c, 0)) for c in COLS))
    print(f"fuzzed inputs: {len(fz)}, refused cleanly or succeeded: {clean}, not cleanly: {len(fz) - clean}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": dict(rows), "fuzz": {"tried": len(fz), "clean": clean}},
                                              indent=2))
    bad = sum(t["collisions"] + t["limit_violations"] + t["realised_accel"] + t["realised_jerk"] + t["nan"]
              + t["crashes"] for _, t in rows[:n_inside])
    return 0 if bad == 0 and clean == len(fz) else 1


if __name__ == "__main__":
    raise SystemExit(main())
