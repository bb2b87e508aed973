"""A fixed-seed sample of the CLI fuzzer (scripts/fuzz_inputs.py runs >= 1000)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from mpc_acc.cli import main as cli_main
from mpc_acc.tools.fuzz import CLASSES, Case, cases, fuzz, fuzz_classes, mutations, run_case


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


# -- the classes of issue 13 ------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", CLASSES)
def test_a_sample_of_each_class_ends_cleanly(tmp_path, kind):
    # 8 cases a class, about 20 s in all; scripts/fuzz_inputs.py runs hundreds
    out = fuzz_classes(8, seed=13, workdir=tmp_path, main=cli_main, command=(sys.executable, "-m", "mpc_acc.cli"),
                       kinds=(kind,), timeout=60.0)
    bad = [(r.case.name, r.problem, r.status, r.detail) for r in out if not r.clean]
    assert len(out) == 8 and not bad, bad[:5]


def test_cases_are_reproducible_and_dealt_over_the_classes():
    a = [(c.kind, c.name, c.argv) for c in cases(20, seed=5)]
    assert a == [(c.kind, c.name, c.argv) for c in cases(20, seed=5)]
    assert [k for k, _, _ in a[:5]] == list(CLASSES)


def _fake(behaviour):
    def entry(argv):
        return behaviour(argv)

    return entry


GOOD = {"metrics": dict.fromkeys(("min_gap", "final_gap", "min_accel", "max_accel", "max_abs_jerk", "rms_jerk"), 1.0)}


def _json_print(doc, then=lambda argv: None):
    def behaviour(argv):
        then(argv)
        print(json.dumps(doc))
        return 0

    return behaviour


@pytest.mark.parametrize(("behaviour", "problem"), [
    (_json_print(GOOD), ""),
    (lambda argv: 0, "not JSON"),  # --json and nothing on stdout
    (lambda argv: (_ for _ in ()).throw(RuntimeError("escaped")), "traceback"),
    (lambda argv: time.sleep(5), "hang"),
    (lambda argv: os.write(1, b"OSQP says hello\n") and 0, "not JSON"),  # below Python: the fd is captured
    (_json_print({"metrics": {"min_gap": None}}), "NaN as success"),
    (_json_print({**GOOD, "collision": True}), "NaN as success"),  # min_gap 1 > 0 with a collision
    (lambda argv: 1, "exit status"),
    (lambda argv: print("one\ntwo", file=sys.stderr) or 2, "message"),
    (_json_print(GOOD, lambda argv: warnings.warn("overflow", RuntimeWarning, stacklevel=1)), "warning"),
    (_json_print(GOOD, lambda argv: (Path(argv[-2]).parent / ".x.abcdefgh.tmp").write_text("")), "temp left"),
])
def test_the_judge_finds_every_problem(tmp_path, behaviour, problem):
    case = Case("json", "0:fake", ("simulate", "x", "--csv", "{dir}/out.csv", "--json"), expect=(0, 2, 3))
    out = run_case(case, tmp_path, _fake(behaviour), timeout=0.5)
    assert out.problem == problem, out


def test_a_file_size_limit_case_runs_as_a_subprocess(tmp_path):
    case = Case("outputs", "0:fsize", ("simulate", "closed_loop_approach", "--controller", "minjerk", "--set",
                                       "simulation.duration=3", "--csv", "{dir}/big.out"), fsize=2048, expect=(2,))
    out = run_case(case, tmp_path, cli_main, command=(sys.executable, "-m", "mpc_acc.cli"))
    assert out.clean and out.status == 2 and "File too large" in out.detail, out
