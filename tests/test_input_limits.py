"""Issue 13, bad input: every class refused in one line with exit status 2, or handled.

Extreme numbers in every field with a physical minimum, the memory a run may ask
for, special and deep files, traces with extreme times, speeds and sizes, the
solver-failure exit status, a non-finite leader, and the collision's sample.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace

import pytest

from mpc_acc.cli import main
from mpc_acc.closedloop import simulation as simulation_module
from mpc_acc.closedloop.leaders import Leader
from mpc_acc.closedloop.leaders.trace_files import TRACE_MAX_ROWS
from mpc_acc.closedloop.result import MAX_FAILURE_SHARE
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.errors import RunError

SUBNORMAL = "5e-324"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, *argv: str, field: str) -> str:
    rc, _, err = run(capsys, *argv)
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, (rc, err)
    assert field in err, err
    return err


@pytest.mark.parametrize(("base", "setting", "allowed"), [
    ("paper_approach", "driver.d", "[0.5, 15]"), ("paper_approach", "driver.d_l", "[0.5, 15]"),
    ("paper_approach", "driver.p", "[0.1, 50]"), ("paper_approach", "driver.tf", "[0.1, 3600]"),
    ("paper_approach", "leader.gap", "[0.1, 10000]"),
    ("stop_and_go", "leader.go_accel", "[0.05, 10]"), ("stop_and_go", "leader.decel", "[0.05, 15]"),
    ("leader_brake", "leader.decel", "[0.05, 15]"), ("sine_leader", "leader.period", "[1, 1e+06]"),
    ("cut_in", "leader.cut_in_gap", "[0.1, 1000]"), ("udds", "leader.trace_max_accel", "[0.05, 15]"),
    ("udds", "leader.trace_max_decel", "[0.05, 15]"), ("leader_brake", "simulation.dt", "[0.001, 1]"),
    ("leader_brake", "follower.lag", "0 or a finite number in [0.001, 2]"),
    ("leader_brake", "controller.detection_range", "[1, 10000]"), ("leader_brake", "driver.p", "[0.1, 50]"),
])
def test_a_subnormal_value_is_refused_with_its_range(capsys, base, setting, allowed):
    cmd = "solve" if base == "paper_approach" else "simulate"
    err = refused(capsys, cmd, base, "--set", f"{setting}={SUBNORMAL}", field=setting)
    assert SUBNORMAL in err and allowed in err


def test_s3_the_nan_leader_of_a_tiny_go_accel_is_refused_and_the_smallest_legal_one_runs(capsys):
    refused(capsys, "simulate", "stop_and_go", "--set", "leader.go_accel=5e-324", field="leader.go_accel")
    rc, out, _ = run(capsys, "simulate", "stop_and_go", "--controller", "minjerk", "--set", "leader.go_accel=0.05",
                     "--set", "simulation.duration=40", "--json")
    m = json.loads(out)["metrics"]
    assert rc == 0 and all(isinstance(m[k], float) and math.isfinite(m[k]) for k in ("min_gap", "final_gap"))


@pytest.mark.parametrize("overrides", [
    ["simulation.dt=1e-9"],  # was a MemoryError
    ["simulation.duration=36000", "simulation.dt=0.01"],  # 3.6 million steps
])
def test_a_run_asking_for_too_many_steps_is_refused_before_it_allocates(capsys, overrides):
    sets = [a for o in overrides for a in ("--set", o)]
    refused(capsys, "simulate", "leader_brake", *sets, field="simulation.dt")


def test_the_reaching_time_from_p_is_bounded_too(capsys):
    # dv = 1e-13 m/s: tf = p L / dv = 4e15 s, the quintic's coefficients underflow and overflow.
    err = refused(capsys, "solve", "paper_approach", "--set", "follower.speed=10.0000000000001", field="driver.p")
    assert "gives tf" in err


def test_a_sine_leader_faster_than_any_vehicle_is_refused(capsys):
    err = refused(capsys, "simulate", "sine_leader", "--set", "leader.period=1", "--set", "leader.amplitude=10",
                  field="leader.amplitude")
    assert "m/s^2" in err


@pytest.mark.parametrize("content", [
    "a = " + "[" * 1000 + "]" * 1000 + "\n",  # was a RecursionError
    "a = " + "{b = " * 1000 + "1" + "}" * 1000 + "\n",
    "# comment\n" * 110_000,  # 1.1 MB
])
def test_deep_and_huge_toml_files_are_one_line(tmp_path, capsys, content):
    f = tmp_path / "deep.toml"
    f.write_text(content)
    for cmd in ("solve", "simulate"):
        refused(capsys, cmd, str(f), field=str(f))


def test_deep_set_values_are_one_line(capsys):
    err = refused(capsys, "simulate", "leader_brake", "--set", "leader.gap=" + "[" * 1000 + "]" * 1000,
                  field="--set leader.gap")
    assert len(err) < 300  # the value is shortened in the message


@pytest.mark.parametrize("kind", ["fifo", "zero"])
def test_a_fifo_or_a_device_as_problem_or_trace_file_is_refused_at_once(tmp_path, capsys, kind):
    path = tmp_path / kind
    if kind == "fifo":
        os.mkfifo(path)  # reading it would block for ever
    else:
        path.symlink_to("/dev/zero")  # reading it would exhaust memory
    refused(capsys, "simulate", str(path), field=str(path))
    refused(capsys, "simulate", "udds", "--set", f"leader.trace={path}", "--controller", "minjerk", field=str(path))


@pytest.mark.parametrize(("body", "needle"), [
    ("t,v\n0,1\n1e7,1\n", "spans 1e+07 s"),  # a 17-byte trace once asked for 1e8 samples, 6.3 GB
    ("t,v\n0,1\n1e308,1\n", "spans 1e+308 s"),
    ("t,v\n-1e308,1\n1e308,1\n", "spans inf s"),
    ("t,v\n0,1\n1,1e308\n", "at most 70 m/s"),
    ("t,speed_kph\n0,1\n1,300\n", "at most 70 m/s"),
    ("t,v\n0,1\n36000,1\n", "samples, more than"),  # at dt = 0.001: 3.6e7 samples
    ('t,v\n0,"' + "x" * 200_000 + '"\n', "not a CSV file"),
])
def test_traces_with_extreme_times_speeds_and_sizes_are_refused(tmp_path, capsys, body, needle):
    f = tmp_path / "trace.csv"
    f.write_text(body)
    err = refused(capsys, "simulate", "udds", "--set", f"leader.trace={f}", "--set", "simulation.dt=0.001",
                  "--set", "simulation.duration=1", "--controller", "minjerk", field=str(f))
    assert needle in err


def test_a_trace_with_too_many_rows_is_refused_before_parsing(tmp_path, capsys):
    f = tmp_path / "trace.csv"
    f.write_text("t,v\n" + "0,1\n" * (TRACE_MAX_ROWS + 2))
    assert "too many" in refused(capsys, "simulate", "udds", "--set", f"leader.trace={f}", field=str(f))


# -- what a run reports ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _NanLeader(Leader):
    """A leader whose state turns NaN after 0.5 s (what a subnormal parameter once did)."""

    name: str = "nan"

    def state(self, t: float) -> tuple[float, float, float]:
        return (20.0 * t, 20.0, 0.0) if t < 0.5 else (math.nan, math.nan, 0.0)


def test_a_non_finite_leader_stops_the_run_with_an_error(capsys, monkeypatch):
    sc = replace(load_scenario("closed_loop_approach"), leader=_NanLeader(), duration=2.0)
    with pytest.raises(RunError, match=r"leader's state is not finite at t = 0\.5 s"):
        simulate(sc, "minjerk")
    monkeypatch.setattr("mpc_acc.closedloop.scenario.load_scenario", lambda *a, **k: sc)
    rc, out, err = run(capsys, "simulate", "closed_loop_approach", "--json")
    assert rc == 3 and out == "" and "not finite" in err and err.count("\n") == 1


def test_a_collision_run_includes_the_colliding_sample():
    res = simulate(load_scenario("leader_brake"), "helly")  # Helly hits the braking leader
    assert res.collision and res.gap[-1] <= 0.0 and res.t[-1] == res.collision_time
    assert res.metrics["min_gap"] <= 0.0 and res.metrics["final_gap"] <= 0.0
    assert res.gap[-2] > 0.0 and len(res.modes) == res.t.size - 1 == res.solver["steps"]
    doc = res.to_dict()
    assert doc["steps"] == res.solver["steps"] and doc["duration"] == res.collision_time
    assert all(math.isfinite(v) for v in res.columns()["accel_cmd_mps2"])


@pytest.mark.parametrize(("failures", "status"), [(0, 0), (3, 0), (4, 3), (40, 3)])
def test_simulate_exits_3_when_more_than_1_percent_of_the_steps_failed(capsys, monkeypatch, failures, status):
    real = simulation_module.simulate

    def failing(*args, **kwargs):
        res = real(*args, **kwargs)
        res.solver["failures"] = failures  # 300 steps: 3 is 1 %, 4 is more
        return res

    monkeypatch.setattr(simulation_module, "simulate", failing)
    rc, out, err = run(capsys, "simulate", "leader_brake", "--set", "simulation.duration=30", "--json")
    doc = json.loads(out)
    assert doc["solver"]["steps"] == 300 and MAX_FAILURE_SHARE == 0.01
    assert rc == status and doc["solver_ok"] is (status == 0)
    assert ("failed on" in err) is (status == 3)
