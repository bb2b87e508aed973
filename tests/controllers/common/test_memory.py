"""common/memory.py: the missing-leader memory, each law's parameterisation against hand-derived values."""

from __future__ import annotations

import math

import pytest

from mpc_acc.controllers import Observation
from mpc_acc.controllers.common.memory import LeaderMemory, LeaderStatus
from mpc_acc.controllers.common.prediction import leader_state

NAN = math.nan


def _obs(t, gap, v_l=10.0, v=10.0, a=0.0, a_l=0.0):
    return Observation(t, v, a, gap, v_l, a_l)


def _qp(**kw):
    return LeaderMemory(kw.pop("hold_steps", 2), kw.pop("detection_range", 150.0), 0.1, **kw)


def _nlp(**kw):
    return LeaderMemory(kw.pop("hold_steps", 2), kw.pop("detection_range", 150.0), 0.1, odometer="jerk",
                        restart_steps=math.inf, beyond_range=LeaderStatus.LOST, **kw)


def test_memory_holds_then_loses_the_leader():
    mem = _qp()
    mem.reset(_obs(0.0, 30.0))
    assert mem.observe(_obs(0.0, 30.0)) == (LeaderStatus.LEADER, 30.0, 10.0, 0.0)
    # Leader at 10 m/s held, the follower at 12 m/s: the gap shrinks by 0.2 m a step.
    for k in (1, 2):
        status, gap, v_l, a_l = mem.observe(_obs(0.1 * k, NAN, v=12.0))
        assert status is LeaderStatus.HELD and v_l == 10.0 and a_l == 0.0 and mem.missing == k
        # The odometry uses the previous observation's speed (10 m/s for the first step).
        assert gap == pytest.approx(30.0 + 1.0 * k - (1.0 + 1.2 * (k - 1)))
    status, gap, _, _ = mem.observe(_obs(0.3, NAN, v=12.0))
    assert status is LeaderStatus.LOST and gap == math.inf and mem.lost_speed == 12.0
    assert mem.observe(_obs(0.4, 25.0))[0] is LeaderStatus.LEADER and mem.lost_speed is None


def test_free_road_and_detection_range():
    mem = _qp(detection_range=100.0)
    assert mem.observe(_obs(0.0, 120.0))[0] is LeaderStatus.FREE
    assert mem.observe(_obs(0.1, math.inf))[0] is LeaderStatus.FREE
    assert mem.observe(_obs(0.2, NAN))[0] is LeaderStatus.LOST  # nothing to hold
    assert str(LeaderStatus.HELD) == "held" and LeaderStatus.LOST == "lost"  # what simulate counts


def test_a_held_leader_beyond_the_range_is_free_or_lost():
    # The last sighting at 99 m, the leader 2 m/s faster: held, it is predicted beyond 100 m.
    for mem, want in ((_qp(detection_range=100.0), LeaderStatus.FREE),
                      (_nlp(detection_range=100.0), LeaderStatus.LOST)):
        mem.observe(_obs(0.0, 99.0, v_l=12.0))
        assert mem.observe(_obs(1.0, NAN))[:2] == (want, math.inf)
        assert (mem.lost_speed is None) == (want is LeaderStatus.FREE)


def test_jerk_odometer_adds_the_commanded_jerk_term():
    # Follower at 10 m/s, a = 1 m/s^2, jerk u = 6 m/s^3 over 0.5 s: 5 + 0.125 + 0.125 m.
    el, u = 0.5, 6.0
    acc, jerk = _qp(hold_steps=5, t_accel=math.inf), _nlp(hold_steps=5)
    acc.dt = jerk.dt = 0.1
    for mem in (acc, jerk):
        mem.reset(_obs(0.0, 30.0, a=1.0))
        mem.observe(_obs(0.0, 30.0, a=1.0))
    # restart_steps = 10 at dt = 0.1 s: 0.5 s is one step for both.
    acc.observe(_obs(el, NAN, a=1.0), jerk=u)
    jerk.observe(_obs(el, NAN, a=1.0), jerk=u)
    assert acc.odometer == 10.0 * el + 0.5 * el * el  # the jerk is not used by "accel"
    assert jerk.odometer == 10.0 * el + 0.5 * el * el + u * el**3 / 6.0 == pytest.approx(5.25)


def test_jerk_odometer_measures_from_the_sighting_in_mpc_nlps_order():
    # mpc-nlp: the travel since the sighting is summed from zero there, and the held gap is
    # (gap + predicted displacement) - travel, summed in that order (bit for bit).
    mem = _nlp(hold_steps=5)
    mem.observe(_obs(0.0, 50.0, v=13.3, a=0.3))  # a sighting long before (odometer moves on)
    mem.observe(_obs(0.1, 47.3, v_l=9.7, v=13.3, a=0.3, a_l=-0.4))
    steps = [(0.2, 13.1, -0.2, 1.5), (0.3, 12.9, 0.1, -0.5), (0.4, 12.7, 0.0, 0.0)]
    prev_v, prev_a, since = 13.3, 0.3, 0.0
    u = 0.7  # commanded over the step before each observation
    for t, v, a, u_next in steps:
        status, gap, v_l, a_l = mem.observe(_obs(t, NAN, v=v, a=a), jerk=u)
        since += prev_v * 0.1 + 0.5 * prev_a * 0.1 * 0.1 + u * 0.1**3 / 6.0
        _, vl, al = leader_state(9.7, -0.4, t - 0.1)
        assert status is LeaderStatus.HELD and (v_l, a_l) == (vl, al)
        assert gap == ((47.3 + 9.7 * (t - 0.1)) + 0.5 * -0.4 * (t - 0.1) ** 2) - since
        prev_v, prev_a, u = v, a, u_next


def test_accel_odometer_measures_the_difference_of_the_total():
    mem = _qp(hold_steps=5)
    mem.observe(_obs(0.0, 50.0, v=13.3, a=0.3))
    mem.observe(_obs(0.1, 47.3, v_l=9.7, v=13.3, a=0.3))
    odo_ref = mem.odometer
    status, gap, _, _ = mem.observe(_obs(0.2, NAN, v=13.1))
    assert status is LeaderStatus.HELD
    assert gap == 47.3 + leader_state(9.7, 0.0, 0.1)[0] - (mem.odometer - odo_ref)
    assert mem.odometer - odo_ref == pytest.approx(13.3 * 0.1 + 0.5 * 0.3 * 0.01)


def test_a_long_interval_is_a_restart_for_mpc_qp_only():
    # 1.0 s between observations at dt = 0.1 s: ten steps, a restart for restart_steps = 10.
    for mem, want in ((_qp(), 0.0), (_nlp(), 10.0)):
        mem.reset(_obs(0.0, 30.0))
        mem.observe(_obs(1.0, 30.0))
        assert mem.odometer == want
    mem = _qp()
    mem.reset(_obs(0.0, 30.0))
    mem.observe(_obs(0.9, 30.0))  # nine steps: odometry
    assert mem.odometer == pytest.approx(9.0)


def test_advance_moves_the_odometry_without_classifying():
    mem = _nlp()
    mem.observe(_obs(0.0, 30.0))
    mem.advance(_obs(0.1, NAN, v=NAN))  # a step without own state: nothing to plan, nothing counted
    assert mem.missing == 0 and mem.odometer == pytest.approx(1.0)
    mem.observe(_obs(0.2, NAN))  # from a previous observation without a speed: no odometry
    assert mem.missing == 1 and mem.odometer == pytest.approx(1.0)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="odometer"):
        LeaderMemory(2, 150.0, 0.1, odometer="exact")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="beyond_range"):
        LeaderMemory(2, 150.0, 0.1, beyond_range=LeaderStatus.HELD)
