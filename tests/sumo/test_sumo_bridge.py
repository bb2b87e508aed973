"""The bridge against the library's own offline simulation, SUMO's collisions and emergency braking.

The oracle is :func:`mpc_acc.closedloop.simulation.simulate` of the same scenario: the
follower's motion is the library's plant in both, so the SUMO run must give the same
gaps (to SUMO's double rounding over a 12 km trip: 1e-6 m asked, ~6e-12 m measured) and
the same metrics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from sumo_helpers import needs_sumo

from mpc_acc.closedloop.simulation import simulate
from mpc_acc.sumo.bridge import run_sumo
from mpc_acc.sumo.scenario import load_sumo_scenario

pytestmark = needs_sumo


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def test_lone_mpc_qp_follower_behind_udds_reproduces_the_offline_simulation():
    # the whole 1369 s cycle; without mpc-qp's time budget, under which a solve path depends on the
    # machine's load (two offline runs on a busy machine differ too: the regression harness does the same)
    sc = load_sumo_scenario("straight_udds", ["controller.options.step_budget=0"])
    off = simulate(sc.base, step_budget_s=None)
    res = run_sumo(sc)
    f = res.vehicle("f1")
    assert f.controller == "mpc-qp" and f.t.size == off.t.size == 13690
    assert np.max(np.abs(f.gap - off.gap)) <= 1e-6
    assert np.max(np.abs(f.x - off.x)) <= 1e-6
    ours, theirs = _flat(f.metrics), _flat(off.metrics)
    assert ours.keys() == theirs.keys()
    for key, val in theirs.items():
        if val is None or isinstance(val, int):
            assert ours[key] == val, key
        else:
            assert ours[key] == pytest.approx(val, abs=1e-6), key
    assert res.totals["collisions"] == 0 and res.totals["library_collisions"] == 0


def test_gap_is_bumper_to_bumper_at_departure():
    # getLeader's distance leaves out the follower's minGap: without adding it back the gap is 2.5 m short
    sc = load_sumo_scenario("straight_udds", ["simulation.duration=0.5", "sumo.vehicles=3"])
    res = run_sumo(sc)
    for vid in ("f1", "f2", "f3"):
        assert res.vehicle(vid).gap[0] == pytest.approx(8.0, abs=1e-9)
    assert res.vehicle("leader").gap[0] == math.inf
    assert res.vehicle("leader").summary()["min_gap"] is None

    ring = load_sumo_scenario("ring", ["simulation.duration=0.5", "sumo.control_every=0"])
    gaps = [r.gap[0] for r in run_sumo(ring).vehicles]
    assert len(gaps) == 22
    assert np.allclose(gaps, 230.0 / 22 - 5.0, atol=1e-9)


def test_traci_gives_the_libsumo_run():
    sc = load_sumo_scenario("straight_udds", ["simulation.duration=20"])
    a = run_sumo(sc).vehicle("f1")
    b = run_sumo(sc, backend="traci").vehicle("f1")
    assert np.max(np.abs(a.gap - b.gap)) <= 1e-9


BRAKING = ["leader.profile=braking", "leader.speed=20.0", "leader.decel=9.0", "leader.start=1.0",
           "leader.gap=4.0", "follower.speed=20.0", "simulation.duration=8", "sumo.road_length=1000"]
"""The leader stops from 20 m/s at 9 m/s^2 with the follower 4 m behind at 20 m/s."""


def test_a_collision_counts_once_per_contact():
    res = run_sumo(load_sumo_scenario("straight_udds", BRAKING), controller="gm")  # unshielded driver model
    f = res.vehicle("f1")
    assert np.min(f.gap) < 0.0  # the contact lasts several steps
    assert f.collisions == 1 and res.totals["collisions"] == 1 and res.totals["library_collisions"] == 1
    assert f.summary()["collisions"] == 1


def test_sumo_emergency_braking_is_counted_per_step():
    res = run_sumo(load_sumo_scenario("straight_udds", [*BRAKING, "sumo.control_every=0"]))
    k = res.vehicle("f1")
    assert k.controller == "sumo:Krauss" and res.totals["library_vehicles"] == 0
    hard = int(np.sum(-k.a > 4.5 + 1e-9))  # beyond the vType's decel
    assert hard > 0 and k.emergency_brakes == hard == res.totals["emergency_brakes"]


def test_ring_with_library_vehicles_has_no_library_collision():
    res = run_sumo(load_sumo_scenario("ring", ["simulation.duration=60", "sumo.warmup=0"]))  # 1 in 5 mpc-qp
    lib = [v for v in res.vehicles if v.library]
    assert [v.id for v in lib] == ["v0", "v5", "v10", "v15", "v20"]
    assert all(v.controller == "mpc-qp" for v in lib)
    assert res.totals["library_collisions"] == 0 and res.totals["collisions"] == 0
    assert min(v.metrics["min_gap"] for v in lib) > 0.0
    assert res.totals["throughput"] > 0.0 and res.totals["vehicles"] == 22
    out = res.to_dict()
    assert {"id", "controller", "collisions", "min_gap", "rms_jerk", "max_abs_jerk",
            "limit_violations"} <= out["vehicles"][0].keys()
    assert {"collisions", "emergency_brakes", "mean_speed", "speed_variance", "throughput"} <= out["totals"].keys()


def test_a_string_behind_a_real_openacc_leader():
    # straight_zalazone: the real leader of ZalaZONE dynamic_part4 and 9 library followers. The
    # first follower is the offline run of the same scenario; nobody collides or leaves a limit.
    sc = load_sumo_scenario("straight_zalazone", ["controller.options.step_budget=0", "simulation.duration=60"])
    off = simulate(sc.base, step_budget_s=None)
    res = run_sumo(sc)
    assert np.max(np.abs(res.vehicle("f1").gap - off.gap)) <= 1e-6
    lib = [v for v in res.vehicles if v.controller == "mpc-qp"]
    assert len(lib) == 9 and all(v.metrics["limit_violations"]["total"] == 0 for v in lib)
    assert res.totals["collisions"] == 0
