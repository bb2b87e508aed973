"""Faults in closed loop, for both MPC laws: sensor faults (injected by the sensor) and solver faults;
every fault is handled, counted, and the run goes on with finite commands."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mpc_acc.closedloop.faults import ScheduledFaults
from mpc_acc.closedloop.leaders import ConstantSpeedLeader, PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, make_controller
from mpc_acc.controllers.mpc_qp.ipm import IpmResult
from mpc_acc.limits import PROFILES

JIS = PROFILES["jis-d0801"]
MPCS = ["mpc-qp", "mpc-nlp"]


def _scenario(name, v0=20.0, gap0=30.0, leader=None, duration=20.0):
    cfg = ControllerConfig(dt=0.1, horizon=50, limits=JIS, v_set=30.0, detection_range=200.0)
    return Scenario(name="f", v0=v0, a0=0.0, gap0=gap0, leader=leader or ConstantSpeedLeader(20.0),
                    duration=duration, dt=0.1, limits=JIS, controller=name, config=cfg)


def _finite(r):
    return np.all(np.isfinite(r.jerk_cmd)) and np.all(np.isfinite(r.gap)) and np.all(np.isfinite(r.v))


@pytest.mark.parametrize("name", MPCS)
@pytest.mark.parametrize("kind", ["nan", "dropout"])
def test_sensor_faults_are_held_and_counted(name, kind):
    sc = _scenario(name)
    r = simulate(sc, make_controller(name, sc.config), faults=ScheduledFaults({k: kind for k in range(50, 58)}))
    assert not r.collision and _finite(r) and r.t.size == 200
    assert r.solver["sensor_faults"] == {kind: 8}
    if kind == "nan":
        assert r.solver["leader_held_steps"] + r.solver["leader_lost_steps"] >= 5
    assert r.metrics["limit_violations"]["commanded_jerk"] == 0


@pytest.mark.parametrize("name", MPCS)
def test_nan_follower_state_does_not_crash(name):
    sc = _scenario(name)
    r = simulate(sc, make_controller(name, sc.config), faults=ScheduledFaults({30: "nan_state", 31: "nan_state"}))
    assert _finite(r) and not r.collision


@pytest.mark.parametrize("name", MPCS)
def test_cut_in_and_cut_out(name, problems_dir):
    from mpc_acc.closedloop.scenario import load_scenario

    sc = load_scenario(problems_dir / "cut_in.toml", [f"controller.name={name}", "simulation.duration=35"])
    r = simulate(sc)
    assert not r.collision and _finite(r)
    assert r.metrics["longest_time_gap_deficit_s"] < 10.0  # the recovery is bounded
    # Cut-out: the vehicle ahead leaves, the next one is 80 m further and faster.
    sc2 = replace(sc, leader=PiecewiseAccelLeader(20.0, (0.0, 10.0), (0.0, 0.5)))
    r2 = simulate(sc2)
    assert not r2.collision and _finite(r2)


@pytest.mark.parametrize("name", MPCS)
def test_extreme_but_legal_states(name):
    # Standstill 0.2 m behind a stopped car: must not move into it.
    r = simulate(_scenario(name, v0=0.0, gap0=0.2, leader=ConstantSpeedLeader(0.0), duration=5.0))
    assert not r.collision and _finite(r) and np.max(r.x) <= 0.2
    # 70 m/s on a free road (leader far beyond detection range).
    r = simulate(_scenario(name, v0=70.0, gap0=5000.0, leader=ConstantSpeedLeader(70.0), duration=5.0))
    assert _finite(r) and r.metrics["limit_violations"]["commanded_accel"] == 0


@pytest.mark.parametrize("name", MPCS)
def test_leader_braking_beyond_envelope_uses_emergency(name):
    lead = PiecewiseAccelLeader(20.0, (0.0, 3.0), (0.0, -9.0))
    sc = _scenario(name, gap0=26.0, leader=lead, duration=12.0)
    ctrl = make_controller(name, sc.config)
    r = simulate(sc, ctrl)
    assert _finite(r)
    assert r.solver["emergencies"] > 0 and "emergency" in r.modes


def _qp_iteration_limit(which):
    # OSQP's status for an exhausted iteration budget, with a finite but unconverged iterate.
    return 7, "maximum iterations reached", 20000, 0, np.zeros(303), np.zeros(503)


def _qp_infeasible(which):
    return 3, "primal infeasible", 25, 0, np.full(303, np.nan), np.full(503, np.nan)


class _NlpStatus:
    def __init__(self, status: str) -> None:
        self.status = status

    def __call__(self, **kw):
        n = np.asarray(kw["x0"]).size
        return {"x": np.asarray(kw["x0"], dtype=float), "f": 0.0, "lam_x": np.zeros(n),
                "lam_g": np.zeros(len(kw["lbg"]))}

    def stats(self):
        return {"return_status": self.status, "success": False, "iter_count": 100}


def _ipm_fault(fault):
    def solve(Px, Ax, q, lb, ub, warm=None, max_iter=50, deadline=math.inf):
        n, m = q.size, lb.size
        if fault == "iteration_limit":  # a finite but unconverged iterate
            return IpmResult(np.zeros(n), np.zeros(m), max_iter, False, "iteration cap", 1.0)
        return IpmResult(np.full(n, np.nan), np.full(m, np.nan), 3, False, "numerical", math.inf)
    return solve


@pytest.mark.parametrize("solver", ["osqp", "ipm"])
@pytest.mark.parametrize("fault", ["iteration_limit", "infeasible"])
def test_qp_solver_faults_in_closed_loop(monkeypatch, fault, solver):
    sc = _scenario("mpc-qp", gap0=26.0, leader=PiecewiseAccelLeader(20.0, (0.0, 5.0), (0.0, -2.0)))
    # Every step through the last resort (OSQP or the interior point); no time budget, so that
    # an unconverged solve is a solver failure whatever this machine's speed.
    cfg = replace(sc.config, solver=solver, options={"banded": 0, "fast_path": 0, "kkt_cache": 0,
                                                      "step_budget": 0.0})
    ctrl = make_controller("mpc-qp", cfg)
    if solver == "osqp":
        monkeypatch.setattr(ctrl.inner.paths["osqp"], "run",
                            _qp_iteration_limit if fault == "iteration_limit" else _qp_infeasible)
    else:
        monkeypatch.setattr(ctrl.inner.paths["ipm"].ipm, "solve", _ipm_fault(fault))
    r = simulate(replace(sc, config=cfg), ctrl)
    assert _finite(r) and not r.collision
    assert r.solver["failures"] > 0 and r.solver["fallbacks"] == r.solver["failures"]
    assert r.solver["deadline_misses"] == 0


def test_deadline_misses_are_counted_and_fall_back(monkeypatch):
    # A budget too small for one interior-point iteration: every step that reaches it is a
    # deadline miss (not a solver failure), answered by the certified fallback; the run goes on.
    sc = _scenario("mpc-qp", gap0=26.0, leader=PiecewiseAccelLeader(20.0, (0.0, 5.0), (0.0, -2.0)), duration=8.0)
    cfg = replace(sc.config, options={"banded": 0, "fast_path": 0, "kkt_cache": 0, "step_budget": 1e-6})
    ctrl = make_controller("mpc-qp", cfg)
    r = simulate(replace(sc, config=cfg), ctrl)
    s = r.solver
    assert _finite(r) and not r.collision
    assert s["deadline_misses"] == s["steps"] and s["failures"] == 0
    assert s["fallbacks"] == s["steps"] and set(r.modes) <= {"fallback", "emergency"}


@pytest.mark.parametrize("status", ["Maximum_Iterations_Exceeded", "Infeasible_Problem_Detected"])
def test_nlp_solver_faults_in_closed_loop(monkeypatch, status):
    sc = _scenario("mpc-nlp", gap0=26.0, leader=PiecewiseAccelLeader(20.0, (0.0, 5.0), (0.0, -2.0)), duration=10.0)
    ctrl = make_controller("mpc-nlp", sc.config)
    monkeypatch.setattr(ctrl.inner.nlp, "solver_cold", _NlpStatus(status))
    monkeypatch.setattr(ctrl.inner.nlp, "solver_warm", _NlpStatus(status))
    r = simulate(sc, ctrl)
    assert _finite(r) and not r.collision
    assert r.solver["failures"] > 0 and r.solver["fallbacks"] > 0


def test_stress_runs_inject_faults_through_the_sensor():
    # The stress tool's faulty cases go through the sensor's RandomFaults: the runs complete
    # (no crash), are tallied, and a seed gives the same tally twice.
    from mpc_acc.tools.stress import stress

    once = stress(["gm"], cases=3, duration=8.0, faults=True)["gm"]
    assert once["cases"] == 3 and once["crashes"] == 0 and once["nan"] == 0
    again = stress(["gm"], cases=3, duration=8.0, faults=True)["gm"]
    assert {k: v for k, v in once.items() if k != "seconds"} == {k: v for k, v in again.items() if k != "seconds"}
