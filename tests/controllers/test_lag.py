"""LagCompensation: the MPCs and the shield on the lagged plant (docs/safety.md, "Actuator lag")."""

from __future__ import annotations

import itertools
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from jerk_sources import Adversary, FixedJerk, leader_strategy

from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import Scenario, load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.controllers.lag import LagCompensation, lag_jerk_margin, lagged_limits
from mpc_acc.controllers.safety import SafetyShield, ShieldConfig
from mpc_acc.errors import ParameterError, ProblemError
from mpc_acc.limits import PROFILES
from mpc_acc.tools.stress import VIOLATION_KINDS, boundary_case, check_run, model_margin

JIS, ISO = PROFILES["jis-d0801"], PROFILES["iso-15622-2018"]


def test_only_the_mpcs_are_wrapped_and_only_with_a_lag():
    for name in ("mpc-qp", "mpc-nlp"):
        assert isinstance(make_controller(name, ControllerConfig()), SafetyShield)
        lagged = make_controller(name, ControllerConfig(actuator_lag=0.3))
        assert isinstance(lagged, LagCompensation) and isinstance(lagged.inner, SafetyShield)
        assert lagged.name == name and lagged.emergencies == 0 and lagged.failures == 0
    for name in ("minjerk", "idm", "gm", "helly"):
        assert not isinstance(make_controller(name, ControllerConfig(actuator_lag=0.3)), LagCompensation)


def test_the_controller_lag_defaults_to_the_plant_and_may_be_overridden():
    assert load_scenario("stop_and_go", ["follower.lag=0.4"]).config.actuator_lag == 0.4
    sc = load_scenario("stop_and_go", ["follower.lag=0.4", "controller.lag=0.2"])
    assert sc.lag == 0.4 and sc.config.actuator_lag == 0.2
    with pytest.raises(ProblemError, match=r"controller\.lag"):
        load_scenario("stop_and_go", ["controller.lag=2.5"])
    with pytest.raises(ParameterError, match="actuator_lag"):
        ControllerConfig(actuator_lag=-0.1)


def test_the_model_observation_is_the_change_of_coordinates():
    inner = make_controller("mpc-qp", ControllerConfig())
    wrap = LagCompensation(inner, 0.5)
    m = wrap.model_observation(Observation(1.0, 20.0, -1.0, 30.0, 18.0, 0.5, a_cmd=-2.0))
    assert (m.t, m.v, m.a, m.gap, m.v_l, m.a_l, m.a_cmd) == (1.0, 19.5, -2.0, 20.0, 18.0, 0.5, -2.0)
    unknown = wrap.model_observation(Observation(1.0, 20.0, -1.0, 30.0, 18.0, 0.5))  # a_cmd NaN: taken as a
    assert unknown.a == -1.0
    free = wrap.model_observation(Observation(1.0, 20.0, 0.0, math.inf, 0.0, 0.0, a_cmd=0.0))
    assert free.gap == math.inf


def test_the_jerk_margin_is_zero_for_a_constant_limit_and_proved_for_iso():
    assert lagged_limits(JIS, 0.5, 0.1) is JIS and lag_jerk_margin(JIS, 0.5, 0.2) == 0.0
    assert lagged_limits(ISO, 0.0, 0.1) is ISO
    # ISO: steepest fall 0.2 m/s^3 per m/s (5 -> 4 over 0..5 m/s); a_max 2, max |a| 3.
    m = 0.2 * (2.0 * (0.5 + 0.1) + 0.5 * 3.0)
    assert lag_jerk_margin(ISO, 0.5, 0.1) == pytest.approx(m)
    lim = lagged_limits(ISO, 0.5, 0.1)
    assert lim.jerk_values == pytest.approx(tuple(j - m for j in ISO.jerk_values))
    assert (lim.a_min, lim.a_max, lim.time_gap) == (ISO.a_min, ISO.a_max, ISO.time_gap)


@pytest.mark.parametrize("name", ["mpc-qp", "mpc-nlp"])
def test_a_negative_model_speed_gives_a_finite_braking_command(name):
    # The car still rolls (v = 0.3 m/s) but brakes hard (a = -2.5): v_m = v + tau a < 0.
    # The MPC relaxes v >= 0 and the shield brakes; nothing is NaN, nothing raises.
    ctrl = make_controller(name, ControllerConfig(dt=0.1, horizon=30, limits=JIS, actuator_lag=0.5))
    for gap, v_l in ((6.5, 0.0), (40.0, 5.0), (math.inf, 0.0)):
        obs = Observation(0.0, 0.3, -2.5, gap, v_l, 0.0, a_cmd=-2.0)
        ctrl.reset(obs)
        for k in range(5):
            cmd = ctrl.step(Observation(0.1 * k, 0.3, -2.5, gap, v_l, 0.0, a_cmd=-2.0))
            assert cmd.jerk is not None and math.isfinite(cmd.jerk)
            assert -2.5 - 1e-9 <= cmd.jerk <= 2.5 + 1e-9


def _clean(res) -> dict[str, int]:
    c = check_run(res)
    return {k: c[k] for k in ("collisions", "emergencies", "nan", "limit_violations", *VIOLATION_KINDS)}


GRID = list(itertools.product(("jis-d0801", "iso-15622-2018"), (0.0, 0.3, 0.5), (0.05, 0.2),
                              (0.0, 10.0, 20.0, 30.0, 40.0), (-3.0, 0.0, 2.0)))
# mpc-nlp takes 1-3 s per run: by default the 36 cases with dt = 0.2, v0 in {0, 20, 40} and a0 in
# {-3, 2} (every lag and profile); MPC_ACC_FULL_GRID=1 runs all 180.
NLP_GRID = GRID if os.environ.get("MPC_ACC_FULL_GRID") else [
    g for g in GRID if g[2] == 0.2 and g[3] in (0.0, 20.0, 40.0) and g[4] != 0.0]


@pytest.mark.parametrize("name", ["mpc-qp", "mpc-nlp"])
def test_the_envelope_edge_grid_holds_with_lag(name):
    # Issue 13: a 40 m/s leader braking at 3.0 m/s^2 (= D_l) from t = 0, the follower exactly on
    # the boundary of the certificate of the lag model's state (model_margin = s_min), until the
    # leader has stopped plus 5 s. Every step: no collision, no commanded or realised limit
    # violation, no emergency, no NaN.
    grid = GRID if name == "mpc-qp" else NLP_GRID
    bad = []
    for prof, lag, dt, v0, a0 in grid:
        sc = boundary_case(v0, a0, dt, PROFILES[prof], lag, controller=name)
        assert model_margin(sc.gap0, v0, a0, 40.0, PROFILES[prof], lag, dt) == pytest.approx(2.0, abs=1e-9)
        out = _clean(simulate(sc, step_budget_s=None))
        if any(out.values()):
            bad.append(((prof, lag, dt, v0, a0), out))
    assert not bad, bad


leader_st = leader_strategy(39.5)


@settings(max_examples=50, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(leader=leader_st, v=st.floats(0.0, 40.0), gap=st.floats(3.0, 150.0), a=st.floats(-3.0, 2.0),
       lag=st.floats(0.05, 0.5), dt=st.sampled_from([0.05, 0.1, 0.2]), profile=st.sampled_from(["jis-d0801",
                                                                                              "iso-15622-2018"]),
       seed=st.one_of(st.none(), st.integers(0, 10_000)))
def test_the_wrapped_shield_keeps_the_real_gap_inside_the_envelope(leader, v, gap, a, lag, dt, profile, seed):
    # Any jerk source behind LagCompensation + SafetyShield on the lagged plant: the real gap
    # stays above s_min - brake_tol, no emergency, and the comfort limits hold on what the plant
    # receives and on what it realises.
    v0, times, accels = leader
    lim = PROFILES[profile]
    shield = ShieldConfig()
    assume(model_margin(gap, v, a, v0, lim, lag, dt) >= shield.s_min)
    cfg = ControllerConfig(dt=dt, limits=lagged_limits(lim, lag, dt), actuator_lag=lag)
    ctrl = LagCompensation(SafetyShield(Adversary(cfg, seed, j_max=5.0), shield), lag)
    sc = Scenario(name="h", v0=v, a0=a, gap0=gap, leader=PiecewiseAccelLeader(v0, times, accels), duration=40.0,
                  dt=dt, lag=lag, limits=lim, controller="x", config=cfg)
    r = simulate(sc, ctrl, step_budget_s=None)
    assert not r.collision and r.metrics["min_gap"] >= shield.s_min - shield.brake_tol
    assert ctrl.emergencies == 0
    viol = r.metrics["limit_violations"]
    assert all(viol[k] == 0 for k in VIOLATION_KINDS), viol
    assert np.all(np.isfinite(r.gap)) and np.all(np.isfinite(r.accel_cmd))


@pytest.mark.parametrize("capped", [True, False])
def test_the_standstill_cap_keeps_the_move_off_jerk_within_the_limit(capped):
    # Creeping to a stop (v = 1 mm/s, a = -0.2) with a_cmd = 1.0 (e = 1.2 <= J tau = 1.25) while
    # the inner law pushes +2.5: the car stops early in the step, a_cmd integrates on at rest to
    # 1.5 and the next step moves off with a' = 1.5 / 0.5 = 3 > 2.5. The cap ends the step at
    # a_cmd = tau J = 1.25: the move-off is at 2.5.
    from mpc_acc.closedloop.plant import Follower, FollowerState

    tau, dt = 0.5, 0.2
    cfg = ControllerConfig(dt=dt, limits=JIS, actuator_lag=tau)
    ctrl = LagCompensation(FixedJerk(cfg, 2.5), tau)
    plant = Follower(FollowerState(0.0, 0.001, -0.2), tau=tau)
    plant.reset(plant.state, commanded_accel=1.0)
    obs = Observation(0.0, 0.001, -0.2, 50.0, 0.0, 0.0, a_cmd=1.0)
    jerk = ctrl.step(obs).jerk if capped else 2.5
    assert jerk == pytest.approx(1.25 if capped else 2.5)
    plant.step_jerk(jerk, dt)
    assert plant.state.v == 0.0
    plant.step_jerk(0.0, dt)
    assert (plant.accel_rate <= 2.5 + 1e-9) is capped


def test_the_model_prediction_bounds_the_farthest_point_of_the_step():
    # Oracle: the cubic sampled finely. A braking model reaches its farthest point inside the
    # step; the end point (the lag-free prediction) is then too optimistic about the gap.
    from mpc_acc.controllers.safety import _peak_displacement

    rng = np.random.default_rng(3)
    for _ in range(300):
        v, a, j, dt = rng.uniform(-1, 3), rng.uniform(-3, 2), rng.uniform(-5, 5), rng.choice([0.05, 0.1, 0.2])
        t = np.linspace(0.0, dt, 2001)
        x = v * t + 0.5 * a * t**2 + j * t**3 / 6
        peak = _peak_displacement(v, a, j, dt)
        assert peak >= x.max() - 1e-12 and peak == pytest.approx(x.max(), abs=1e-8)
    assert _peak_displacement(0.5, -3.0, 0.0, 0.2) == pytest.approx(0.5**2 / 6.0)  # the end point is 0.04
