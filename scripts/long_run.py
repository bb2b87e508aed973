"""An hour of driving at 10 Hz: the drive cycles and the real trip back to back, with mpc-qp.

    python scripts/long_run.py [--hours 1.0] [--controller mpc-qp] [--dt 0.1]

Checks: zero failures that are not counted, no drift in memory (tracemalloc),
step times that do not grow (median of the last tenth against the first).
Exit status 0 when there is no uncounted fallback and no collision, else 1.
See mpc_acc/tools/long_run.py.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.tools.long_run import long_run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--controller", default="mpc-qp")
    ap.add_argument("--dt", type=float, default=0.1)
    args = ap.parse_args()
    report = long_run(args.hours, args.controller, args.dt)
    print("\n".join(report.lines()))
    return 0 if report.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
