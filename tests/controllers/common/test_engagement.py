"""common/engagement.py: the (re)engagement rule, each law's parameterisation against hand-derived values."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mpc_acc.approach.headway import target_headway
from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.common.engagement import Engagement
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.limits import PROFILES

P_STAR = 2.367


def _qp_rule(**kw):
    return Engagement(P_STAR, 60.0, 0.5, remaining="arrival", **kw)


def test_fixed_arrival_engages_once_and_shrinks():
    eng = _qp_rule()
    assert eng.t_arrival is None and eng.update(0.0, 0.3, 184.0) == 0.0  # dv <= engage_dv: regulate
    t_rem = eng.update(1.0, 10.0, 184.0)  # the paper's approach: p L / dv = 43.5528 s
    assert t_rem == pytest.approx(43.5528) and eng.t_arrival == 1.0 + P_STAR * 184.0 / 10.0
    # Fixed: later observations do not move it; the remaining time shrinks.
    assert eng.update(2.0, 3.0, 50.0) == pytest.approx(42.5528)
    assert eng.t_arrival == 1.0 + P_STAR * 184.0 / 10.0
    assert eng.time_left(40.0) == pytest.approx(4.5528) and eng.time_left(50.0) == 0.0


def test_after_the_arrival_only_a_clear_approach_reengages():
    for after_arrival, want in ((True, 60.0 + P_STAR * 10.0 / 1.0), (False, 1.0 + P_STAR * 184.0 / 10.0)):
        eng = _qp_rule(after_arrival=after_arrival)
        eng.update(1.0, 10.0, 184.0)
        assert eng.update(50.0, 0.3, 10.0) == 0.0  # arrived; dv too small to re-engage
        eng.update(60.0, 1.0, 10.0)  # a clear approach: re-engages unless after_arrival is False (minjerk)
        assert eng.t_arrival == want


def test_reaching_time_cap_and_no_approach_from_inside():
    eng = _qp_rule()
    assert eng.update(0.0, 0.6, 100.0) == 60.0  # 2.367 * 100 / 0.6 = 394.5 s, capped
    eng = _qp_rule()
    assert eng.update(0.0, 5.0, -1.0) == 0.0 and eng.t_arrival is None  # inside the headway: no approach
    uncapped = Engagement(P_STAR, engage_dv=1e-9)
    assert uncapped.update(0.0, 0.6, 100.0) == pytest.approx(394.5)


def test_drop_inside_drops_a_pending_arrival():
    # mpc-nlp: a pending arrival is dropped once the follower is inside the target headway.
    kept, dropped = _qp_rule(), _qp_rule(drop_inside=True)
    for eng in (kept, dropped):
        eng.update(0.0, 10.0, 184.0)
    assert kept.update(5.0, 2.0, -1.0) == pytest.approx(43.5528 - 5.0)
    assert dropped.update(5.0, 2.0, -1.0) == 0.0 and dropped.t_arrival is None
    # Outside the headway again, a clear approach engages anew from now.
    assert dropped.update(6.0, 2.0, 20.0) == pytest.approx(P_STAR * 20.0 / 2.0)
    # After the arrival nothing is pending, so nothing is dropped.
    eng = _qp_rule(drop_inside=True)
    eng.update(0.0, 10.0, 184.0)
    eng.update(50.0, 0.0, -1.0)
    assert eng.t_arrival == P_STAR * 184.0 / 10.0


def test_replanning_thresholds_and_remaining_time():
    # Replanning recomputes every step; mpc-qp needs any dv > 0, mpc-nlp dv > engage_dv.
    qp = _qp_rule(replan=True)
    nlp = Engagement(P_STAR, 60.0, 0.5, replan=True, replan_dv=0.5, drop_inside=True)
    assert qp.update(0.0, 0.3, 5.0) == pytest.approx(P_STAR * 5.0 / 0.3)
    assert nlp.update(0.0, 0.3, 10.0) == 0.0 and nlp.t_arrival is None
    assert nlp.update(1.0, 2.0, 10.0) == P_STAR * 10.0 / 2.0 and nlp.t_arrival == 1.0 + P_STAR * 10.0 / 2.0
    assert qp.update(1.0, -1.0, 10.0) == 0.0 and qp.t_arrival is None  # no reaching time: none
    # mpc-qp measures the remaining time from the stored arrival, (t + tr) - t, which rounds;
    # mpc-nlp and minjerk use the reaching time itself.
    t, tr = 0.3, 0.1  # (0.3 + 0.1) - 0.3 = 0.10000000000000003
    arrival = Engagement(1.0, replan=True, remaining="arrival")
    reach = Engagement(1.0, replan=True, remaining="reach")
    assert arrival.update(t, 1.0, 0.1) == (t + tr) - t != tr
    assert reach.update(t, 1.0, 0.1) == tr


def test_an_infinite_reaching_time_engages_nothing():
    for replan in (False, True):
        eng = Engagement(2.0, replan=replan)  # t_max = inf: 2 * 1e300 / 1e-9 overflows
        assert eng.update(0.0, 1e-9, 1e300) == 0.0 and eng.t_arrival is None


def test_reset_forgets_the_approach():
    eng = _qp_rule()
    eng.update(0.0, 10.0, 184.0)
    eng.reset()
    assert eng.t_arrival is None and eng.time_left(1.0) == 0.0


@pytest.mark.parametrize("arrival", ["fixed", "replan"])
def test_mpc_qps_own_rule_is_this_call(arrival):
    # mpc-qp still codes the rule in its step: Engagement(p, t_arrival_max, reengage_dv,
    # remaining="arrival") must give the same arrival on any sequence of observations.
    cfg = ControllerConfig(horizon=10, limits=PROFILES["none"], arrival=arrival)
    ctrl = MpcQpController(cfg)
    eng = Engagement(cfg.p, 60.0, 0.5, replan=arrival == "replan", remaining="arrival")
    seq = [(20.0, 140.0, 10.0), (20.0, 139.0, 10.0), (10.3, 40.0, 10.0), (12.0, 20.0, 10.0), (10.2, 30.0, 10.0),
           (25.0, 120.0, 10.0), (11.0, 18.0, 10.0), (10.4, 19.0, 10.0)]
    obs0 = Observation(0.0, *seq[0][:1], 0.0, seq[0][1], seq[0][2], 0.0)
    ctrl.reset(obs0)
    for k, (v, gap, v_l) in enumerate(seq):
        t = [0.0, 0.1, 30.0, 30.1, 60.0, 61.0, 200.0, 200.1][k]
        obs = replace(obs0, t=t, v=v, gap=gap, v_l=v_l)
        cmd = ctrl.step(obs)
        t_rem = eng.update(t, v - v_l, gap - target_headway(v_l, v_l, cfg.P, cfg.tau_d, cfg.d, cfg.d_l))
        want = eng.t_arrival if eng.t_arrival is not None else math.nan
        assert cmd.info["t_rem"] == t_rem
        assert cmd.info["t_arrival"] == want or (math.isnan(want) and math.isnan(cmd.info["t_arrival"]))
