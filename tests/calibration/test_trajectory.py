"""Whole-trajectory calibration: a follower made by a model of known parameters is recovered; executors agree."""

from __future__ import annotations

import json
import math

import pytest
from synthetic import model_record

from mpc_acc.calibration.executor import ProcessExecutor, make_executor
from mpc_acc.calibration.models import MODELS
from mpc_acc.calibration.trajectory import CalibrationOptions, calibrate, validate
from mpc_acc.errors import ProblemError
from mpc_acc.io import dumps_json

TRUE_IDM = [25.0, 1.4, 1.2, 2.0, 3.0]
SMALL = CalibrationOptions(starts=2, popsize=6, maxiter=25, local_maxfev=150)


def test_idm_follower_is_recovered_from_its_spacing():
    rec = model_record("idm", TRUE_IDM, duration=80.0)
    (fit,) = calibrate(rec, ["idm"], SMALL)
    assert fit.calibration["rmse_gap_m"] < 0.3 and fit.validation["rmse_gap_m"] < 0.5
    # (IDM's parameters are not all identifiable from one trajectory: the spacing is the oracle, as in the field)
    spec = MODELS["idm"]
    assert all(lo <= fit.params[k] <= hi for k, lo, hi in zip(spec.names, spec.lo, spec.hi, strict=True))
    assert validate("idm", dict(zip(spec.names, TRUE_IDM, strict=True)), rec)["rmse_gap_m"] == 0.0


def _json(fits):
    return [json.loads(dumps_json(f.to_dict())) for f in fits]


def test_serial_and_processes_are_identical():
    rec = model_record("gm", [0.9, 1.1, 1.0, 0.3], duration=30.0)
    opt = CalibrationOptions(starts=2, popsize=4, maxiter=3, local_maxfev=10)
    serial = _json(calibrate(rec, ["gm", "helly"], opt))
    procs = _json(calibrate(rec, ["gm", "helly"], opt, ProcessExecutor(2)))
    assert serial == procs
    assert all(math.isfinite(v) for d in serial for v in d["params"].values())


def test_serial_and_dask_are_identical():
    distributed = pytest.importorskip("distributed")
    rec = model_record("gm", [0.9, 1.1, 1.0, 0.3], duration=30.0)
    opt = CalibrationOptions(starts=2, popsize=4, maxiter=3, local_maxfev=10)
    serial = _json(calibrate(rec, ["gm", "idm"], opt))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        ex = make_executor(scheduler=client)
        dask = _json(calibrate(rec, ["gm", "idm"], opt, ex))
    assert serial == dask


def test_options_are_checked():
    with pytest.raises(ProblemError, match="--split"):
        CalibrationOptions(split=0.95)
    with pytest.raises(ProblemError, match="--workers"):
        make_executor(workers=0)
