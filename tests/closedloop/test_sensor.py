"""The sensor: true observations (gap, cut-in jump), its range, and the fault injection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.closedloop.faults import FAULT_KINDS, RandomFaults, ScheduledFaults
from mpc_acc.closedloop.leaders import ConstantSpeedLeader, CutInLeader, SineLeader
from mpc_acc.closedloop.plant import FollowerState
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.sensor import Sensor
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.base import Command, Controller
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES


def _readings(sensor: Sensor, steps: int, dt: float = 0.1, v: float = 10.0):
    """Observe and report ``steps`` steps of a follower at constant speed ``v``."""
    truth, seen = [], []
    for k in range(steps):
        t = k * dt
        obs = sensor.observe(t, FollowerState(v * t, v, 0.0))
        truth.append(obs)
        seen.append(sensor.report(obs))
    return truth, seen


def test_observe_is_the_gap_and_the_leader_state():
    lead = SineLeader(15.0, 3.0, 20.0)
    sensor = Sensor(lead, gap0=40.0)
    st = FollowerState(12.0, 11.0, 0.4)
    obs = sensor.observe(2.5, st)
    xl, vl, al = lead.state(2.5)
    assert obs == Observation(t=2.5, v=11.0, a=0.4, gap=40.0 + xl - 12.0, v_l=vl, a_l=al)
    assert sensor.leader_x == 40.0 + xl
    assert sensor.report(obs) is obs  # no range, no faults: the truth itself, no copy


def test_cut_in_sets_the_gap_once_at_the_cut_in_time():
    lead = CutInLeader(20.0, time=1.0, gap=8.0, new_speed=15.0)
    truth, _ = _readings(Sensor(lead, gap0=50.0), 30)
    gaps = np.array([o.gap for o in truth])
    assert gaps[10] == pytest.approx(8.0, abs=1e-12)  # t = 1.0: the new vehicle is 8 m ahead
    assert gaps[9] == pytest.approx(50.0 + 0.9 * (20.0 - 10.0))
    # after the cut-in the gap evolves with the new vehicle's speed, without a second jump
    assert np.allclose(np.diff(gaps[10:]), 0.1 * (15.0 - 10.0))


def test_reset_starts_the_run_again():
    lead = CutInLeader(20.0, time=0.5, gap=8.0, new_speed=15.0)
    sensor = Sensor(lead, gap0=50.0, faults=ScheduledFaults({2: "dropout"}))
    first = _readings(sensor, 10)
    sensor.reset()
    assert math.isnan(sensor.leader_x)
    assert _readings(sensor, 10) == first


def test_range_reports_no_vehicle_beyond_it():
    sensor = Sensor(ConstantSpeedLeader(10.0), gap0=120.0, max_range=100.0)
    obs = sensor.observe(0.0, FollowerState(0.0, 10.0, 0.0))
    assert obs.gap == 120.0  # the truth is kept
    assert sensor.detect(obs).gap == math.inf and sensor.report(obs).gap == math.inf
    near = sensor.observe(0.1, FollowerState(30.0, 10.0, 0.0))
    assert sensor.report(near) is near


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_each_fault_kind_corrupts_only_its_steps(kind):
    steps = (12, 13, 14)
    faults = ScheduledFaults(dict.fromkeys(steps, kind), np.random.default_rng(1), delay_steps=4)
    truth, seen = _readings(Sensor(SineLeader(12.0, 4.0, 5.0), gap0=30.0, faults=faults), 20)
    for k, (o, s) in enumerate(zip(truth, seen, strict=True)):
        if k not in steps:
            assert s is o
            continue
        assert (s.t, s.v) == (o.t, o.v)
        if kind == "nan":
            assert math.isnan(s.gap) and math.isnan(s.v_l) and math.isnan(s.a_l) and s.a == o.a
        elif kind == "dropout":
            assert s.gap == math.inf and (s.v_l, s.a_l, s.a) == (o.v_l, o.a_l, o.a)
        elif kind == "jump":
            assert 0.5 <= s.gap / o.gap <= 3.0 and s.gap != o.gap and s.v_l == o.v_l
        elif kind == "nan_state":
            assert math.isnan(s.a) and (s.gap, s.v_l, s.a_l) == (o.gap, o.v_l, o.a_l)
        elif kind == "noise":
            assert s.gap != o.gap and s.v_l != o.v_l and s.a_l == o.a_l
            assert abs(s.gap - o.gap) < 6.0 and abs(s.v_l - o.v_l) < 3.0  # 6 sigma
        else:  # delay: the leader part of the reading 4 steps earlier
            old = truth[k - 4]
            assert (s.gap, s.v_l, s.a_l) == (old.gap, old.v_l, old.a_l) and s.a == o.a
    assert faults.counts == {kind: 3}


def test_delay_before_the_history_is_long_enough_gives_the_oldest_reading():
    faults = ScheduledFaults({1: "delay"}, delay_steps=5)
    truth, seen = _readings(Sensor(ConstantSpeedLeader(20.0), gap0=30.0, faults=faults), 3)
    assert seen[1].gap == truth[0].gap != truth[1].gap


def test_random_faults_come_in_bursts_of_the_given_kinds():
    rng = np.random.default_rng(7)
    faults = RandomFaults(rng, rate=0.1, kinds=("dropout", "nan"), max_burst=3)
    _, seen = _readings(Sensor(ConstantSpeedLeader(20.0), gap0=30.0, faults=faults), 2000)
    bad = np.array([not math.isfinite(s.gap) for s in seen])
    assert faults.injected > 50 and sum(faults.counts.values()) == bad.sum()
    assert set(faults.counts) == {"dropout", "nan"}
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]]))))[::2]
    assert runs.max() <= 2 * 3  # two bursts may touch, a burst is at most 3 steps
    assert RandomFaults(np.random.default_rng(0), rate=0.0).kind_at(0) is None


def test_fault_models_refuse_bad_settings():
    with pytest.raises(ParameterError, match="unknown fault kind 'smoke'"):
        ScheduledFaults({3: "smoke"})
    with pytest.raises(ParameterError, match="unknown fault kind"):
        RandomFaults(np.random.default_rng(0), kinds=("nan", "teleport"))
    with pytest.raises(ParameterError, match="rate"):
        RandomFaults(np.random.default_rng(0), rate=1.5)
    with pytest.raises(ParameterError, match="delay_steps"):
        ScheduledFaults({}, delay_steps=0)
    with pytest.raises(ParameterError, match="max_range"):
        Sensor(ConstantSpeedLeader(10.0), gap0=10.0, max_range=0.0)


class _Spy(Controller):
    """Holds the speed and records every observation it is given."""

    name = "spy"

    def __init__(self) -> None:
        super().__init__(ControllerConfig())
        self.seen: list[Observation] = []
        self.first: Observation | None = None

    def reset(self, obs: Observation) -> None:
        self.first = obs

    def step(self, obs: Observation) -> Command:
        self.seen.append(obs)
        return Command(jerk=0.0, mode="cruise")


def test_simulate_injects_faults_in_what_the_controller_sees_not_in_the_record():
    jis = PROFILES["jis-d0801"]
    sc = Scenario(name="spy", v0=20.0, a0=0.0, gap0=30.0, leader=ConstantSpeedLeader(20.0), duration=2.0,
                  dt=0.1, limits=jis, config=ControllerConfig(limits=jis))
    spy = _Spy()
    r = simulate(sc, spy, faults=ScheduledFaults({0: "nan", 5: "dropout", 6: "dropout"}))
    gaps = [o.gap for o in spy.seen]
    assert math.isnan(gaps[0]) and gaps[5] == gaps[6] == math.inf
    assert np.all(np.array(gaps[1:5] + gaps[7:]) == 30.0)
    assert spy.first is not None and spy.first.gap == 30.0  # the reset reading is never corrupted
    assert np.all(r.gap == 30.0)  # the record is the truth
    assert r.solver["sensor_faults"] == {"dropout": 2, "nan": 1}
    assert "sensor_faults" not in simulate(sc, _Spy()).solver  # no fault model, no entry
