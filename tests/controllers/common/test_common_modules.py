"""The shared pieces of the laws (controllers/common/): prediction, horizon, headway, leader memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.common.headway import Headway, target_headway
from mpc_acc.controllers.common.horizon import (
    reaching_time,
    stage_lengths,
    stage_times,
    terminal_stiffness,
    untracked_stages,
)
from mpc_acc.controllers.common.memory import LeaderMemory, LeaderStatus
from mpc_acc.controllers.common.prediction import STOP_TOL, leader_prediction, leader_state

# ------------------------------------------------------------------ prediction


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-1.0, 40.0), a=st.floats(-6.0, 3.0), t=st.floats(0.0, 60.0),
       t_accel=st.one_of(st.just(math.inf), st.floats(0.0, 10.0)))
def test_scalar_prediction_equals_the_array_one_bit_for_bit(v, a, t, t_accel):
    xs, vs, as_ = leader_prediction(v, a, np.array([t]), t_accel)
    assert leader_state(v, a, t, t_accel) == (float(xs[0]), float(vs[0]), float(as_[0]))


def test_prediction_kinematics():
    t = np.array([0.0, 1.0, 5.0, 10.0])
    x, v, a = leader_prediction(20.0, -4.0, t)  # stops at t = 5 s after 50 m
    np.testing.assert_allclose(x, [0.0, 18.0, 50.0, 50.0])
    np.testing.assert_array_equal(v, [20.0, 16.0, 0.0, 0.0])
    np.testing.assert_array_equal(a, [-4.0, -4.0, 0.0, 0.0])
    x, v, a = leader_prediction(10.0, 1.0, t, t_accel=3.0)  # 13 m/s from t = 3 s on
    np.testing.assert_array_equal(v, [10.0, 11.0, 13.0, 13.0])
    np.testing.assert_allclose(x, [0.0, 10.5, 10 * 3 + 4.5 + 13 * 2, 10 * 3 + 4.5 + 13 * 7])
    np.testing.assert_array_equal(a, [1.0, 1.0, 0.0, 0.0])
    x, v, a = leader_prediction(10.0, 1.0, t)  # no cap
    np.testing.assert_array_equal(v, [10.0, 11.0, 15.0, 20.0])


def test_stop_tolerance_is_a_parameter():
    # A stage end 0.5 ns before the stop counts as stopped with the default tolerance, and
    # as still braking without one.
    t_stop = 20.0 / 3.0
    t = np.array([0.0, t_stop - 0.5e-9])
    _, v, a = leader_prediction(20.0, -3.0, t)
    assert v[-1] == 0.0 and a[-1] == 0.0 and STOP_TOL == 1e-9
    _, v, a = leader_prediction(20.0, -3.0, t, stop_tol=0.0)
    assert v[-1] > 0.0 and a[-1] == -3.0


# ------------------------------------------------------------------ horizon


def test_reaching_time():
    assert reaching_time(10.0, 100.0, 2.367) == pytest.approx(23.67)
    assert reaching_time(0.1, 100.0, 2.367, t_max=60.0) == 60.0
    assert reaching_time(0.0, 100.0, 2.367) == 0.0 and reaching_time(-1.0, 100.0, 2.0) == 0.0
    assert reaching_time(10.0, 0.0, 2.0) == 0.0 and reaching_time(10.0, -5.0, 2.0) == 0.0
    assert reaching_time(1e-10, 1.0, 2.0, dv_min=1e-9) == 0.0


def test_stage_grid():
    hs = stage_lengths(10.0, 5, 0.1)
    np.testing.assert_allclose(hs, [0.1, 2.475, 2.475, 2.475, 2.475])
    np.testing.assert_array_equal(stage_lengths(10.0, 5, 0.1, uniform=True), np.full(5, 2.0))
    tk = stage_times(hs)
    assert tk[0] == 0.0 and tk[-1] == pytest.approx(10.0) and np.allclose(np.diff(tk), hs, rtol=0, atol=1e-14)
    assert stage_times(hs, t_end=10.0)[-1] == 10.0
    assert untracked_stages(tk, 0.0) == 0 and untracked_stages(tk, 10.0) == 4
    assert untracked_stages(tk, tk[2] + 0.5e-9) == 1  # within 1 ns of a stage end: tracked from it


def test_terminal_stiffness():
    T = 7.3
    kg, kv, ka = terminal_stiffness(T, 1e4)
    assert (kg, kv, ka) == (1e4 * 720.0 / T**5, 1e4 * 192.0 / T**3, 1e4 * 9.0 / T)  # gain first
    assert terminal_stiffness(T) == (720.0 / T**5, 192.0 / T**3, 9.0 / T)


# ------------------------------------------------------------------ headway


@settings(max_examples=200, deadline=None)
@given(v=st.floats(0.0, 50.0), v_l=st.floats(0.0, 50.0), P=st.floats(0.0, 10.0), tau=st.floats(0.1, 3.0),
       d=st.floats(1.0, 10.0), d_l=st.floats(1.0, 10.0))
def test_headway_is_eq12_and_the_config_agrees(v, v_l, P, tau, d, d_l):
    cfg = ControllerConfig(P=P, tau_d=tau, d=d, d_l=d_l)
    want = P + tau * v + v * v / (2.0 * d) - v_l * v_l / (2.0 * d_l)
    assert target_headway(v, v_l, P, tau, d, d_l) == want == cfg.headway(v, v_l)
    hw = Headway.from_config(cfg)
    assert hw(v, v_l) == want
    assert hw.equilibrium(v_l) == pytest.approx(target_headway(v_l, v_l, P, tau, d, d_l), rel=1e-12, abs=1e-12)
    assert hw.slope(v) == tau + v / d


# ------------------------------------------------------------------ memory


def _obs(t, gap, v_l=10.0, v=10.0):
    return Observation(t, v, 0.0, gap, v_l, 0.0)


def test_memory_holds_then_loses_the_leader():
    mem = LeaderMemory(hold_steps=2, detection_range=150.0, dt=0.1)
    mem.reset(_obs(0.0, 30.0))
    assert mem.observe(_obs(0.0, 30.0)) == (LeaderStatus.LEADER, 30.0, 10.0, 0.0)
    # Leader at 10 m/s held, the follower at 12 m/s: the gap shrinks by 0.2 m a step.
    for k in (1, 2):
        status, gap, v_l, a_l = mem.observe(_obs(0.1 * k, math.nan, v=12.0))
        assert status is LeaderStatus.HELD and v_l == 10.0 and a_l == 0.0
        # The odometry uses the previous observation's speed (10 m/s for the first step).
        assert gap == pytest.approx(30.0 + 1.0 * k - (1.0 + 1.2 * (k - 1)))
    status, gap, _, _ = mem.observe(_obs(0.3, math.nan, v=12.0))
    assert status is LeaderStatus.LOST and gap == math.inf and mem.lost_speed == 12.0
    assert mem.observe(_obs(0.4, 25.0))[0] is LeaderStatus.LEADER and mem.lost_speed is None


def test_memory_free_road_and_detection_range():
    mem = LeaderMemory(hold_steps=5, detection_range=100.0, dt=0.1)
    assert mem.observe(_obs(0.0, 120.0))[0] is LeaderStatus.FREE
    assert mem.observe(_obs(0.1, math.inf))[0] is LeaderStatus.FREE
    assert mem.observe(_obs(0.2, math.nan))[0] is LeaderStatus.LOST  # nothing to hold
    assert str(LeaderStatus.HELD) == "held"  # what Command.info["leader"] reports
