"""Fuzz the CLI: ``python scripts/fuzz_inputs.py [-n 1000] [--cases 500] [--seed 0]``.

``-n`` mutations of the shipped problem and scenario files, then ``--cases``
cases of the input and output classes (:data:`mpc_acc.tools.fuzz.CLASSES`:
extreme numbers, special files, traces, output paths, ``--json`` runs), dealt
out over the classes in turn. Prints the counts per class and every case that
did not end cleanly; exits 1 if any did not.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.catalog import shipped_dir
from mpc_acc.cli import main as cli_main
from mpc_acc.tools.fuzz import CLASSES, PROBLEMS, fuzz, fuzz_classes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=1000, help="mutations of the shipped files")
    ap.add_argument("--cases", type=int, default=None, help="cases of the classes (default: n / 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--classes", default=",".join(CLASSES), help=f"comma-separated subset of {', '.join(CLASSES)}")
    args = ap.parse_args()
    n_cases = args.n // 3 if args.cases is None else args.cases
    kinds = [k for k in args.classes.split(",") if k]
    files = sorted(shipped_dir().glob("*.toml"))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = fuzz(files, args.n, args.seed, Path(tmp), main=cli_main)
        t1 = time.perf_counter()
        out = fuzz_classes(n_cases, args.seed, Path(tmp), main=cli_main,
                           command=(sys.executable, "-m", "mpc_acc.cli"), kinds=kinds)
    t2 = time.perf_counter()
    status = collections.Counter(r.status for r in res)
    bad = [r for r in res if not r.clean]
    print(f"mutations: {len(res)} in {t1 - t0:.0f} s  exit status counts: {dict(status)}")
    print(f"refused cleanly or succeeded: {len(res) - len(bad)}  not cleanly: {len(bad)}")
    for r in bad[:20]:
        print(f"  {r.mutation.base} {r.mutation.name}: status {r.status}: {r.error[:200]}")
    print(f"cases: {len(out)} in {t2 - t1:.0f} s")
    print(f"  {'class':8s} {'cases':>5s} {'exit 0':>6s} {'exit 2':>6s} {'exit 3':>6s}  "
          + "  ".join(f"{p:>{max(len(p), 4)}s}" for p in PROBLEMS))
    for kind in kinds:
        mine = [r for r in out if r.case.kind == kind]
        st = collections.Counter(r.status for r in mine)
        pr = collections.Counter(r.problem for r in mine)
        print(f"  {kind:8s} {len(mine):5d} {st[0]:6d} {st[2]:6d} {st[3]:6d}  "
              + "  ".join(f"{pr[p]:>{max(len(p), 4)}d}" for p in PROBLEMS))
    failed = [r for r in out if not r.clean]
    for r in failed[:40]:
        print(f"  {r.case.name}: {r.problem}: status {r.status}: {r.detail[:300]}")
    return 0 if not bad and not failed else 1


if __name__ == "__main__":
    raise SystemExit(main())
