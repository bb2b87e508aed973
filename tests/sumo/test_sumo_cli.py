"""``mpc-acc sumo``: the missing extra, bad input, --json, --vehicles, --csv, and the layering."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.resources import files

import pytest
from sumo_helpers import needs_sumo

from mpc_acc.cli import main

HINT = "pip install 'mpc-acc[sumo]'"


def test_without_the_extra_one_line_says_how_to_install_it(monkeypatch, capsys):
    for name in ("libsumo", "traci"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError, as when not installed
    assert main(["sumo", "straight_udds"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and HINT in err
    assert main(["sumo", "ring", "--backend", "traci"]) == 2
    assert HINT in capsys.readouterr().err


@pytest.mark.parametrize(("override", "field"), [
    ("sumo.vehicles=0", "sumo.vehicles"),
    ("sumo.vehicles=60", "sumo.vehicles"),  # 60 vehicles of 5 m do not fit on 230 m
    ("sumo.model=Wiedemann", "sumo.model"),
    ("sumo.vtype.id=x", "sumo.vtype.id"),
    ("sumo.road_length=200", "sumo.road_length"),
])
def test_bad_input_is_one_line_naming_the_field(override, field, capsys):
    if override in ("sumo.vehicles=60", "sumo.road_length=200"):
        pytest.importorskip("sumo", reason="needs netconvert: the sumo extra")
    file = "ring" if "vehicles" in override else "straight_udds"
    assert main(["sumo", file, "--set", override]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and "allowed" in err


def test_a_file_without_a_sumo_section_is_refused(tmp_path, capsys):
    path = tmp_path / "plain.toml"
    path.write_text('[leader]\ngap = 8.0\n', encoding="utf-8")
    assert main(["sumo", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "sumo" in err and err.count("\n") == 1


def test_importing_the_layer_and_the_cli_loads_no_sumo():
    code = ("import sys, mpc_acc.cli, mpc_acc.sumo, mpc_acc.sumo.bridge, mpc_acc.sumo.command\n"
            "mpc_acc.cli.build_parser()\n"
            "print(sorted({'libsumo', 'traci', 'sumo', 'sumolib'} & set(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@needs_sumo
def test_json_lists_vehicles_and_totals_and_vehicles_picks_them(tmp_path, capsys):
    csv_path = tmp_path / "ring.csv"
    argv = ["sumo", "ring", "--set", "simulation.duration=5", "--set", "sumo.control_every=0",
            "--vehicles", "v3", "v7", "--controller", "idm", "--json", "--csv", str(csv_path)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    ctrl = {v["id"]: v["controller"] for v in out["vehicles"]}
    assert len(ctrl) == 22 and ctrl["v3"] == ctrl["v7"] == "idm" and ctrl["v0"] == "sumo:Krauss"
    assert out["totals"]["library_vehicles"] == 2 and out["totals"]["collisions"] == 0
    rows = csv_path.read_text(encoding="utf-8").splitlines()
    assert rows[0].startswith("t_s,id,controller") and len(rows) == 1 + 22 * 50


@needs_sumo
def test_sumo_refusing_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.net.xml").write_text("<net>", encoding="utf-8")
    (tmp_path / "r.rou.xml").write_text("<routes/>", encoding="utf-8")
    base = (files("mpc_acc.sumo") / "scenarios" / "straight_udds.toml").read_text(encoding="utf-8")
    path = tmp_path / "files.toml"
    path.write_text(base.split("[sumo]")[0] + '[sumo]\nroad = "files"\nnet = "bad.net.xml"\nroutes = "r.rou.xml"\n',
                    encoding="utf-8")
    assert main(["sumo", str(path)]) == 2
    err = capsys.readouterr().err
    assert "SUMO refused" in err and err.count("\n") == 1
