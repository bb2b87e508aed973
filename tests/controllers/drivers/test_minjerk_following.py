"""minjerk in closed loop: it follows without colliding inside the envelope (issue 14, item 1).

Oracles are physical: no collision; in benign following (leader deceleration well inside the
envelope of docs/safety.md) a time gap of at least 1.0 s (the steady-state limit of JIS D 0801)
and no acceleration beyond the comfort limits of the profile; at standstill the gap P of Eq. 12.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpc_acc.catalog import scenario_names
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate

PERIODS = [2, 3, 4, 5, 8, 10, 15, 20, 40, 80]  # [s]
AMPLITUDES = [0.2, 1.0]  # [m/s]
TIME_GAP_FLOOR = 1.0  # [s] JIS D 0801 steady-state time gap; measured >= 1.17 s on every run below
BENIGN_JERK = 2.5 + 1e-9  # [m/s^3] the profile's jerk limit (no standstill in these runs)


def _sine(period: float, amplitude: float, arrival: str = "fixed"):
    return load_scenario("sine_leader", [
        "controller.name=minjerk", f"controller.arrival={arrival}", "leader.speed=20", "follower.speed=20",
        "leader.gap=26", f"leader.amplitude={amplitude}", f"leader.period={period}", "simulation.duration=240"])


def _drop(arrival: str = "fixed"):
    # Following at 25 m/s at the proper headway; the leader slows to 20 m/s at 1 m/s^2.
    return load_scenario("leader_brake", [
        "controller.name=minjerk", f"controller.arrival={arrival}", "leader.speed=25", "follower.speed=25",
        "leader.gap=31", "leader.decel=1", "leader.final_speed=20", "simulation.duration=150"])


def _assert_benign(res):
    m, lim = res.metrics, res.scenario.limits
    assert not res.collision, res.notes
    assert m["min_time_gap"] >= TIME_GAP_FLOOR
    assert lim.a_min <= m["min_accel"] and m["max_accel"] <= lim.a_max
    assert m["max_abs_jerk"] <= BENIGN_JERK


@pytest.mark.parametrize("period", PERIODS)
@pytest.mark.parametrize("amplitude", AMPLITUDES)
def test_sine_leader_grid(period, amplitude):
    _assert_benign(simulate(_sine(period, amplitude)))


@pytest.mark.parametrize("period", [2, 5, 20, 80])
def test_sine_leader_replanning(period):
    _assert_benign(simulate(_sine(period, 1.0, arrival="replan")))


@pytest.mark.parametrize("arrival", ["fixed", "replan"])
def test_speed_drop(arrival):
    res = simulate(_drop(arrival))
    _assert_benign(res)
    assert abs(res.v[-1] - 20.0) < 0.05 and abs(res.gap[-1] - res.scenario.config.headway(20.0, 20.0)) < 0.5


@pytest.mark.parametrize("name", scenario_names())
def test_every_shipped_scenario_without_collision(name):
    res = simulate(load_scenario(name, ["controller.name=minjerk"]))
    P = res.scenario.config.P
    assert not res.collision, res.notes
    assert res.metrics["min_gap"] >= P - 1.0  # measured >= 5.39 m with P = 6 m
    # Only the envelope's edge (a leader braking at 3 m/s^2 from 1.3 s) and a cut-in below the
    # time-gap limit ask for more than the comfort deceleration; never more than d.
    assert res.metrics["min_accel"] >= -res.scenario.config.d
    if name not in ("leader_brake", "cut_in"):
        assert res.metrics["min_accel"] >= res.scenario.limits.a_min


@pytest.mark.parametrize("trace", ["wltc", "hwfet", "cmap"])
def test_other_shipped_traces_without_collision(trace):
    res = simulate(load_scenario("udds", ["controller.name=minjerk", f"leader.trace={trace}",
                                          "simulation.duration=2000"]))
    assert not res.collision, res.notes
    assert res.metrics["min_gap"] >= res.scenario.config.P - 1.0
    assert res.metrics["min_accel"] >= res.scenario.limits.a_min


def test_stop_and_go_stops_at_the_standstill_gap_and_starts_when_the_leader_leaves():
    res = simulate(load_scenario("stop_and_go", ["controller.name=minjerk"]))
    P = res.scenario.config.P
    rest = (res.v_l == 0.0) & (res.v < 0.05)
    assert rest.sum() >= 20  # at rest behind the stopped leader in every dwell (measured 33 steps)
    assert np.all(np.abs(res.gap[rest] - P) < 0.5)  # measured 6.001-6.011 m
    starts = np.flatnonzero((res.v_l[1:] > 0.0) & (res.v_l[:-1] == 0.0)) + 1
    assert starts.size == 4
    for k in starts:
        # Moving off (0.5 m/s) once the gap exceeds S(v_l) = P + tau_d v_l again: measured 2.7-2.9 s.
        assert res.t[k + np.argmax(res.v[k:] > 0.5)] - res.t[k] <= 4.0
    assert res.metrics["min_gap"] >= P - 0.5
