"""The lagged plant against the lag-free one: the change of coordinates, the realised jerk, no windup at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.closedloop.plant import Follower, FollowerState
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate


@pytest.mark.parametrize("tau", [0.1, 0.3, 0.5, 1.7])
def test_the_lagged_plant_in_model_coordinates_is_the_lag_free_plant(tau):
    # x_m = x + tau v, v_m = v + tau a, a_m = a_cmd obey the triple integrator driven by
    # the same jerk: the lagged plant (exact exponentials) and the lag-free plant (exact
    # cubics) started from the transformed state agree, as long as the car does not stop.
    rng = np.random.default_rng(int(tau * 10))
    dt = 0.1
    lagged = Follower(FollowerState(3.0, 20.0, 0.7), tau=tau)
    lagged.reset(lagged.state, commanded_accel=-0.4)
    s = lagged.state
    free = Follower(FollowerState(s.x + tau * s.v, s.v + tau * s.a, lagged.commanded_accel))
    for _ in range(80):
        j = float(rng.uniform(-2.5, 2.5))
        lagged.step_jerk(j, dt)
        free.step_jerk(j, dt)
        s, m = lagged.state, free.state
        assert s.v > 0.0  # the transform holds until a stop
        assert s.x + tau * s.v == pytest.approx(m.x, abs=1e-9)
        assert s.v + tau * s.a == pytest.approx(m.v, abs=1e-9)
        assert lagged.commanded_accel == pytest.approx(m.a, abs=1e-9)


@pytest.mark.parametrize(("tau", "a0", "u0", "j"), [(0.3, 0.0, 1.5, -2.5), (0.5, -2.0, 0.5, 2.5),
                                                    (0.2, 1.0, 1.0, 0.0), (1.0, 0.3, -1.0, 4.0)])
def test_accel_rate_is_the_largest_realised_jerk_of_the_step(tau, a0, u0, j):
    # Oracle: a' = (a_cmd - a) / tau sampled finely on the closed-form motion.
    dt = 0.2
    f = Follower(FollowerState(0.0, 15.0, a0), tau=tau)
    f.reset(f.state, commanded_accel=u0)
    f.step_jerk(j, dt)
    probe = Follower(FollowerState(0.0, 15.0, a0), tau=tau)
    rates = []
    for t in np.linspace(1e-6, dt, 400):
        probe.reset(FollowerState(0.0, 15.0, a0), commanded_accel=u0)
        probe.step_jerk(j, float(t))
        rates.append(abs(probe.commanded_accel - probe.state.a) / tau)
    assert f.accel_rate == pytest.approx(max(abs(u0 - a0) / tau, *rates), abs=1e-9)
    assert f.accel_rate >= max(rates) - 1e-12


def test_without_lag_the_realised_jerk_is_the_jerk_and_a_stop_is_no_jerk():
    f = Follower(FollowerState(0.0, 10.0, 0.5))
    f.step_jerk(-1.5, 0.1)
    assert f.accel_rate == 1.5
    stop = Follower(FollowerState(0.0, 0.05, -3.0))  # stops inside the step: a jumps to 0
    stop.step_jerk(0.0, 0.1)
    assert stop.state.v == 0.0 and stop.state.a == 0.0 and stop.accel_rate == 0.0
    stop.step_jerk(-2.0, 0.1)  # stays at rest: nothing moved
    assert stop.accel_rate == 0.0
    idm_like = Follower(FollowerState(0.0, 10.0, 0.0))
    idm_like.step_accel(1.0, 0.1)  # the acceleration jumps: no rate
    assert math.isnan(idm_like.accel_rate)


def test_a_negative_command_does_not_wind_up_at_rest():
    # A minute of negative jerk at standstill: the commanded acceleration is reset to 0 at
    # the end of every step (before: -60 m/s^2), so a positive jerk moves the car at once.
    tau, dt = 0.5, 0.1
    f = Follower(FollowerState(0.0, 0.0, 0.0), tau=tau)
    for _ in range(600):
        f.step_jerk(-1.0, dt)
        assert f.state.v == 0.0 and f.commanded_accel == 0.0
    f.step_jerk(2.0, dt)
    assert f.state.v > 0.0 and f.commanded_accel == pytest.approx(0.2)
    # A positive command at a stop is kept: the car moves off with it.
    g = Follower(FollowerState(0.0, 0.01, -0.5), tau=tau)
    g.reset(g.state, commanded_accel=0.3)
    g.step_jerk(0.0, dt)
    assert g.commanded_accel == pytest.approx(0.3)


def _restart_delays(res, thr=0.5):
    """Seconds from the leader passing ``thr`` m/s after each standstill to the follower passing it."""
    t, v, vl = res.t, res.v, res.v_l
    out = []
    for k in np.nonzero((vl[:-1] <= 1e-9) & (vl[1:] > 1e-9))[0] + 1:
        kl = k + np.nonzero(vl[k:] > thr)[0][0]
        kf = k + np.nonzero(v[k:] > thr)[0][0]
        out.append(float(t[kf] - t[kl]))
    return out


def test_stop_and_go_with_lag_neither_winds_up_nor_starts_late():
    # mpc-qp on stop_and_go (four stops): 0.5-0.6 s from the leader to the follower passing
    # 0.5 m/s without lag, 0.9-1.0 s with a 0.5 s lag (the lag itself). Before the fix the
    # commanded acceleration went below a_min (-3.76 m/s^2 with mpc-nlp).
    base = simulate(load_scenario("stop_and_go"))
    sc = load_scenario("stop_and_go", ["follower.lag=0.5"])
    res = simulate(sc)
    lim = sc.limits
    assert not res.collision and res.solver["emergencies"] == 0
    assert np.all(res.accel_cmd >= lim.a_min - 1e-6) and np.all(res.accel_cmd <= lim.a_max + 1e-6)
    assert all(n == 0 for n in res.metrics["limit_violations"].values())
    lagged, plain = _restart_delays(res), _restart_delays(base)
    assert len(lagged) == len(plain) >= 3
    assert max(lagged) <= max(plain) + 0.5 + 1e-9  # at most the lag's time constant later
