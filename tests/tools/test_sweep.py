"""mpc-acc sweep: the grid, each point equal to its own run, identical on every executor."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from mpc_acc.calibration.executor import make_executor
from mpc_acc.cli import main
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import make_controller
from mpc_acc.tools import sweep as sw

AXES = [("leader.decel", [1.5, 3.0]), ("controller.horizon", [20.0])]
BASE = ("simulation.duration=15",)


def test_axes_and_product():
    assert sw.parse_axis("leader.decel=1:3:5") == ("leader.decel", [1.0, 1.5, 2.0, 2.5, 3.0])
    assert sw.parse_axis("a.b=2:9:1") == ("a.b", [2.0])
    pts = sw.grid_points([("a.x", [1.0, 2.0]), ("b.y", [3.0, 4.0, 5.0])])
    assert len(pts) == 6 and pts[0] == {"a.x": 1.0, "b.y": 3.0} and pts[-1] == {"a.x": 2.0, "b.y": 5.0}


def test_each_point_is_its_own_run_without_a_time_budget():
    out = sw.sweep("leader_brake", AXES, base=BASE)
    assert [p["values"] for p in out["points"]] == [{"leader.decel": 1.5, "controller.horizon": 20.0},
                                                    {"leader.decel": 3.0, "controller.horizon": 20.0}]
    for p in out["points"]:
        sc = load_scenario("leader_brake", [*BASE, f"leader.decel={p['values']['leader.decel']!r}",
                                            "controller.horizon=20"])
        cfg = replace(sc.config, options={**sc.config.options, "step_budget": 0.0})
        m = simulate(sc, make_controller("mpc-qp", cfg)).metrics
        assert p["min_gap"] == m["min_gap"] and p["rms_jerk"] == m["rms_jerk"] and p["collisions"] == 0
    # The harder leader leaves a smaller gap: the grid value reached the run.
    assert out["points"][1]["min_gap"] < out["points"][0]["min_gap"]


def test_serial_processes_and_dask_are_identical():
    serial = sw.sweep("leader_brake", AXES, controller="idm", base=BASE)
    procs = sw.sweep("leader_brake", AXES, controller="idm", base=BASE, workers=2)
    assert procs["executor"] == "processes" and procs["points"] == serial["points"]
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        dask = sw.sweep("leader_brake", AXES, controller="idm", base=BASE, scheduler=client)
    assert dask["executor"] == "dask" and dask["points"] == serial["points"]
    assert make_executor().name == "serial"


@pytest.mark.parametrize(("argv", "field"), [
    (["--grid", "leader.decel=1:3"], "--grid"),
    (["--grid", "leader.decel=1:3:x"], "--grid"),
    (["--grid", "leader.decel=1:inf:2"], "--grid"),
    (["--grid", "leader.decel=1:3:0"], "--grid"),
    (["--grid", "leader.decel=1:3:200", "--grid", "leader.speed=10:20:200"], "--grid"),
    (["--grid", "leader.decel=0:3:2"], "leader.decel"),
    (["--grid", "leader.decel=1:3:2", "--controller", "nope"], "--controller"),
    (["--grid", "leader.decel=1:3:2", "--csv", ""], "--csv"),
])
def test_bad_grids_are_one_line_and_exit_2(capsys, argv, field):
    rc = main(["sweep", "leader_brake", *argv])
    _, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and field in err and "Traceback" not in err, err


def test_cli_json_and_csv(capsys, tmp_path):
    csv = tmp_path / "sweep.csv"
    rc = main(["sweep", "leader_brake", "--grid", "leader.decel=2:3:2", "--set", "simulation.duration=10",
               "--controller", "gm", "--json", "--csv", str(csv)])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["controller"] == "gm" and len(doc["points"]) == 2
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("leader.decel,min_gap") and len(lines) == 3
