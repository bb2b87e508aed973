"""Benchmark the controllers' per-step cost against do-mpc; see mpc_acc/tools/bench.

    python scripts/bench.py [--short] [--out DIR] [--repeats N]

The same as ``mpc-acc bench``. Exit status 0, 1 if a behaviour check failed, 2 for bad arguments.
"""

from __future__ import annotations

from mpc_acc.tools.bench import main

if __name__ == "__main__":
    raise SystemExit(main())
