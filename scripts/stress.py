"""Reliability table: random leaders inside the envelope, observation faults, fuzzed inputs.

    python scripts/stress.py [--cases 2000] [--fault-cases 200] [--fuzz 1000] [--workers 2] [--duration 20]

Prints one table (and writes it as JSON with --json PATH).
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

COLS = ("cases", "collisions", "limit_violations", "emergencies", "failures", "fallbacks", "deadline_misses",
        "nan", "crashes", "slow_recovery", "max_step_s", "seconds")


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
    args = ap.parse_args()
    names = args.controllers.split(",")
    rows = []
    inside = stress(names, args.cases, args.seed, args.duration, faults=False, workers=args.workers)
    rows += [(f"{n} inside envelope", inside[n]) for n in names]
    if args.fault_cases:
        faulty = stress(names, args.fault_cases, args.seed + 10**6, args.duration, faults=True, workers=args.workers)
        rows += [(f"{n} observation faults", faulty[n]) for n in names]
    with tempfile.TemporaryDirectory() as tmp:
        fz = fuzz(sorted(shipped_dir().glob("*.toml")), args.fuzz, args.seed, Path(tmp), main=cli_main)
    clean = sum(r.clean for r in fz)
    print(f"{'run':32s} " + " ".join(f"{c:>16s}" for c in COLS))
    for label, t in rows:
        print(f"{label:32s} " + " ".join(f"{t.get(c, 0):16.4g}" if isinstance(t.get(c), float) else
                                         f"{t.get(c, 0):16d}" for c in COLS))
    print(f"fuzzed inputs: {len(fz)}, refused cleanly or succeeded: {clean}, not cleanly: {len(fz) - clean}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": dict(rows), "fuzz": {"tried": len(fz), "clean": clean}},
                                              indent=2))
    bad = sum(t["collisions"] + t["limit_violations"] + t["nan"] + t["crashes"] for _, t in rows[: len(names)])
    return 0 if bad == 0 and clean == len(fz) else 1


if __name__ == "__main__":
    raise SystemExit(main())
