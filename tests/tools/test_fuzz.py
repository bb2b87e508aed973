"""A fixed-seed sample of the CLI fuzzer (scripts/fuzz_inputs.py runs >= 1000)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mpc_acc.cli import main as cli_main
from mpc_acc.tools.fuzz import fuzz, mutations


def test_fuzzed_inputs_end_cleanly(tmp_path, problems_dir):
    files = sorted(Path(problems_dir).glob("*.toml"))
    res = fuzz(files, 150, seed=1234, workdir=tmp_path, main=cli_main)
    bad = [(r.mutation.name, r.mutation.base, r.status, r.error) for r in res if not r.clean]
    assert not bad, bad[:5]
    statuses = {r.status for r in res}
    assert 2 in statuses and 0 in statuses  # both refusals and successes occur


def test_mutations_are_reproducible(problems_dir):
    files = sorted(Path(problems_dir).glob("*.toml"))
    a = [m.name for m in mutations(files, 30, seed=7)]
    b = [m.name for m in mutations(files, 30, seed=7)]
    assert a == b and len(set(a)) == 30


def test_fuzz_runs_the_entry_point_it_is_given(tmp_path, problems_dir):
    files = sorted(Path(problems_dir).glob("*.toml"))
    calls: list[list[str]] = []

    def entry(argv):
        calls.append(list(argv))
        if len(calls) == 2:
            raise RuntimeError("escaped")  # an exception escaping the entry point is not clean
        return 2 if len(calls) == 3 else 0  # status 2 without a one-line error is not clean either

    res = fuzz(files, 4, seed=3, workdir=tmp_path, main=entry)
    assert len(calls) == 4 and all(c[-1] == "--json" for c in calls)
    assert [r.clean for r in res] == [True, False, False, True]
    assert res[1].status is None and "RuntimeError: escaped" in res[1].error


def test_importing_the_fuzzer_does_not_import_the_cli():
    code = "import sys, mpc_acc.tools.fuzz; print('mpc_acc.cli' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
