"""Fuzz the CLI with mutated problem and scenario files: ``python scripts/fuzz_inputs.py [-n 1000] [--seed 0]``."""

from __future__ import annotations

import argparse
import collections
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from mpc_acc.catalog import shipped_dir
from mpc_acc.cli import main as cli_main
from mpc_acc.tools.fuzz import fuzz


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    files = sorted(shipped_dir().glob("*.toml"))
    with tempfile.TemporaryDirectory() as tmp:
        res = fuzz(files, args.n, args.seed, Path(tmp), main=cli_main)
    status = collections.Counter(r.status for r in res)
    bad = [r for r in res if not r.clean]
    print(f"mutations: {len(res)}  exit status counts: {dict(status)}")
    print(f"refused cleanly or succeeded: {len(res) - len(bad)}  not cleanly: {len(bad)}")
    for r in bad[:20]:
        print(f"  {r.mutation.base} {r.mutation.name}: status {r.status}: {r.error[:200]}")
    return 0 if not bad else 1


if __name__ == "__main__":
    raise SystemExit(main())
