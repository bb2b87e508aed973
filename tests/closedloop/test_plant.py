"""Tests of the follower plant against closed-form and independent ODE solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from mpc_acc.closedloop.plant import Follower, FollowerState, collision
from mpc_acc.controllers.base import Command
from mpc_acc.errors import InputError, ParameterError, ProblemError


def _close(s: FollowerState, x: float, v: float, a: float, tol: float = 1e-10) -> None:
    assert s.x == pytest.approx(x, abs=tol, rel=tol)
    assert s.v == pytest.approx(v, abs=tol, rel=tol)
    assert s.a == pytest.approx(a, abs=tol, rel=tol)


def _ode(x0, v0, a0, u0, j, tau, T, stop=True):
    """Integrate the lagged chain numerically (independent oracle)."""

    def rhs(t, y):
        u = u0 + j * t
        return [y[1], y[2], (u - y[2]) / tau]

    def hit(t, y):
        return y[1]

    hit.terminal = True
    hit.direction = -1
    sol = solve_ivp(rhs, (0.0, T), [x0, v0, a0], events=hit if stop else None, rtol=1e-12, atol=1e-12)
    if stop and sol.t_events[0].size:
        return float(sol.y_events[0][0][0]), 0.0, 0.0, float(sol.t_events[0][0])
    return float(sol.y[0, -1]), float(sol.y[1, -1]), float(sol.y[2, -1]), None


# ---------------------------------------------------------------- no lag


def test_constant_jerk_exact_kinematics():
    x0, v0, a0, j, dt = 3.0, 12.0, 0.7, -0.9, 1.3
    f = Follower(FollowerState(x0, v0, a0))
    s = f.step_jerk(j, dt)
    _close(
        s,
        x0 + v0 * dt + a0 * dt**2 / 2 + j * dt**3 / 6,
        v0 + a0 * dt + j * dt**2 / 2,
        a0 + j * dt,
    )
    assert f.state is s
    assert f.commanded_accel == pytest.approx(a0 + j * dt)


def test_step_is_jerk_alias():
    f1 = Follower(FollowerState(0.0, 5.0, 0.2))
    f2 = Follower(FollowerState(0.0, 5.0, 0.2))
    assert f1.step(0.4, 0.5) == f2.step_jerk(0.4, 0.5)


def test_accel_command_without_lag_jumps():
    f = Follower(FollowerState(1.0, 10.0, -3.0))
    s = f.step_accel(1.5, 2.0)
    _close(s, 1.0 + 10.0 * 2.0 + 1.5 * 4.0 / 2, 10.0 + 3.0, 1.5)


def test_constant_decel_stops_at_analytic_time_and_holds():
    v0, d = 8.0, 2.0  # stops at t = 4 s after 16 m
    f = Follower(FollowerState(0.0, v0, 0.0))
    s = f.step_accel(-d, 5.0)
    _close(s, v0**2 / (2 * d), 0.0, 0.0)
    # stays at rest under a negative command
    s = f.step_accel(-d, 3.0)
    _close(s, v0**2 / (2 * d), 0.0, 0.0)
    # and moves off under a positive one
    s = f.step_accel(1.0, 2.0)
    _close(s, v0**2 / (2 * d) + 2.0, 2.0, 1.0)


def test_jerk_stop_time_is_analytic():
    v0, j = 4.0, -2.0  # v = v0 + j t^2 / 2 = 0 at t_s = 2 s
    ts = math.sqrt(2 * v0 / -j)
    f = Follower(FollowerState(0.0, v0, 0.0))
    s = f.step_jerk(j, 3.0)
    _close(s, v0 * ts + j * ts**3 / 6, 0.0, 0.0)


def test_stop_with_positive_jerk_inside_step():
    # a0 = -4, j = +2: v = 3 - 4 t + t^2 = (t - 1)(t - 3): first zero at t = 1
    f = Follower(FollowerState(0.0, 3.0, -4.0))
    s = f.step_jerk(2.0, 2.0)
    _close(s, 3.0 - 2.0 + 2.0 / 6.0, 0.0, 0.0)


def test_start_at_rest_with_negative_accel_does_not_move():
    f = Follower(FollowerState(5.0, 0.0, -1.0))
    _close(f.step_jerk(0.5, 1.0), 5.0, 0.0, 0.0)


def test_two_half_steps_equal_one_step_without_lag():
    a = Follower(FollowerState(0.0, 20.0, 1.0))
    b = Follower(FollowerState(0.0, 20.0, 1.0))
    a.step_jerk(-1.2, 0.8)
    a.step_jerk(-1.2, 0.8)
    s = b.step_jerk(-1.2, 1.6)
    _close(a.state, s.x, s.v, s.a, tol=1e-12)


# ---------------------------------------------------------------- lag


def test_lag_step_accel_matches_exponential_solution():
    u, tau, T = 2.0, 0.5, 1.7
    f = Follower(FollowerState(0.0, 0.0, 0.0), tau=tau)
    s = f.step_accel(u, T)
    e = math.exp(-T / tau)
    _close(
        s,
        u * (T**2 / 2 - tau * T + tau**2 * (1 - e)),
        u * (T - tau * (1 - e)),
        u * (1 - e),
    )


def test_lag_step_jerk_matches_ode():
    x0, v0, a0, u0, j, tau, T = 2.0, 15.0, -0.5, 0.8, -0.6, 0.4, 2.5
    f = Follower(FollowerState(x0, v0, a0), tau=tau)
    f.reset(FollowerState(x0, v0, a0), commanded_accel=u0)
    s = f.step_jerk(j, T)
    x, v, a, t_stop = _ode(x0, v0, a0, u0, j, tau, T)
    assert t_stop is None
    _close(s, x, v, a, tol=1e-8)
    assert f.commanded_accel == pytest.approx(u0 + j * T)


def test_lag_tiny_step_is_accurate():
    # exercises the series branch of the exponential integrals
    tau, T = 2.0, 1e-5
    f = Follower(FollowerState(0.0, 1.0, 0.0), tau=tau)
    s = f.step_accel(3.0, T)
    e = math.exp(-T / tau)
    assert s.x == pytest.approx(T + 3.0 * (T**2 / 2 - tau * T + tau**2 * (1 - e)), rel=1e-12)
    assert s.a == pytest.approx(3.0 * (1 - e), rel=1e-9)


def test_lag_stop_time_matches_ode_event():
    x0, v0, a0, u0, j, tau, T = 0.0, 3.0, 0.0, -4.0, 0.0, 0.6, 5.0
    f = Follower(FollowerState(x0, v0, a0), tau=tau)
    s = f.step_accel(u0, T)
    x, _, _, t_stop = _ode(x0, v0, a0, u0, j, tau, T)
    assert t_stop is not None and t_stop < T
    _close(s, x, 0.0, 0.0, tol=1e-8)


def test_lag_stop_with_ramp_command_matches_ode():
    # accel overshoots: non-monotone realised acceleration inside the step
    x0, v0, a0, u0, j, tau = 0.0, 1.0, 0.5, -4.0, 1.5, 0.8
    T = 4.0
    f = Follower(FollowerState(x0, v0, a0), tau=tau)
    f.reset(f.state, commanded_accel=u0)
    s = f.step_jerk(j, T)
    x, _, _, t_stop = _ode(x0, v0, a0, u0, j, tau, T)
    assert t_stop is not None
    _close(s, x, 0.0, 0.0, tol=1e-8)


def test_two_half_steps_equal_one_step_with_lag():
    a = Follower(FollowerState(0.0, 20.0, 1.0), tau=0.3)
    b = Follower(FollowerState(0.0, 20.0, 1.0), tau=0.3)
    a.step_jerk(-0.7, 0.9)
    a.step_jerk(-0.7, 0.9)
    s = b.step_jerk(-0.7, 1.8)
    _close(a.state, s.x, s.v, s.a, tol=1e-11)
    assert a.commanded_accel == pytest.approx(b.commanded_accel)


# ---------------------------------------------------------------- invariants


@settings(derandomize=True, max_examples=150, deadline=None)
@given(
    v0=st.floats(0.0, 40.0),
    a0=st.floats(-8.0, 4.0),
    tau=st.sampled_from([0.0, 0.2, 0.7]),
    commands=st.lists(
        st.tuples(st.booleans(), st.floats(-10.0, 10.0), st.floats(0.01, 2.0)),
        min_size=1,
        max_size=15,
    ),
)
def test_speed_never_negative_and_position_never_decreases(v0, a0, tau, commands):
    f = Follower(FollowerState(0.0, v0, a0), tau=tau)
    x_prev = 0.0
    for is_jerk, cmd, dt in commands:
        s = f.step_jerk(cmd, dt) if is_jerk else f.step_accel(cmd, dt)
        assert s.v >= 0.0
        assert math.isfinite(s.x) and math.isfinite(s.a)
        assert s.x >= x_prev - 1e-9
        x_prev = s.x


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    v0=st.floats(0.0, 30.0),
    a0=st.floats(-5.0, 3.0),
    u=st.floats(-6.0, 3.0),
    tau=st.floats(0.05, 1.5),
    T=st.floats(0.05, 4.0),
)
def test_lag_accel_step_matches_ode_with_stops(v0, a0, u, tau, T):
    f = Follower(FollowerState(0.0, v0, a0), tau=tau)
    s = f.step_accel(u, T)
    x, v, a, _ = _ode(0.0, v0, a0, u, 0.0, tau, T)
    _close(s, x, v, a, tol=1e-6)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    v0=st.floats(0.0, 30.0),
    a0=st.floats(-5.0, 3.0),
    u0=st.floats(-6.0, 3.0),
    j=st.floats(-5.0, 5.0),
    tau=st.floats(0.05, 1.5),
    T=st.floats(0.05, 4.0),
)
def test_lag_jerk_step_matches_ode_with_stops(v0, a0, u0, j, tau, T):
    f = Follower(FollowerState(0.0, v0, a0), tau=tau)
    f.reset(f.state, commanded_accel=u0)
    s = f.step_jerk(j, T)
    x, v, a, _ = _ode(0.0, v0, a0, u0, j, tau, T)
    _close(s, x, v, a, tol=1e-6)


# ---------------------------------------------------------------- errors and misc


def test_collision():
    assert collision(0.0) and collision(-0.1)
    assert not collision(1e-9)


@pytest.mark.parametrize("tau", [-0.1, math.nan, math.inf])
def test_bad_tau(tau):
    with pytest.raises(InputError, match=r"follower\.tau"):
        Follower(tau=tau)


def test_negative_tau_is_parameter_error():
    with pytest.raises(ParameterError):
        Follower(tau=-1.0)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan, math.inf])
def test_bad_dt(dt):
    f = Follower(FollowerState(0.0, 1.0, 0.0))
    with pytest.raises(ProblemError) as exc:
        f.step_jerk(0.0, dt)
    assert exc.value.field == "follower.dt"


def test_bad_command():
    f = Follower()
    with pytest.raises(ProblemError, match=r"follower\.jerk"):
        f.step_jerk(math.nan, 0.1)
    with pytest.raises(ProblemError, match=r"follower\.accel_command"):
        f.step_accel(math.inf, 0.1)


def test_state_rejects_negative_speed_and_is_frozen():
    with pytest.raises(ProblemError) as exc:
        FollowerState(0.0, -1.0, 0.0)
    assert exc.value.field == "follower.v"
    s = FollowerState(0.0, 1.0, 0.0)
    with pytest.raises(AttributeError):
        s.v = 2.0  # type: ignore[misc]


def test_reset():
    f = Follower(FollowerState(0.0, 10.0, 0.0), tau=0.5)
    f.step_accel(1.0, 1.0)
    f.reset(FollowerState(1.0, 2.0, 0.5))
    assert f.state == FollowerState(1.0, 2.0, 0.5)
    assert f.commanded_accel == 0.5
    assert np.isclose(f.tau, 0.5)


# ---------------------------------------------------------------- apply(cmd, dt)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(
    v0=st.floats(0.0, 40.0),
    a0=st.floats(-8.0, 4.0),
    tau=st.sampled_from([0.0, 0.3]),
    commands=st.lists(
        st.tuples(st.booleans(), st.floats(-10.0, 10.0), st.floats(0.01, 1.0)), min_size=1, max_size=12
    ),
)
def test_apply_is_step_jerk_or_step_accel(v0, a0, tau, commands):
    # One entry point for both kinds of command: the same states, bit for bit, and the same
    # commanded acceleration (the lag's memory) as the two methods it dispatches to.
    by_apply = Follower(FollowerState(0.0, v0, a0), tau=tau)
    by_step = Follower(FollowerState(0.0, v0, a0), tau=tau)
    for is_jerk, value, dt in commands:
        cmd = Command(jerk=value) if is_jerk else Command(accel=value)
        got = by_apply.apply(cmd, dt)
        want = by_step.step_jerk(value, dt) if is_jerk else by_step.step_accel(value, dt)
        assert got == want and by_apply.state is got
        assert by_apply.commanded_accel == by_step.commanded_accel


def test_apply_takes_the_command_kind_not_the_value():
    # The same number as a jerk and as an acceleration moves the plant differently.
    f_j, f_a = Follower(FollowerState(0.0, 10.0, 0.0)), Follower(FollowerState(0.0, 10.0, 0.0))
    f_j.apply(Command(jerk=1.0), 1.0)
    f_a.apply(Command(accel=1.0), 1.0)
    assert f_j.state.a == pytest.approx(1.0) and f_j.state.v == pytest.approx(10.5)
    assert f_a.state.a == pytest.approx(1.0) and f_a.state.v == pytest.approx(11.0)


def test_apply_refuses_a_command_without_jerk_or_accel():
    class Empty:
        jerk = None
        accel = None

    with pytest.raises(ParameterError, match="neither a jerk nor an acceleration"):
        Follower().apply(Empty(), 0.1)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=r"follower\.jerk"):
        Follower().apply(Command(jerk=math.nan), 0.1)

