"""The safety shield: the braking certificate and its invariance, with adversarial controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from jerk_sources import Adversary, leader_strategy

from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.base import Command, Controller
from mpc_acc.controllers.safety import SafetyShield, ShieldConfig, braking_margin
from mpc_acc.limits import PROFILES

JIS = PROFILES["jis-d0801"]


def test_margin_matches_hand_computation():
    # Both at 20 m/s, 26 m apart; the leader brakes at 3 m/s^2 instantly (66.67 m to stop),
    # the follower ramps to -3 m/s^2 in 1.2 s (23.28 m, 18.2 m/s left) and brakes (55.21 m).
    expect = 26.0 + 20.0**2 / 6.0 - (20 * 1.2 - 2.5 * 1.2**3 / 6 + 18.2**2 / 6.0)
    assert braking_margin(26.0, 20.0, 0.0, 20.0, JIS, 3.0) == pytest.approx(expect, abs=1e-9)


def test_margin_at_standstill_with_denormal_deceleration():
    # Found by hypothesis: v = 0 and a = -9.6e-201 (a*a underflows to 0) made the stop
    # time a hair negative, left no candidate time and raised ValueError inside the shield.
    lim = PROFILES["jis-d0801"]
    for a in (-9.6e-201, -5e-324, 0.0, 1e-300):
        assert braking_margin(6.0, 0.0, a, 0.0, lim, 9.0) == pytest.approx(6.0, abs=1e-12)


def test_margin_against_fine_simulation():
    rng = np.random.default_rng(0)
    for _ in range(30):
        gap, v, a, vl = rng.uniform(5, 60), rng.uniform(0, 30), rng.uniform(-3, 2), rng.uniform(0, 30)
        m = braking_margin(gap, v, a, vl, JIS, 3.0)
        # Independent: integrate both braking vehicles with a tiny step.
        dt, x, vv, aa, xl, vvl, g = 1e-3, 0.0, v, a, gap, vl, gap
        for _ in range(60000):
            aa = max(aa - 2.5 * dt, -3.0)
            if vv <= 0:
                vv, aa = 0.0, 0.0
            x += vv * dt + 0.5 * aa * dt * dt
            vv = max(vv + aa * dt, 0.0)
            xl += vvl * dt - 0.5 * 3.0 * dt * dt if vvl > 0 else 0.0
            vvl = max(vvl - 3.0 * dt, 0.0)
            g = min(g, xl - x)
            if vv == 0 and vvl == 0:
                break
        # The reference integration has an O(dt) error of a few cm over a full stop.
        assert m <= g + 1e-3 and m == pytest.approx(g, abs=0.05)


leader_st = leader_strategy(59.5)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(leader=leader_st, v=st.floats(0.0, 40.0), gap=st.floats(3.0, 150.0), a=st.floats(-3.0, 2.0),
       seed=st.one_of(st.none(), st.integers(0, 10_000)))
def test_shield_keeps_any_controller_safe_inside_envelope(leader, v, gap, a, seed):
    v0, times, accels = leader
    shield = ShieldConfig()
    assume(braking_margin(gap, v, a, v0, JIS, 3.0) >= shield.s_min + 0.5)  # the claim starts from a safe state
    cfg = ControllerConfig(dt=0.1, limits=JIS)
    ctrl = SafetyShield(Adversary(cfg, seed), shield)
    sc = Scenario(name="h", v0=v, a0=a, gap0=gap, leader=PiecewiseAccelLeader(v0, times, accels), duration=60.0,
                  dt=0.1, limits=JIS, controller="x", config=cfg)
    r = simulate(sc, ctrl)
    assert not r.collision
    assert r.metrics["min_gap"] >= shield.s_min - shield.brake_tol
    assert ctrl.emergencies == 0
    j = r.jerk_cmd[1:]
    assert np.all(np.abs(j) <= 2.5 + 1e-9)
    assert np.all(r.accel_cmd[1:] <= 2.0 + 1e-9) and np.all(r.accel_cmd[1:] >= -3.0 - 1e-9)
    assert np.all(np.isfinite(r.gap)) and np.all(r.v >= 0)


def test_outside_envelope_enters_emergency_and_reports():
    cfg = ControllerConfig(dt=0.1, limits=JIS)
    ctrl = SafetyShield(Adversary(cfg), ShieldConfig())
    # Leader brakes at 8 m/s^2: beyond the envelope's 3 m/s^2.
    leader = PiecewiseAccelLeader(20.0, (0.0, 2.0), (0.0, -8.0))
    sc = Scenario(name="e", v0=20.0, a0=0.0, gap0=30.0, leader=leader, duration=20.0, dt=0.1, limits=JIS,
                  controller="x", config=cfg)
    r = simulate(sc, ctrl)
    assert ctrl.emergencies > 0 and "emergency" in r.modes
    assert np.all(np.isfinite(r.jerk_cmd)) and not math.isnan(r.metrics["min_gap"])
    assert r.metrics["min_accel"] < -3.0  # it used more than the comfort deceleration


class _NaNLaw(Controller):
    """A law whose every command is NaN."""

    name = "nan"

    def reset(self, obs: Observation) -> None:
        pass

    def step(self, obs: Observation) -> Command:
        return Command(jerk=math.nan, info={"status": "broken"})


@pytest.mark.parametrize("profile, want", [("jis-d0801", -2.5), ("none", -5.0)])
def test_a_nan_command_becomes_braking_towards_a_min_whatever_the_gap(profile, want):
    # Far outside the target headway and with no leader at all: the laws' braking law would
    # head for a = 0 there; the shield (inside_only=False) brakes towards a_min at the jerk
    # limit, or at FALLBACK_JERK = 5 m/s^3 towards FALLBACK_DECEL without finite limits.
    shield = SafetyShield(_NaNLaw(ControllerConfig(limits=PROFILES[profile])))
    for gap in (500.0, math.inf):
        obs = Observation(0.0, 20.0, 0.0, gap, 20.0, 0.0)
        shield.reset(obs)
        cmd = shield.step(obs)
        assert cmd.jerk == want and cmd.fallback and cmd.mode == "fallback" and shield.nan_commands == 1


class _Recorder(Controller):
    """A law that coasts (jerk 0) and keeps what the shield passes on to the certificate."""

    name = "recorder"

    def reset(self, obs: Observation) -> None:
        pass

    def step(self, obs: Observation) -> Command:
        return Command(jerk=0.0, info={"status": "coast"})


def test_a_vanished_leader_is_held_braking_at_D_l_for_hold_s_then_dropped():
    # The sensor loses a leader seen at 40 m, 12 m/s (NaN, then a gap that jumps up by 30 m).
    # For hold_s the shield assumes it brakes at D_l from its last seen state; the follower's
    # own travel (its odometry, v dt + a dt^2 / 2) closes the gap. Oracle: that kinematics,
    # stepped here by hand; after hold_s the track is dropped and the sensor's gap counts again.
    cfg = ControllerConfig(dt=0.1, limits=JIS)
    shield = SafetyShield(_Recorder(cfg), ShieldConfig(hold_s=1.0, jump_tol=2.0))
    D_l, dt = shield.D_l, 0.1
    v, a = 15.0, -0.5
    first = Observation(0.0, v, a, 40.0, 12.0, 0.0)
    shield.reset(first)
    shield.step(first)
    gap, v_l = 40.0, 12.0
    for k in range(1, 11):  # ages 0.1 .. 1.0 s: held
        lost = Observation(k * dt, v, a, math.nan if k % 2 else 70.0 + k, 20.0, 0.0)
        held = shield._tracked(lost, (v, a))
        dx_l = max(v_l * dt - 0.5 * D_l * dt * dt, 0.0) if v_l > 0 else 0.0
        gap, v_l = gap + dx_l - max(v * dt + 0.5 * a * dt * dt, 0.0), max(v_l - D_l * dt, 0.0)
        assert held.gap == pytest.approx(gap, abs=1e-12) and held.v_l == pytest.approx(v_l, abs=1e-12)
        assert held.a_l == (-D_l if v_l > 0 else 0.0)
        assert shield.held_steps == k
    # Age 1.1 s > hold_s: dropped, the sensor's observation as it is (NaN: no leader)...
    lost = Observation(1.1, v, a, math.nan, 20.0, 0.0)
    assert shield._tracked(lost, (v, a)) is lost and shield._track is None and shield.held_steps == 10
    # ... and the next reading, however far, starts a new track.
    far = Observation(1.2, v, a, 82.0, 20.0, 0.0)
    assert shield._tracked(far, (v, a)) is far and shield._track == (0.0, 82.0, 20.0)
    # A closer sensor reading always wins over the held track.
    shield.reset(first)
    shield.step(first)
    near = Observation(dt, v, a, 70.0, 12.0, 0.0)  # jumped: held
    assert shield._tracked(near, (v, a)).gap < 40.0
    closer = Observation(2 * dt, v, a, 5.0, 12.0, 0.0)
    assert shield._tracked(closer, (v, a)) is closer
