"""Problem files, validation, --set overrides and the CLI (solve, verify)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mpc_acc.approach.problem import load_approach
from mpc_acc.cli import main
from mpc_acc.errors import InputError, ProblemError

PAPER = """
[follower]
speed = 20.0
[leader]
gap = 200.0
speed = 10.0
[driver]
P = 6.0
tau_d = 1.0
p = 2.367
[limits]
profile = "jis-d0801"
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_shipped_problems_load(problems_dir):
    for name in ("paper_approach", "accelerating_leader", "hard_approach"):
        ap = load_approach(problems_dir / f"{name}.toml")
        assert ap.name == name and ap.tf > 0


def test_defaults_and_override_replaces_partner(tmp_path):
    f = write(tmp_path, PAPER)
    ap = load_approach(f)
    assert ap.a_f0 == 0.0 and ap.d == ap.d_l
    ap2 = load_approach(f, ["driver.tf=30"])
    assert ap2.p is None and ap2.tf == 30.0
    ap3 = load_approach(f, ["driver.tf=30", "driver.p=2.0"])
    assert ap3.tf_given is None and ap3.p == 2.0
    assert load_approach(f, ["limits.profile=none"]).limits.name == "none"


@pytest.mark.parametrize(
    ("text", "overrides", "needles"),
    [
        (PAPER.replace("gap = 200.0\n", ""), [], ["leader.gap", "missing"]),
        (PAPER.replace("gap = 200.0", "gap = nan"), [], ["leader.gap", "nan", "not finite"]),
        (PAPER.replace("gap = 200.0", "gap = -5.0"), [], ["leader.gap", "-5.0", "[0.1, 10000] m"]),
        (PAPER.replace('"jis-d0801"', '"iso-9999"'), [], ["limits.profile", "iso-9999", "jis-d0801"]),
        (PAPER.replace("speed = 20.0", "speed = [20"), [], ["malformed TOML"]),
        (PAPER.replace("speed = 20.0", 'speed = "fast"'), [], ["follower.speed", "expected a number"]),
        (PAPER + "\n[extra]\nx = 1\n", [], ["unknown section", "extra"]),
        (PAPER.replace("p = 2.367", "p = 2.367\nq = 1"), [], ["driver.q", "unknown field"]),
        (PAPER, ["driver.foo=1"], ["--set", "driver.foo"]),
        (PAPER, ["nosuch.x=1"], ["--set", "nosuch"]),
        (PAPER, ["driver.p"], ["--set", "section.field=value"]),
        (PAPER, ["driver.p=abc"], ["driver.p", "abc", "expected a number"]),
        (PAPER, ["leader.gap=10"], ["leader.gap", "L <= 0"]),
        (PAPER, ["follower.speed=5"], ["follower.speed", "faster than the leader"]),
        (PAPER.replace("p = 2.367", "p = 2.367\ntf = 30"), [], ["both p and tf"]),
        (PAPER.replace("p = 2.367", ""), [], ["driver.p", "missing"]),
        (PAPER, ["leader.accel=-1.0"], ["leader.accel", "would stop"]),
        ("", [], ["empty file"]),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, text, overrides, needles):
    f = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_approach(f, overrides)
    msg = str(info.value)
    for n in needles:
        assert n in msg, (n, msg)
    args = ["solve", str(f)] + [a for o in overrides for a in ("--set", o)]
    rc, _, err = run_cli(capsys, *args)
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(f) in err or "--set" in err


def test_problem_error_names_file_field_value_range(tmp_path):
    f = write(tmp_path, PAPER.replace("tau_d = 1.0", "tau_d = 12.0"))
    with pytest.raises(ProblemError) as info:
        load_approach(f)
    e = info.value
    assert e.field == "driver.tau_d" and e.value == 12.0 and "[0, 10] s" in e.allowed
    assert str(f) in str(e)


def test_binary_and_missing_files(tmp_path, capsys):
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00garbage\x80")
    rc, _, err = run_cli(capsys, "solve", str(f))
    assert rc == 2 and "not UTF-8" in err
    rc, _, err = run_cli(capsys, "solve", str(tmp_path / "nope.toml"))
    assert rc == 2 and "no such file" in err


def test_solve_json_closed_form(problems_dir, capsys):
    rc, out, _ = run_cli(capsys, "solve", str(problems_dir / "paper_approach.toml"), "--json")
    assert rc == 0
    d = json.loads(out)
    for key in ("method", "status", "tf", "cost", "solve_time_s"):
        assert key in d
    s = d["summary"]
    for key in ("min_accel", "t_min_accel", "max_accel", "max_abs_jerk", "final_gap", "final_rel_speed",
                "final_rel_accel"):
        assert key in s
    assert s["final_gap"] == pytest.approx(16.0, abs=1e-9)
    assert d["tf"] == pytest.approx(2.367 * 184 / 10)


def test_solve_collocation_outputs(problems_dir, tmp_path, capsys):
    png, csv = tmp_path / "h.png", tmp_path / "h.csv"
    rc, out, _ = run_cli(capsys, "solve", str(problems_dir / "hard_approach.toml"), "--method", "collocation",
                         "--json", "--plot", str(png), "--csv", str(csv))
    assert rc == 0
    d = json.loads(out)
    assert d["status"] == "Solve_Succeeded" and set(d["active_constraints"]) >= {"accel_min"}
    assert d["summary"]["min_accel"] >= -3.0 - 1e-6 and d["limits_ok"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:3] == ["t_s", "x_m", "v_mps"]
    assert not list(tmp_path.glob(".*.tmp"))


def test_solver_failure_exit_3_without_nan(tmp_path, capsys):
    f = write(tmp_path, PAPER.replace("p = 2.367", "tf = 3.0").replace("gap = 200.0", "gap = 60.0")
              .replace("speed = 20.0", "speed = 40.0").replace("speed = 10.0", "speed = 0.0"))
    rc, out, _ = run_cli(capsys, "solve", str(f), "--method", "collocation", "--json")
    assert rc == 3
    assert "NaN" not in out and "Infinity" not in out
    assert json.loads(out)["success"] is False


def test_verify_json(capsys, problems_dir):
    files = [str(problems_dir / f"{n}.toml") for n in ("paper_approach", "accelerating_leader", "hard_approach")]
    rc, out, _ = run_cli(capsys, "verify", *files, "--json")
    d = json.loads(out)
    assert rc == 0 and d["passed"] is True
    by = {c["name"]: c for c in d["cases"]}
    for name in ("paper_approach", "accelerating_leader"):
        e = by[name]["max_abs_err"]
        assert not by[name]["limits_bind"]
        assert e["x"] <= 1e-6 and e["v"] <= 1e-6 and e["a"] <= 1e-6
    assert by["hard_approach"]["limits_bind"] and by["hard_approach"]["passed"]
    orders = [r["order"]["x"] for r in d["convergence"]["rows"][1:]]
    assert all(1.8 < o < 2.2 for o in orders)


def test_console_script_runs(problems_dir):
    r = subprocess.run([sys.executable, "-m", "mpc_acc.cli", "solve", str(problems_dir / "paper_approach.toml")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "tf = 43.5528" in r.stdout
