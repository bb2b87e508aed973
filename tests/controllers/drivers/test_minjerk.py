"""minjerk's plans one step at a time: reaching times and their bounds, re-engagement, the stop, the clip."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mpc_acc.approach.closed_form import evaluate, quintic_coefficients
from mpc_acc.closedloop.leaders import ConstantSpeedLeader, PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.controllers.drivers.minjerk import COMFORT_ACCEL, ENGAGE_DV, MinJerkController
from mpc_acc.limits import PROFILES

CFG = ControllerConfig(limits=PROFILES["none"])
S_EQ = CFG.headway(10.0, 10.0)  # 16 m behind a 10 m/s leader
OBS = Observation(t=0.0, v=20.0, a=0.0, gap=S_EQ + 100.0, v_l=10.0, a_l=0.0)


def _ctrl(**kw) -> MinJerkController:
    ctrl = MinJerkController(replace(CFG, **kw))
    ctrl.reset(OBS)
    return ctrl


def test_fixed_arrival_is_set_once_and_the_horizon_shrinks():
    ctrl = _ctrl()
    cmd = ctrl.step(OBS)
    t_arr = CFG.p * 100.0 / 10.0  # p L / dv (23.67 s: inside the bounds)
    assert cmd.info["t_arrival"] == ctrl.t_arrival == t_arr and cmd.info["horizon_s"] == t_arr
    assert cmd.info["plan"] == "approach"
    later = replace(OBS, t=0.1, gap=OBS.gap - 1.0)  # on the prediction: no new engagement
    assert ctrl.step(later).info["horizon_s"] == pytest.approx(t_arr - 0.1)
    assert ctrl.replans == 0


def test_reaching_time_bounds():
    ctrl = _ctrl()
    T_min, T_max = ctrl.t_reg, ctrl.t_max
    assert (T_min, T_max) == (4.0, 60.0)
    assert ctrl.approach_time(100.0, 10.0) == pytest.approx(CFG.p * 10.0)  # the p-law, Eq. 20
    assert ctrl.approach_time(1.0, 1.0) == T_min  # p L / dv = 2.4 s: bounded below
    assert ctrl.approach_time(100.0, 1.0) == 0.0  # 237 s: no approach (regulated)
    assert ctrl.approach_time(100.0, 0.5 * ENGAGE_DV) == 0.0 and ctrl.approach_time(-1.0, 5.0) == 0.0
    # Regulation: the rest-to-rest quintic whose peak acceleration is the comfort one, bounded.
    L = 200.0
    T = ctrl.regulation_time(L)
    assert T == pytest.approx(math.sqrt(10.0 / math.sqrt(3.0) * L / COMFORT_ACCEL))
    c = quintic_coefficients(0.0, 0.0, L, 0.0, 0.0, T)
    a = evaluate(c, np.linspace(0.0, T, 2001))[2]
    assert np.max(np.abs(a)) == pytest.approx(COMFORT_ACCEL, rel=1e-4)
    assert ctrl.regulation_time(1.0) == ctrl.regulation_time(-5.0) == T_min
    assert ctrl.regulation_time(1e5) == T_max


def test_dv_near_zero_regulates_instead_of_a_long_approach():
    # The case: a closing speed of 1e-3 m/s sets p L / dv far beyond T_max.
    ctrl = _ctrl()
    obs = replace(OBS, v=10.001, gap=S_EQ + 2.0)
    cmd = ctrl.step(obs)
    assert cmd.info["plan"] == "regulate" and cmd.info["horizon_s"] == 4.0 and ctrl.t_arrival is None


def _gap_minus_headway(obs: Observation, T: float) -> float:
    """Least gap minus S(v_l, v_l) over the quintic of horizon T against a constant-speed leader (numpy oracle)."""
    xT = obs.gap + obs.v_l * T - CFG.headway(obs.v_l, obs.v_l)
    t = np.linspace(0.0, T, 4001)
    x = evaluate(quintic_coefficients(obs.v, obs.a, xT, obs.v_l, 0.0, T), t)[0]
    return float(np.min(obs.gap + obs.v_l * t - x - CFG.headway(obs.v_l, obs.v_l)))


def test_a_plan_that_intrudes_into_the_headway_is_shortened():
    # 4.4 m beyond the headway, 0.5 m/s faster and accelerating at 0.33 m/s^2: the p-law's 21 s
    # quintic carries the follower ~3 m into the headway before it recovers; the driver plans shorter.
    obs = Observation(t=0.0, v=10.5, a=0.33, gap=S_EQ + 4.4, v_l=10.0, a_l=0.0)
    ctrl = _ctrl()
    tf = ctrl.approach_time(4.4, 0.5)
    assert _gap_minus_headway(obs, tf) < -ctrl.options.gap_tol  # the p-law plan fails the check
    T = ctrl.step(obs).info["horizon_s"]
    assert ctrl.t_reg <= T < tf
    assert _gap_minus_headway(obs, T) >= -ctrl.options.gap_tol - 0.05  # 8 samples against a fine grid


def _approach_scenario(leader):
    sc = load_scenario("closed_loop_approach", ["controller.name=minjerk", "simulation.duration=60"])
    return replace(sc, leader=leader)


def test_the_approach_reengages_when_the_leader_leaves_its_prediction():
    # The leader starts braking at 0.1 m/s^2 at t = 10 s (below the 0.3 m/s^2 change that alone
    # re-engaged the old law): its speed leaves the prediction by speed_tol = 0.5 m/s at t = 15 s.
    ctrl = make_controller("minjerk", load_scenario("closed_loop_approach").config)
    res = simulate(_approach_scenario(PiecewiseAccelLeader(10.0, (0.0, 10.0), (0.0, -0.1), v_max=10.0)), ctrl)
    assert ctrl.replans >= 1 and not res.collision
    assert res.metrics["min_gap"] >= CFG.headway(res.v_l[-1], res.v_l[-1]) - 1.0
    steady = make_controller("minjerk", load_scenario("closed_loop_approach").config)
    simulate(_approach_scenario(ConstantSpeedLeader(10.0)), steady)
    assert steady.replans == 0  # the undisturbed approach is the paper's quintic to its arrival


def test_replanning_recomputes_the_reaching_time_and_keeps_no_arrival():
    ctrl = _ctrl(arrival="replan")
    cmd = ctrl.step(OBS)
    assert "t_arrival" not in cmd.info and ctrl.t_arrival is None
    assert cmd.info["horizon_s"] == CFG.p * 100.0 / 10.0
    cmd = ctrl.step(replace(OBS, t=0.1, v=10.01))  # p L / dv = 23670 s: regulated over a bounded time
    assert cmd.info["plan"] == "regulate" and cmd.info["horizon_s"] == ctrl.regulation_time(100.0)


def test_the_stop_plan_ends_at_rest_behind_the_leaders_stop():
    # A leader braking at 1 m/s^2 from 10 m/s stops after 50 m, at t = 10 s: the stop plan is the
    # quintic to rest P behind that point over max(p D / v, t_stop, T_min).
    obs = replace(OBS, a_l=-1.0)
    ctrl = _ctrl()
    D = obs.gap + 50.0 - CFG.P
    T = max(CFG.p * D / obs.v, 10.0, 4.0)
    a_next = float(evaluate(quintic_coefficients(20.0, 0.0, D, 0.0, 0.0, T), CFG.dt)[2])
    assert ctrl.plan_stop(obs) == pytest.approx(a_next / CFG.dt, rel=1e-12, abs=1e-12)
    assert ctrl.plan_stop(replace(OBS, a_l=0.0)) is None
    assert ctrl.plan_stop(replace(OBS, a_l=-0.1)) is None  # stops in 100 s > T_max: not a stop
    cmd = ctrl.step(obs)
    assert math.isfinite(cmd.jerk) and cmd.mode in ("follow", "stop")


def test_it_brakes_beyond_the_comfort_limit_only_up_to_d():
    cfg = ControllerConfig()  # JIS D 0801: a >= -3 m/s^2, |jerk| <= 2.5 m/s^3; d = 6 m/s^2
    ctrl = MinJerkController(cfg)
    urgent = Observation(t=0.0, v=20.0, a=-3.0, gap=12.0, v_l=10.0, a_l=-2.0)
    ctrl.reset(urgent)
    cmd = ctrl.step(urgent)
    assert cmd.jerk == pytest.approx(-2.5) and ctrl.beyond_comfort == 1  # past -3, at the jerk limit
    at_d = replace(urgent, a=-cfg.d)
    cmd = ctrl.step(at_d)
    assert cmd.jerk >= 0.0  # never beyond the driver's own maximum deceleration
    mild = Observation(t=0.0, v=20.0, a=0.0, gap=26.0, v_l=20.0, a_l=0.0)
    ctrl.reset(mild)
    assert ctrl.step(mild).jerk == pytest.approx(0.0, abs=1e-12) and ctrl.beyond_comfort == 0
