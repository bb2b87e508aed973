"""The benchmark runs end to end, and do-mpc's reference plan is mpc-qp's regulation plan."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("do_mpc")

from mpc_acc import cli
from mpc_acc.controllers import ControllerConfig, Observation, controller_names, make_controller
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.errors import ParameterError
from mpc_acc.tools import bench
from mpc_acc.tools.bench import BenchSettings, run_bench, write_outputs
from mpc_acc.tools.bench.cases import bench_scenario
from mpc_acc.tools.bench.dompc_ref import DoMpcController, mpc_qp_defaults
from mpc_acc.tools.bench.report import markdown_report
from mpc_acc.tools.bench.tails import random_trace, tail_runs, tail_scenario
from mpc_acc.tools.bench.timing import step_time_stats

# A simple following case: 1 m/s faster than a constant-speed leader, 4 m beyond the
# headway, accelerating slightly. Every constraint stays inactive over the plan.
N = 10
CFG = ControllerConfig(horizon=N)
S_LL = CFG.headway(20.0, 20.0)
OBS = Observation(t=0.0, v=21.0, a=0.3, gap=S_LL + 4.0, v_l=20.0, a_l=0.0)


def _qp_plan(solver: str):  # mpc-qp's regulation-mode (t_arrival_max = 0) first plan
    q = MpcQpController(replace(CFG, solver=solver, options={"t_arrival_max": 0.0}))
    q.reset(OBS)
    cmd = q.step(OBS)
    assert cmd.solver_ok and cmd.info["t_rem"] == 0.0
    return cmd, q.last_plan


def _dompc_plan(**options):
    d = DoMpcController(replace(CFG, options=options))
    d.reset(OBS)
    cmd = d.step(OBS)
    assert cmd.solver_ok, cmd.info
    return cmd, d.last_plan


def test_short_bench_writes_its_outputs(tmp_path):
    s = replace(BenchSettings.short(), duration=0.5, warmup_steps=1, batch_size=1000, collocation_repeats=1)
    report = run_bench(s)
    paths = write_outputs(report, tmp_path)
    assert {p.name for p in paths.values()} == {"bench.md", "bench.json", "bench.png"}
    assert all(p.stat().st_size > 0 for p in paths.values())
    data = json.loads(paths["json"].read_text())
    labels = {r["controller"] for r in data["closed_loop"]}
    assert {"minjerk", "mpc-qp ipm", "mpc-qp osqp", "mpc-nlp", "do-mpc", "do-mpc (exact S)"} <= labels
    assert all(r["N"] == 10 and r["samples"] > 0 for r in data["closed_loop"])
    assert data["mismatches"] == []
    checked = [r for r in data["closed_loop"] if r.get("reference")]
    assert checked and all(r["open_loop"]["ok"] and r["open_loop"]["steps"] > 0 for r in checked)
    assert data["batch"]["approaches_per_s"] > 0
    assert set(data["collocation"]) == {"paper_approach", "hard_approach"}
    md = paths["markdown"].read_text()
    assert "ratio to do-mpc" in md and "| do-mpc | " in md
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("solver", "tol"), [("clarabel", 1e-5), ("osqp", 1e-3)])
def test_tangent_plan_is_the_qp_plan(solver, tol):
    # The same QP: the difference is the solvers' accuracy only. IPOPT stops at 1e-8 and
    # Clarabel at ~1e-8 (measured 9e-7 on the jerk): 1e-5. OSQP's cold first plan comes from
    # its robust instance at eps = 1e-3 (polishing may fail there): 1e-3.
    cq, pq = _qp_plan(solver)
    cd, pd = _dompc_plan()
    assert abs(cd.jerk - cq.jerk) <= tol
    for key in ("jerk", "gap", "v", "a"):
        np.testing.assert_allclose(pd[key], getattr(pq, key), atol=tol, rtol=0.0)


def test_exact_headway_plan_is_within_the_linearisation_error():
    # The exact-S problem differs from the QP only in the gap target of each stage:
    # S(v, v_l) - [S(v_l, v_l) + S'(v_q) (v - v_l)] = (v - v_l)^2 / (2 d) (v_q = v_l here).
    # For this tracking problem, with no constraint active, the optimal trajectory's
    # response to a shift dr of the gap targets is a projection in the weighted norm
    # ||y||_W^2 = sum_k w_k y_k^2 (stage weights w_gap h, plus the terminal weight): its
    # weighted gap part is at most ||dr||_W <= max|dr| ||1||_W, i.e. the W-weighted RMS
    # of the gap difference is at most max_k (v_k - v_l)^2 / (2 d). First order in dr,
    # hence the factor 1.5 for the change of v itself.
    _, pq = _qp_plan("clarabel")
    _, pe = _dompc_plan(headway="exact")
    dS = np.max((pq.v[1:] - OBS.v_l) ** 2) / (2.0 * CFG.d)
    assert dS > 0.01  # the case does exercise the nonlinearity
    h = CFG.dt
    T = N * h
    w = np.full(N, h)
    w[-1] += 10.0 * 720.0 / T**5  # terminal_gain_reg times the minimum-jerk stiffness
    dgap = pe["gap"][1:] - pq.gap[1:]
    rms = float(np.sqrt(np.sum(w * dgap**2) / np.sum(w)))
    assert rms <= 1.5 * dS
    assert 0.0 < float(np.max(np.abs(dgap)))  # but they are different problems


def test_unknown_option_is_a_parameter_error():
    with pytest.raises(ParameterError, match="unknown for do-mpc"):
        DoMpcController(replace(CFG, options={"nope": 1.0}))
    with pytest.raises(ParameterError, match="headway"):
        DoMpcController(replace(CFG, options={"headway": "quadratic"}))


def test_cli_bench_short_writes_finite_outputs(tmp_path, capsys):
    out = tmp_path / "bench"
    status = cli.main(["bench", "--short", "--out", str(out)])
    assert status == 0
    for name in ("bench.md", "bench.json", "bench.png"):
        assert (out / name).stat().st_size > 0
    text = (out / "bench.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text)  # strict JSON: no NaN / Infinity tokens
    assert data["settings"]["horizons"] == [10] and data["mismatches"] == []
    md = capsys.readouterr().out
    assert "Behaviour agreement" in md
    # The tails: every row has p99, p99.9 and the over-budget share, ordered; --short runs no tail cases.
    assert "p95 / p99 / p99.9 / max step time [ms] (share of steps over the step budget" in md
    assert "Step-time tails" not in md and data["tails"] == [] and data["settings"]["tails"] is False
    for r in data["closed_loop"]:
        assert r["median_s"] <= r["p95_s"] <= r["p99_s"] <= r["p999_s"] <= r["max_s"]
        assert r["budget_s"] == pytest.approx(0.02) and 0.0 <= r["over_budget_share"] <= 1.0
        assert r["over_budget_share"] == r["over_budget_steps"] / r["samples"]


def test_cli_bench_rejects_bad_arguments(tmp_path, capsys):
    assert cli.main(["bench", "--repeats", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--repeats" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--no-such-option"])
    assert exc.value.code == 2


def test_leader_stopping_at_the_horizon_end_is_the_same_qp():
    # stop_and_go at N = 10, t = 14 s: the leader (2 m/s, -2 m/s^2) stops exactly at T = N dt = 1 s.
    # Its predicted acceleration jumps from a_l to 0 there, so the stage-end times must be mpc-qp's
    # own (a cumulative sum of the stage lengths: 0.9999999999999999 s), not dt * N = 1.0 s: with
    # the latter do-mpc's terminal stage tracked a = 0 instead of -2 and the first jerk differed by
    # 1.2 m/s^3.
    obs = Observation(t=14.0, v=4.105426290198868, a=-1.790164148432888, gap=10.12239606336371, v_l=2.0, a_l=-2.0)
    q = MpcQpController(replace(CFG, solver="clarabel", options={"t_arrival_max": 0.0}))
    q.reset(obs)
    cq = q.step(obs)
    d = DoMpcController(CFG)
    d.reset(obs)
    cd = d.step(obs)
    assert cq.solver_ok and cd.solver_ok
    assert abs(cd.jerk - cq.jerk) <= 1e-5
    np.testing.assert_allclose(d.last_plan["a"], q.last_plan.a, atol=1e-5, rtol=0.0)


def test_dompc_reference_is_not_a_registered_controller():
    # It is the benchmark's reference, built by the bench itself, not a controller of the library.
    assert "do-mpc" not in controller_names()
    with pytest.raises(ParameterError, match="unknown controller"):
        make_controller("do-mpc", CFG)


def test_dompc_reference_takes_mpc_qps_defaults():
    d = DoMpcController(CFG)
    q = DoMpcController(replace(CFG, options=mpc_qp_defaults()))  # the same values, given explicitly
    d.reset(OBS)
    q.reset(OBS)
    assert d.step(OBS).jerk == q.step(OBS).jerk
    assert mpc_qp_defaults()["leader_accel_time"] == 3.0  # mpc-qp's cap of the accelerating phase


def test_package_exports_every_name_lazily():
    for name in bench.__all__:
        assert getattr(bench, name) is not None, name
    with pytest.raises(AttributeError):
        _ = bench.no_such_name
    # What the CLI imports to build its parser must not pull in the closed loop, solvers or do-mpc.
    code = ("import sys; from mpc_acc.tools.bench import add_arguments, run_from_args; "
            "print(sorted(m for m in ('do_mpc', 'qpsolvers', 'osqp', 'matplotlib', 'mpc_acc.closedloop.simulation', "
            "'mpc_acc.controllers.mpc_qp.controller') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_scenarios_are_found_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no problems/ folder here: the shipped files come from the package
    sc = bench_scenario("leader_brake.toml", 2.0, 7)
    assert sc.name == "leader_brake" and sc.config.horizon == 7 and sc.duration == 2.0


def test_solve_path_names_are_the_status_enum():
    from mpc_acc.controllers.mpc_qp import SolveStatus
    from mpc_acc.tools.bench.paths import PATHS

    S = SolveStatus
    assert PATHS == (S.CLOSED_FORM, S.PARAMETRIC, S.BANDED, S.BANDED_SOFT, S.CACHED_KKT, S.IPM, S.OSQP)


def test_step_time_stats_counts_exactly_the_steps_over_the_budget():
    times = [k / 1024 for k in range(1000)]  # exact binary fractions: no rounding at the budget
    st = step_time_stats(times, budget_s=900 / 1024)
    assert st["over_budget_steps"] == 99 == int(np.sum(np.array(times) > 900 / 1024))  # strictly above
    assert st["over_budget_share"] == 99 / 1000 and st["samples"] == 1000
    assert st["p99_s"] == pytest.approx(np.percentile(times, 99))
    assert st["p999_s"] == pytest.approx(np.percentile(times, 99.9))
    assert st["median_s"] < st["p95_s"] < st["p99_s"] < st["p999_s"] < st["max_s"] == 999 / 1024
    assert step_time_stats(times)["over_budget_steps"] == 0
    empty = step_time_stats([], budget_s=0.01)
    assert empty["samples"] == 0 and all(np.isnan(empty[k]) for k in ("p99_s", "p999_s", "over_budget_share"))


def test_tail_cases_are_the_issues_runs_and_only_in_the_full_bench():
    assert BenchSettings().tails and not BenchSettings.short().tails
    us06 = tail_scenario("us06 dt=0.05")
    assert us06.dt == 0.05 and us06.steps == 12_000 and us06.config.horizon == 50
    brake = tail_scenario("leader_brake decel=5")
    _, v_end, a_end = brake.leader.state(brake.duration)
    assert brake.leader.state(6.0)[2] == -5.0 and v_end == 0.0 == a_end
    rnd = tail_scenario("random_trace dt=0.05")
    t, v = random_trace(rnd.duration, rnd.dt)
    assert rnd.dt == 0.05 and rnd.steps == 6000 and rnd.leader.state(12.3)[1] == pytest.approx(np.interp(12.3, t, v))
    np.testing.assert_array_equal(v, random_trace(rnd.duration, rnd.dt)[1])  # seeded: the same trace every run
    assert np.all(np.abs(np.diff(v) / rnd.dt) < 2.0) and rnd.gap0 == rnd.config.headway(rnd.v0, rnd.v0)


def test_tail_run_reports_ordered_finite_tails():
    (r,) = tail_runs(("random_trace dt=0.05",))
    keys = ("median_s", "p95_s", "p99_s", "p999_s", "max_s")
    assert all(np.isfinite(r[k]) for k in keys) and [r[k] for k in keys] == sorted(r[k] for k in keys)
    assert r["samples"] == 6000 and r["budget_s"] == pytest.approx(0.01) and not r["collision"]
    assert sum(r["statuses"].values()) == 6000
    md = markdown_report({"closed_loop": [], "machine": {"nproc": 2, "cpu": "x", "python": "3", "loadavg_at_start":
                          [0.0, 0.0, 0.0]}, "batch": {"approaches_per_s": 1.0, "n": 1, "repeats": 1, "batch_s": 1.0},
                          "collocation": {}, "tails": [r], "mismatches": []})
    assert "| random_trace dt=0.05 | 50 | 0.05 | 6000 |" in md
