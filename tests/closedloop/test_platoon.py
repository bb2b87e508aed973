"""Platoons: the loop against simulate(), the physics of the string, the [platoon] input rules."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from mpc_acc.cli import main
from mpc_acc.closedloop.platoon import Platoon, load_platoon, simulate_platoon
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.closedloop.string_ratios import string_ratios

ARRAYS = ("t", "x", "v", "a", "gap", "x_l", "v_l", "a_l", "jerk_cmd", "accel_cmd")


@pytest.mark.parametrize(("scenario", "controller"), [("leader_brake", "mpc-qp"), ("stop_and_go", "idm"),
                                                      ("cut_in", "minjerk")])
def test_platoon_of_one_is_simulate(scenario, controller):
    # no step budget: the interior point's iteration cap would follow the wall clock and the two runs could differ
    sc = load_scenario(scenario, ["simulation.duration=30", "controller.options.step_budget=0"])
    single = simulate(sc, controller)
    res = simulate_platoon(Platoon(scenario=sc, controllers=(controller,)))
    (veh,) = res.vehicles
    for name in ARRAYS:
        assert np.array_equal(getattr(veh, name), getattr(single, name), equal_nan=True), name
    assert veh.modes == single.modes
    assert {k: v for k, v in veh.metrics.items()} == single.metrics


def test_synchronous_string_is_consistent():
    """Each follower sees exactly the vehicle ahead of it at the same instant; the gaps add up."""
    pl = load_platoon("stop_and_go", ["platoon.size=3", "platoon.controller=idm", "simulation.duration=40"])
    res = simulate_platoon(pl)
    for ahead, behind in zip(res.vehicles, res.vehicles[1:], strict=False):
        assert np.array_equal(behind.v_l, ahead.v)
        assert np.array_equal(behind.a_l, ahead.a)
        # the vehicle ahead's displacement is what the follower's sensor saw it move
        assert np.allclose(behind.x_l - behind.x_l[0], ahead.x - ahead.x[0], atol=1e-9)
    pos = res.positions()
    for i, veh in enumerate(res.vehicles, start=1):
        assert np.allclose(pos[i - 1] - pos[i], veh.gap, atol=1e-9)
    # equilibrium start: the followers behind the first start at its speed, the gap their law settles at
    assert all(v.v[0] == res.vehicles[0].v[0] for v in res.vehicles)
    assert res.vehicles[1].gap[0] == pytest.approx(res.vehicles[2].gap[0])


def test_sequential_sees_one_step_ahead_and_is_judged_on_true_gaps():
    over = ["platoon.size=2", "platoon.controller=idm", "simulation.duration=60"]
    syn = simulate_platoon(load_platoon("sine_leader", over))
    seq = simulate_platoon(load_platoon("sine_leader", [*over, "platoon.update=sequential"]))
    pos = seq.positions()
    for i, veh in enumerate(seq.vehicles, start=1):
        assert np.allclose(pos[i - 1] - pos[i], veh.gap, atol=1e-9)
        assert veh.t.size == syn.vehicles[i - 1].t.size
    # seeing the vehicle ahead v dt further on, IDM settles about v dt (15 m/s x 0.1 s) closer
    d = syn.vehicles[1].gap[-1] - seq.vehicles[1].gap[-1]
    assert 1.0 < d < 2.0


def test_collision_ends_the_runs_behind():
    # GM with a tiny sensitivity cannot brake in time behind a stopping leader
    pl = load_platoon("leader_brake", ["platoon.size=3", "platoon.controller=gm", "gm.c=0.01", "gm.l=0",
                                       "simulation.duration=40"])
    res = simulate_platoon(pl)
    first = res.vehicles[0]
    assert first.collision
    assert all(v.t.size <= first.t.size for v in res.vehicles[1:])
    assert res.to_dict()["collisions"] >= 1


def test_string_ratios_by_hand():
    t = np.arange(100) * 0.1
    v0 = 20 + np.sin(t)
    v1 = 20 + 0.5 * np.sin(t - 0.3)
    a0, a1 = np.cos(t), 0.5 * np.cos(t - 0.3)
    e1 = 0.1 * np.sin(t)
    out = string_ratios([v0, v1, v1], [a0, a1, 2 * a1], [None, e1, 3 * e1])
    p0, p1 = out["pairs"]
    assert p0["spacing_l2"] is None and p0["accel_linf"] == pytest.approx(0.5, rel=1e-2)
    assert p1["speed_l2"] == pytest.approx(1.0) and p1["accel_l2"] == pytest.approx(2.0)
    assert p1["spacing_linf"] == pytest.approx(3.0)
    assert out["max"]["accel_l2"] == pytest.approx(2.0)


def test_platoon_json_layout(capsys, tmp_path):
    png, csv = tmp_path / "p.png", tmp_path / "p.csv"
    rc = main(["platoon", "stop_and_go", "--size", "2", "--controller", "idm", "--set", "simulation.duration=20",
               "--json", "--plot", str(png), "--csv", str(csv)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [v["index"] for v in out["vehicles"]] == [1, 2]
    assert set(out["vehicles"][0]) >= {"index", "controller", "collisions", "min_gap", "min_time_gap",
                                       "max_abs_accel", "max_abs_jerk", "rms_jerk", "limit_violations"}
    assert len(out["string"]["pairs"]) == 2 and "speed_l2" in out["string"]["max"]
    assert png.stat().st_size > 0
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t_s", "x0_m", "v0_mps", "a0_mps2"] and "gap2_m" in header


@pytest.mark.parametrize(("section", "message"), [
    ("size = 0", "platoon.size = 0 is out of range (allowed: an integer in [1, 100])"),
    ("size = 2.5", "platoon.size = 2.5: expected an integer"),
    ('size = 3\ncontroller = ["idm", "gm"]', "2 names for platoon.size = 3"),
    ('controller = "nope"', "platoon.controller = 'nope': unknown controller"),
    ('controller = 3', "platoon.controller = 3: expected a name or a list of names"),
    ('update = "jacobi"', "platoon.update = 'jacobi': unknown value"),
    ("gap = 3", "unknown field platoon.gap"),
])
def test_bad_platoon_section_exits_2(tmp_path, capsys, section, message):
    base = load_scenario("stop_and_go").source
    assert base is not None
    text = open(base, encoding="utf-8").read() + f"\n[platoon]\n{section}\n"
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    rc = main(["platoon", str(f)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and str(f) in err and message in err, err


def test_bad_size_flag_exits_2(capsys):
    assert main(["platoon", "stop_and_go", "--size", "101"]) == 2
    assert "platoon.size = 101 is out of range" in capsys.readouterr().err


def test_shipped_real_leader_platoon_loads():
    pl = load_platoon("zalazone_part4")
    assert pl.size == 10 and pl.scenario.leader.state(0.0)[1] == pytest.approx(8.173, abs=1e-3)
    short = replace(pl, scenario=replace(pl.scenario, duration=5.0), controllers=("idm", "gm"))
    assert not any(v.collision for v in simulate_platoon(short).vehicles)
