"""Regression harness: every shipped scenario with every controller, arrays and solve-path counts.

Run before and after a change that must not change behaviour::

    python scripts/regression.py --out before.npz          # on the old commit
    python scripts/regression.py --out after.npz --compare before.npz

``--compare`` prints, per run, whether the arrays are bit-identical (else the
largest difference) and whether the solver-status counts are equal, and exits 1
on any difference. ``--duration S`` caps every run at S seconds (the test suite
uses a short cap; see ``tests/test_regression.py``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mpc_acc.tools.regression import compare_runs, run_all


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="write the runs to this .npz")
    ap.add_argument("--compare", type=Path, help="compare with this earlier .npz")
    ap.add_argument("--duration", type=float, default=None, help="cap every run at this many seconds")
    args = ap.parse_args()
    arrays, meta = run_all(duration=args.duration, progress=lambda key: print(key, flush=True))
    np.savez_compressed(args.out, **arrays, __meta__=np.array(json.dumps(meta)))
    print(f"wrote {args.out}: {len(meta['runs'])} runs")
    if args.compare is None:
        return 0
    with np.load(args.compare) as old:
        old_arrays = {k: old[k] for k in old.files if k != "__meta__"}
        old_meta = json.loads(str(old["__meta__"]))
    report = compare_runs(old_arrays, old_meta, arrays, meta)
    for line in report.lines:
        print(line)
    print(f"{report.identical} of {report.total} runs bit-identical, "
          f"{report.status_equal} with equal solve-path counts")
    return 0 if report.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
