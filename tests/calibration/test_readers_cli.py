"""Readers of OpenACC and pair CSVs, their repairs, and the bad-data classes of `mpc-acc fit` (one line, exit 2)."""

from __future__ import annotations

import json
import math

import numpy as np

from mpc_acc.calibration.models import MODELS
from mpc_acc.calibration.readers import follower_pair, load_run, run_names
from mpc_acc.cli import main

PAIR = "time,v_l_kph,v_f,gap_m\n"


def _pair_csv(tmp_path, n=300, name="pair.csv", v_l=None, v_f=None, gap=None, t=None):
    t = np.arange(n) * 0.1 + 1000.0 if t is None else t
    v_l = np.full(n, 72.0) if v_l is None else v_l  # km/h
    v_f = np.full(n, 20.0) if v_f is None else v_f
    gap = np.full(n, 30.0) if gap is None else gap
    p = tmp_path / name
    p.write_text(PAIR + "".join(f"{a},{b},{c},{d}\n" for a, b, c, d in zip(t, v_l, v_f, gap, strict=True)))
    return p


def test_shipped_runs_read_with_their_repairs():
    assert run_names() == ["openacc_vicolungo", "openacc_zalazone_part4", "openacc_casale"]
    run = load_run("openacc_vicolungo")
    assert run.n_vehicles == 5 and run.dt == 0.1 and run.drivers == ("Human",) * 5
    assert run.t[0] == 0.0 and any("time origin 380591.5 s shifted" in r for r in run.repairs)
    rec = follower_pair(load_run("openacc_zalazone_part4"), 11)  # IVS10 has empty cells at the start and inside
    assert any("IVS10: 3 empty cells interpolated" in r for r in rec.repairs)
    assert any("3 rows at the start" in r for r in rec.repairs)
    assert np.all(np.isfinite(rec.gap)) and rec.t[0] == 0.0


def test_pair_csv_units_and_the_consistent_leader(tmp_path):
    n = 400
    t = np.arange(n) * 0.1
    v_f = 20.0 + 0.5 * t  # constant acceleration 0.5 m/s^2: the smoother is exact on a quadratic
    gap = 30.0 + 0.05 * t * t  # the leader accelerates at 0.6 m/s^2
    p = _pair_csv(tmp_path, n, v_l=(20.0 + 0.6 * t) * 3.6, v_f=v_f, gap=gap, t=t)
    rec = follower_pair(load_run(p), 2)
    assert np.allclose(rec.a, 0.5, atol=1e-9)
    assert np.allclose(rec.v_l, 20.0 + 0.6 * t, atol=2e-3)  # trapezoid integral of a linear speed: exact
    assert np.allclose(rec.v_l_raw, rec.v_l, atol=2e-3)  # the km/h column converted
    assert np.allclose(rec.a_l, 0.6, atol=1e-6)


def _fails(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_bad_data_gives_one_line_and_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.csv"
    junk.write_text("a,b,c\n1,2,3\n4,5,6\n")
    _fails(capsys, ["fit", str(junk), "--model", "gm"], "junk.csv", "neither an OpenACC file", "columns found")
    _fails(capsys, ["fit", "openacc_casale", "--follower", "3", "--model", "gm"], "--follower", "[2, 2]")
    flat = _pair_csv(tmp_path, name="flat.csv")  # the same speed, the same gap: no approach
    _fails(capsys, ["fit", str(flat), "--model", "gm", "--episodes"], "flat.csv", "--episodes", "no approach episode")
    nan = _pair_csv(tmp_path, name="nan.csv", v_f=np.full(300, math.nan))
    _fails(capsys, ["fit", str(nan), "--model", "gm"], "nan.csv", "column v_f", "300 of 300 cells empty", "at most 5%")
    t = np.arange(300) * 0.1
    t[150] = t[148]
    back = _pair_csv(tmp_path, name="back.csv", t=t)
    _fails(capsys, ["fit", str(back), "--model", "gm"], "back.csv", "column time", "line 152", "strictly increasing")
    _fails(capsys, ["fit", "openacc_casale", "--model", "gm", "--split", "0.95"], "--split", "[0.1, 0.9]")
    _fails(capsys, ["fit", str(tmp_path / "none.csv")], "none.csv", "not found")


def test_fit_json_layout(capsys):
    assert main(["fit", "openacc_casale", "--model", "gm", "--episodes", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)  # one model: one object
    assert out["model"] == "gm"
    spec = MODELS["gm"]
    for k, lo, hi in zip(spec.names, spec.lo, spec.hi, strict=True):
        assert lo <= out["params"][k] <= hi
    for part in ("calibration", "validation"):
        assert set(out[part]) == {"rmse_gap_m", "rmse_speed_mps", "nrmse", "theil_u"}
        assert all(math.isfinite(v) for v in out[part].values())
    (e, *_) = out["episodes"]
    assert {"t0", "t1", "dv0", "gap0", "params", "rmse_gap_m"} <= set(e)
    assert "NaN" not in json.dumps(out)
