"""minjerk's arrival rule and end point, through the common engagement rule and prediction."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mpc_acc.approach.closed_form import evaluate, quintic_coefficients
from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.drivers.minjerk import ENGAGE_DV, MinJerkController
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
    t_arr = CFG.p * 100.0 / 10.0  # p L / dv, uncapped
    assert cmd.info["t_arrival"] == ctrl.t_arrival == t_arr and cmd.info["horizon_s"] == t_arr
    later = replace(OBS, t=0.1, gap=OBS.gap - 1.0)  # on the prediction: no new engagement
    assert ctrl.step(later).info["horizon_s"] == pytest.approx(t_arr - 0.1)


def _drive(ctrl: MinJerkController, speeds: list[tuple[float, float]], gap: float, t_end: float) -> Observation:
    """Step ``ctrl`` at dt with the follower's speed piecewise constant and a consistent gap."""
    dt, t, v_prev, obs = CFG.dt, 0.0, speeds[0][1], OBS
    for k in range(round(t_end / dt) + 1):
        t = k * dt
        v = next(v for t_from, v in reversed(speeds) if t >= t_from - 1e-9)
        if k:
            gap -= 0.5 * (v_prev + v - 20.0) * dt  # the leader at 10 m/s
        obs = Observation(t=t, v=v, a=0.0, gap=gap, v_l=10.0, a_l=0.0)
        ctrl.step(obs)
        v_prev = v
    return obs


def test_after_the_arrival_it_regulates_until_the_leader_leaves_the_prediction():
    # Closing at 1 m/s from 10 m beyond the headway (arrival at 23.67 s), opening at 1 m/s
    # from 5 s on, then closing at 0.6 m/s from 25 s: mpc-qp and mpc-nlp would engage anew
    # (dv > 0.5 m/s, L > 0); minjerk regulates over regulation_time (4 s) after its arrival.
    ctrl = _ctrl()
    last = _drive(ctrl, [(0.0, 11.0), (5.0, 9.0), (25.0, 10.6)], S_EQ + 10.0, 26.0)
    t_arr = CFG.p * 10.0 / 1.0
    assert ctrl.t_arrival == t_arr and last.t > t_arr
    cmd = ctrl.step(replace(last, t=last.t + 0.1, gap=last.gap - 0.06))
    assert cmd.info["horizon_s"] == 4.0 and ctrl.t_arrival == t_arr
    # The leader's acceleration changes by more than 0.3 m/s^2: a new approach from now.
    braking = replace(last, t=last.t + 0.2, gap=last.gap - 0.12, a_l=-0.5)
    cmd = ctrl.step(braking)
    L, dv = braking.gap - CFG.headway(10.0, 10.0), braking.v - braking.v_l
    assert ctrl.t_arrival == braking.t + CFG.p * L / dv
    assert cmd.info["horizon_s"] == pytest.approx(CFG.p * L / dv)


def test_any_closing_speed_above_rounding_noise_engages():
    ctrl = _ctrl()
    ctrl.step(replace(OBS, v=10.0 + 2.0 * ENGAGE_DV))
    assert ctrl.t_arrival is not None
    ctrl = _ctrl()
    cmd = ctrl.step(replace(OBS, v=10.0 + 0.5 * ENGAGE_DV))
    assert ctrl.t_arrival is None and cmd.info["horizon_s"] == 4.0


def test_replanning_has_no_planned_arrival_and_caps_the_horizon():
    ctrl = _ctrl(arrival="replan")
    cmd = ctrl.step(OBS)
    assert "t_arrival" not in cmd.info and ctrl.t_arrival is None
    assert cmd.info["horizon_s"] == CFG.p * 100.0 / 10.0
    cmd = ctrl.step(replace(OBS, t=0.1, v=10.01))  # p L / dv = 23670 s: capped at max_time
    assert cmd.info["horizon_s"] == 120.0


def test_the_quintic_ends_on_a_leader_that_stops_inside_the_horizon():
    # A leader braking at 1 m/s^2 from 10 m/s stops after 50 m, at t = 10 s < tf = 23.67 s:
    # the target is the stopped leader's position (minjerk's end point, v_l t_stop / 2).
    obs = replace(OBS, a_l=-1.0)
    ctrl = _ctrl()
    cmd = ctrl.step(obs)
    T = cmd.info["horizon_s"]
    xT = obs.gap + 10.0 * 10.0 / 2.0 - CFG.headway(0.0, 0.0)
    a_next = float(evaluate(quintic_coefficients(20.0, 0.0, xT, 0.0, 0.0, T), CFG.dt)[2])
    assert cmd.jerk == pytest.approx(a_next / CFG.dt, rel=1e-12, abs=1e-12)
    assert math.isfinite(cmd.jerk)
