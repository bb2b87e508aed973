"""A fixed-seed sample of the CLI fuzzer (scripts/fuzz_inputs.py runs >= 1000)."""

from __future__ import annotations

from pathlib import Path

from mpc_acc.tools.fuzz import fuzz, mutations


def test_fuzzed_inputs_end_cleanly(tmp_path, problems_dir):
    files = sorted(Path(problems_dir).glob("*.toml"))
    res = fuzz(files, 150, seed=1234, workdir=tmp_path)
    bad = [(r.mutation.name, r.mutation.base, r.status, r.error) for r in res if not r.clean]
    assert not bad, bad[:5]
    statuses = {r.status for r in res}
    assert 2 in statuses and 0 in statuses  # both refusals and successes occur


def test_mutations_are_reproducible(problems_dir):
    files = sorted(Path(problems_dir).glob("*.toml"))
    a = [m.name for m in mutations(files, 30, seed=7)]
    b = [m.name for m in mutations(files, 30, seed=7)]
    assert a == b and len(set(a)) == 30
