"""common/prediction.py: one leader prediction, each law's parameterisation against hand-derived values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mpc_acc.controllers.common.prediction import ACCEL_TIME, STOP_TOL, leader_prediction, leader_state


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-1.0, 40.0), a=st.floats(-6.0, 3.0), t=st.floats(0.0, 60.0),
       t_accel=st.one_of(st.just(math.inf), st.floats(0.0, 10.0)),
       x0=st.one_of(st.none(), st.floats(-10.0, 200.0)))
def test_scalar_prediction_equals_the_array_one_bit_for_bit(v, a, t, t_accel, x0):
    xs, vs, as_ = leader_prediction(v, a, np.array([t]), t_accel, x0=x0)
    assert leader_state(v, a, t, t_accel, x0=x0) == (float(xs[0]), float(vs[0]), float(as_[0]))


def test_prediction_kinematics():
    t = np.array([0.0, 1.0, 5.0, 10.0])
    x, v, a = leader_prediction(20.0, -4.0, t)  # stops at t = 5 s after 20 * 5 / 2 = 50 m
    np.testing.assert_allclose(x, [0.0, 18.0, 50.0, 50.0])
    np.testing.assert_array_equal(v, [20.0, 16.0, 0.0, 0.0])
    np.testing.assert_array_equal(a, [-4.0, -4.0, 0.0, 0.0])
    x, v, a = leader_prediction(10.0, 1.0, t, t_accel=3.0)  # 13 m/s from t = 3 s on
    np.testing.assert_array_equal(v, [10.0, 11.0, 13.0, 13.0])
    np.testing.assert_allclose(x, [0.0, 10.5, 10 * 3 + 4.5 + 13 * 2, 10 * 3 + 4.5 + 13 * 7])
    np.testing.assert_array_equal(a, [1.0, 1.0, 0.0, 0.0])
    x, v, a = leader_prediction(10.0, 1.0, t)  # no cap (mpc-nlp, minjerk)
    np.testing.assert_array_equal(v, [10.0, 11.0, 15.0, 20.0])
    np.testing.assert_allclose(x, 10.0 * t + 0.5 * t * t)
    assert ACCEL_TIME == 3.0  # mpc-qp's default cap


def test_negative_speed_is_floored_and_a_constant_speed_moves_linearly():
    t = np.array([0.0, 2.0])
    x, v, a = leader_prediction(-1.0, -2.0, t)  # already stopped: stays at rest
    np.testing.assert_array_equal(x, [0.0, 0.0])
    np.testing.assert_array_equal(v, [0.0, 0.0])
    np.testing.assert_array_equal(a, [0.0, 0.0])
    x, v, a = leader_prediction(7.0, 0.0, t)
    np.testing.assert_array_equal(x, [0.0, 14.0])
    np.testing.assert_array_equal(v, [7.0, 7.0])


def test_start_position_is_added_first_in_mpc_nlps_order():
    # mpc-nlp predicts positions from the follower's: gap + v t + a t^2 / 2, summed left to
    # right. The sum in that order is what it always computed (bit for bit).
    gap, v_l, a_l = 31.7, 13.3, 0.7
    t = np.array([0.0, 0.1, 2.9, 17.3])
    x, v, a = leader_prediction(v_l, a_l, t, x0=gap)
    np.testing.assert_array_equal(x, (gap + v_l * t) + 0.5 * a_l * t * t)
    np.testing.assert_array_equal(v, v_l + a_l * t)
    # Braking to a stop within t: the stopped leader stays at gap + v^2 / (2 |a|).
    x, v, a = leader_prediction(12.0, -3.0, np.array([0.0, 2.0, 4.0, 9.0]), x0=20.0)
    np.testing.assert_allclose(x, [20.0, 20.0 + 24.0 - 6.0, 20.0 + 24.0, 20.0 + 24.0])
    np.testing.assert_array_equal(a, [-3.0, -3.0, 0.0, 0.0])
    # Without x0 the displacement is not offset (no 0.0 + that would round differently).
    x_none = leader_prediction(v_l, a_l, t)[0]
    np.testing.assert_array_equal(x_none, v_l * t + 0.5 * a_l * t * t)


def test_stop_tolerance_is_a_parameter():
    # A stage end 0.5 ns before the stop counts as stopped with the default tolerance, and
    # as still braking without one.
    t_stop = 20.0 / 3.0
    t = np.array([0.0, t_stop - 0.5e-9])
    _, v, a = leader_prediction(20.0, -3.0, t)
    assert v[-1] == 0.0 and a[-1] == 0.0 and STOP_TOL == 1e-9
    _, v, a = leader_prediction(20.0, -3.0, t, stop_tol=0.0)
    assert v[-1] > 0.0 and a[-1] == -3.0


def test_speed_stop_test_is_minjerks_end_point():
    # Stopped once v_l + a_l t < 0: the displacement is v_l t_stop / 2 = v_l^2 / (2 |a_l|).
    assert leader_state(20.0, -4.0, 8.0, stop_test="speed") == (20.0 * 5.0 / 2.0, 0.0, 0.0)
    # Exactly at the stop (v = 0) the leader still brakes (a = a_l); the time test says a = 0.
    assert leader_state(20.0, -4.0, 5.0, stop_test="speed") == (50.0, 0.0, -4.0)
    assert leader_state(20.0, -4.0, 5.0) == (50.0, 0.0, 0.0)
    # Before the stop both are the constant-acceleration kinematics.
    assert leader_state(20.0, -4.0, 2.0, stop_test="speed") == leader_state(20.0, -4.0, 2.0) == (32.0, 12.0, -4.0)
    # No tolerance: 0.5 ns before the stop the leader is still braking, at a speed of 2e-9 m/s.
    _, v, a = leader_state(20.0, -4.0, 5.0 - 0.5e-9, stop_test="speed")
    assert a == -4.0 and v == pytest.approx(2e-9, rel=1e-6)
    # No floor: a (noisy) negative speed is used as it is.
    assert leader_state(-1.0, 0.5, 2.0, stop_test="speed") == (-1.0 * 2.0 + 0.5 * 0.5 * 4.0, 0.0, 0.5)
    assert leader_state(-1.0, 0.5, 2.0)[1] == 1.0  # the time test floors v_l at 0 first
    # Accelerating: no cap.
    assert leader_state(10.0, 1.0, 10.0, stop_test="speed") == (150.0, 20.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(v=st.floats(0.0, 40.0), a=st.floats(-6.0, 3.0), t=st.floats(0.0, 60.0))
def test_speed_and_time_stop_tests_agree_up_to_rounding_away_from_the_stop(v, a, t):
    # A subnormal deceleration is its own "stop": a t underflows (v = 0, a = -5e-324, t = 0.5:
    # v + a t rounds to -0.0, still braking by the speed test, while the time test's stop is at 0).
    assume(a == 0.0 or abs(a) >= 1e-300)
    xs, vs, as_ = leader_state(v, a, t, stop_test="speed")
    xt, vt, at = leader_state(v, a, t, stop_tol=0.0)
    assert xs == pytest.approx(xt, rel=1e-12, abs=1e-9)
    assert vs == pytest.approx(vt, rel=1e-12, abs=1e-9)
    if a >= 0.0 or abs(t - v / -a) > 1e-9:
        assert as_ == at
