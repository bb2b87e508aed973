"""Scenarios, the closed loop and the minjerk controller."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.approach.closed_form import solve_closed_form
from mpc_acc.cli import main
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.errors import InputError
from problems import PAPER

SCENARIOS = ["closed_loop_approach", "leader_brake", "stop_and_go", "sine_leader", "cut_in", "udds", "us06",
             "real_trip"]


def _gap_error(problems_dir, dt):
    sc = load_scenario(problems_dir / "closed_loop_approach.toml",
                       ["controller.name=minjerk", f"simulation.dt={dt}", "simulation.duration=40"])
    r = simulate(sc)
    cf = solve_closed_form(PAPER, t=r.t).trajectory
    return float(np.max(np.abs(r.gap - cf.gap))), float(np.max(np.abs(r.v - cf.v)))


def test_minjerk_fixed_arrival_reproduces_quintic(problems_dir):
    """The plant holds the jerk over a step while the quintic's jerk is quadratic, so the
    closed loop follows the quintic up to the zero-order hold's O(dt^2) error: measured
    3.4e-4 m at dt = 0.1 s. Check the order, and 1e-6 m once dt is small enough."""
    e1, _ = _gap_error(problems_dir, 0.04)
    e2, _ = _gap_error(problems_dir, 0.02)
    order = np.log2(e1 / e2)
    assert 1.8 < order < 2.4
    e_small, v_small = _gap_error(problems_dir, 0.004)
    assert e_small <= 1e-6 and v_small <= 1e-6


def test_minjerk_is_defined_where_the_law_is_not():
    ctrl = make_controller("minjerk", ControllerConfig())
    for gap, v, vl in [(5.0, 10.0, 10.0), (50.0, 10.0, 15.0), (16.0, 10.0, 10.0 - 1e-12), (0.5, 0.0, 0.0)]:
        obs = Observation(t=0.0, v=v, a=0.0, gap=gap, v_l=vl, a_l=0.0)
        ctrl.reset(obs)
        cmd = ctrl.step(obs)
        assert cmd.jerk is not None and np.isfinite(cmd.jerk) and abs(cmd.jerk) <= 2.5
    cmd = ctrl.step(Observation(t=0.0, v=10.0, a=0.0, gap=float("nan"), v_l=0.0, a_l=0.0))
    assert cmd.mode == "cruise" and np.isfinite(cmd.jerk)


def test_cruise_reaches_set_speed_smoothly(problems_dir):
    sc = load_scenario(problems_dir / "closed_loop_approach.toml",
                       ["controller.name=minjerk", "leader.gap=5000", "controller.v_set=25", "simulation.duration=60"])
    r = simulate(sc)
    assert r.v[-1] == pytest.approx(25.0, abs=0.05)
    assert r.metrics["max_abs_jerk"] <= 2.5 + 1e-9 and r.metrics["max_accel"] <= 2.0


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_loads_and_runs(problems_dir, name):
    sc = load_scenario(problems_dir / f"{name}.toml", ["simulation.duration=5", "controller.name=minjerk"])
    r = simulate(sc)
    assert r.t.size == 50 and np.all(np.isfinite(r.gap))
    assert "metrics" in r.summary()


def test_cut_in_jumps_the_gap(problems_dir):
    sc = load_scenario(problems_dir / "cut_in.toml", ["controller.name=minjerk", "simulation.duration=25"])
    r = simulate(sc)
    k = round(20.0 / sc.dt)
    assert r.gap[k] == pytest.approx(15.0, abs=1e-9)
    assert r.v_l[k] == pytest.approx(18.0)


def test_trace_scenario_reports_repairs(tmp_path, problems_dir):
    csv = tmp_path / "log.csv"
    csv.write_text("t,speed_kph\n0,0\n1,10\n2,20\n10,20\n11,-3\n12,0\n", encoding="utf-8")
    sc = load_scenario(problems_dir / "udds.toml", [f"leader.trace={csv}", "simulation.duration=12",
                                                    "controller.name=minjerk"])
    assert sc.notes, "repairs are reported"
    r = simulate(sc)
    assert r.t.size == 120


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("controller.name=pid", "controller.name"),
        ("controller.solver=gurobi", "controller.solver"),
        ("leader.trace=/nonexistent/x.csv", "x.csv"),
        ("simulation.dt=0", "simulation.dt"),
        ("simulation.dt=-0.1", "simulation.dt"),
        ("controller.horizon=1", "controller.horizon"),
        ("leader.profile=teleport", "leader.profile"),
        ("driver.tf=10", "driver.tf"),
    ],
)
def test_bad_scenario_input_exit_2(problems_dir, capsys, override, needle):
    with pytest.raises(InputError):
        load_scenario(problems_dir / "udds.toml", [override])
    rc = main(["simulate", str(problems_dir / "udds.toml"), "--set", override, "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1


def test_trace_without_usable_column(tmp_path, problems_dir, capsys):
    csv = tmp_path / "bad.csv"
    csv.write_text("a,b\n1,2\n3,4\n", encoding="utf-8")
    rc = main(["simulate", str(problems_dir / "udds.toml"), "--set", f"leader.trace={csv}"])
    assert rc == 2 and "bad.csv" in capsys.readouterr().err


def test_simulate_cli_json_and_outputs(problems_dir, tmp_path, capsys):
    png, csv = tmp_path / "r.png", tmp_path / "r.csv"
    rc = main(["simulate", str(problems_dir / "closed_loop_approach.toml"), "--controller", "minjerk",
               "--set", "simulation.duration=10", "--json", "--plot", str(png), "--csv", str(csv)])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert d["controller"] == "minjerk" and d["steps"] == 100 and d["dt"] == 0.1
    for k in ("collisions", "min_gap", "min_time_gap", "min_ttc", "min_accel", "max_accel", "max_abs_jerk",
              "rms_jerk", "limit_violations", "final_gap", "final_rel_speed"):
        assert k in d["metrics"]
    for k in ("failures", "fallbacks", "median_step_s", "p95_step_s", "max_step_s"):
        assert k in d["solver"]
    assert png.read_bytes()[:4] == b"\x89PNG" and csv.read_text().startswith("t_s,")


def test_solver_statuses_count_every_step_and_the_fast_path(problems_dir):
    # The per-step solver statuses are counted in res.solver["statuses"]. On the paper's
    # approach mpc-qp answers most steps in closed form (no limit binds while the arrival
    # is the horizon end) and the rest with the banded exact solve; with the fast path off
    # no step may claim it.
    sc = load_scenario(problems_dir / "closed_loop_approach.toml", ["simulation.duration=20"])
    on = simulate(sc, "mpc-qp").solver
    assert sum(on["statuses"].values()) == on["steps"] == 200
    assert on["statuses"].get("solved (closed form)", 0) > 100
    from dataclasses import replace

    off = simulate(sc, make_controller("mpc-qp", replace(sc.config, options={"fast_path": 0}))).solver
    assert "solved (closed form)" not in off["statuses"] and sum(off["statuses"].values()) == 200


@settings(max_examples=500, deadline=None)
@given(v0=st.floats(0.0, 60.0), a0=st.floats(-5.0, 5.0), xT=st.floats(-50.0, 500.0), vT=st.floats(0.0, 60.0),
       aT=st.floats(-5.0, 5.0), T=st.floats(0.05, 120.0))
def test_minjerk_scalar_step_is_the_closed_form(v0, a0, xT, vT, aT, T):
    # minjerk's per-step quintic in Python floats against the vectorised closed form
    # (quintic_coefficients + evaluate): equal to rounding.
    from mpc_acc.approach.closed_form import evaluate, quintic_coefficients
    from mpc_acc.controllers.drivers.minjerk import _quintic_accel

    h = min(0.1, T)
    got = _quintic_accel(v0, a0, xT, vT, aT, T, h)
    want = float(evaluate(quintic_coefficients(v0, a0, xT, vT, aT, T), h)[2])
    scale = abs(a0) + abs(aT) + (abs(xT) + abs(v0) * T) / T**2 + (abs(vT) + abs(v0)) / T
    assert abs(got - want) <= 1e-12 * scale


class _ScriptedClock:
    """A stand-in for the simulation's ``time`` module: step k takes exactly ``ticks[k] / 1024`` s.

    Four readings per step: the step's start ``k`` and end ``k + ticks[k] / 1024``, then the
    controller's ``idle()`` from ``k + 1/2`` to ``k + 1/2 + idle[k] / 1024`` (dyadic, so the
    differences are exact).
    """

    def __init__(self, ticks, idle=None):
        self.ticks, self.calls = list(ticks), 0
        self.idle = list(idle) if idle is not None else [0] * len(self.ticks)

    def perf_counter(self):
        k, phase = divmod(self.calls, 4)
        self.calls += 1
        return float(k) + (0.0, self.ticks[k] / 1024.0, 0.5, 0.5 + self.idle[k] / 1024.0)[phase]

    @staticmethod
    def thread_time():
        return 0.0  # the steps' CPU time is not scripted


def test_a_step_that_waits_shows_as_wall_time_not_cpu_time(problems_dir):
    # Oracle: sleeping takes no CPU time. One step of the run sleeps 20 ms (as if the machine had
    # taken the core away): it is the longest step by wall time, and its CPU time is a small part
    # of that; every step's CPU time is at most its wall time (to the clocks' reading order).
    import time

    from mpc_acc.controllers import make_controller

    sc = load_scenario(problems_dir / "closed_loop_approach.toml", ["controller.name=minjerk",
                                                                    "simulation.duration=10"])
    ctrl = make_controller("minjerk", sc.config_for("minjerk"))
    step, calls = ctrl.step, [0]

    def waiting(obs):
        calls[0] += 1
        if calls[0] == 50:
            time.sleep(0.02)
        return step(obs)

    ctrl.step = waiting
    sv = simulate(sc, ctrl).solver
    assert sv["max_step_s"] >= 0.02
    assert sv["cpu_of_max_step_s"] < 0.25 * sv["max_step_s"]
    assert 0.0 < sv["max_step_cpu_s"] <= sv["max_step_s"] + 1e-4
    assert sv["p99_step_cpu_s"] <= sv["max_step_cpu_s"]


def test_step_time_tails_and_over_budget_count_on_known_step_times(problems_dir, monkeypatch):
    # Step k takes (k % 10) / 1024 s; the budget 5/1024 s is exceeded (strictly) by the steps with
    # k % 10 >= 6, and by those with k % 10 == 5 once their idle() of 1/1024 s counts.
    import mpc_acc.closedloop.simulation as simulation

    ticks = [k % 10 for k in range(100)]
    monkeypatch.setattr(simulation, "time", _ScriptedClock(ticks))
    sc = load_scenario(problems_dir / "closed_loop_approach.toml", ["controller.name=minjerk",
                                                                    "simulation.duration=10"])
    res = simulate(sc, step_budget_s=5 / 1024)
    sv = res.solver
    np.testing.assert_array_equal(res.step_time, np.array(ticks) / 1024.0)
    assert sv["over_budget_steps"] == 40 == int(np.sum(res.step_time > 5 / 1024))
    assert sv["over_budget_share"] == 0.4 and sv["step_budget_s"] == 5 / 1024
    assert sv["p99_step_s"] == pytest.approx(np.percentile(res.step_time, 99))
    assert sv["p999_step_s"] == pytest.approx(np.percentile(res.step_time, 99.9))
    assert sv["median_step_s"] <= sv["p95_step_s"] <= sv["p99_step_s"] <= sv["p999_step_s"] <= sv["max_step_s"]
    assert sv["max_step_s"] == 9 / 1024 == sv["max_period_s"] and sv["max_idle_s"] == 0.0
    idle = [1 if k % 10 == 5 else 0 for k in range(100)]
    monkeypatch.setattr(simulation, "time", _ScriptedClock(ticks, idle))
    sv = simulate(sc, step_budget_s=5 / 1024).solver
    assert sv["over_budget_steps"] == 50 and sv["max_idle_s"] == 1 / 1024 and sv["max_step_s"] == 9 / 1024
    monkeypatch.setattr(simulation, "time", _ScriptedClock(ticks))
    none = simulate(sc, step_budget_s=None).solver
    assert none["step_budget_s"] is None and none["over_budget_steps"] == 0 and none["over_budget_share"] == 0.0


def test_default_step_budget_is_a_fifth_of_dt_and_the_tails_are_ordered(problems_dir):
    sc = load_scenario(problems_dir / "leader_brake.toml", ["simulation.duration=10", "simulation.dt=0.05"])
    res = simulate(sc)
    sv = res.solver
    assert sv["step_budget_s"] == pytest.approx(0.2 * 0.05)
    assert sv["over_budget_steps"] == int(np.sum(res.step_time > sv["step_budget_s"]))
    assert sv["over_budget_share"] == sv["over_budget_steps"] / sv["steps"]
    keys = ("median_step_s", "p95_step_s", "p99_step_s", "p999_step_s", "max_step_s")
    vals = [sv[k] for k in keys]
    assert all(np.isfinite(vals)) and vals == sorted(vals)


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), float("inf"), "fast", True])
def test_bad_step_budget_is_refused_before_the_run(problems_dir, bad):
    sc = load_scenario(problems_dir / "leader_brake.toml", ["simulation.duration=1"])
    with pytest.raises(InputError, match="step_budget_s"):
        simulate(sc, step_budget_s=bad)


def test_simulate_cli_reports_the_tail_and_the_budget(problems_dir, capsys):
    path = str(problems_dir / "leader_brake.toml")
    assert main(["simulate", path, "--set", "simulation.duration=5", "--json"]) == 0
    sv = json.loads(capsys.readouterr().out)["solver"]
    for k in ("p99_step_s", "p999_step_s", "over_budget_steps", "over_budget_share", "step_budget_s"):
        assert k in sv
    assert main(["simulate", path, "--set", "simulation.duration=5"]) == 0
    out = capsys.readouterr().out
    assert "p99" in out and "max" in out and "steps over the 20 ms budget:" in out
