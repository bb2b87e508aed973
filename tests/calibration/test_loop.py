"""The lean calibration loop is simulate() step for step, bit for bit, for every calibrated model."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import model_record, record, sine_leader

from mpc_acc.calibration.leader import RecordedLeader
from mpc_acc.calibration.loop import initial_state, run_model
from mpc_acc.calibration.models import MODELS
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.limits import PROFILES

THETA = {
    "minjerk": [2.367, 6.0, 0.8, 4.0],
    "gm": [0.9, 1.1, 1.0, 0.25],  # tau_d not a multiple of dt: the interpolating delay
    "helly": [0.5, 0.125, 6.0, 1.0, 0.3],
    "idm": [30.0, 1.5, 1.0, 1.5, 2.0],
}


def _simulate(rec, model, theta, i0=0):
    v0, a0, gap0 = initial_state(rec, i0)
    spec = MODELS[model]
    sc = Scenario(name="t", v0=v0, a0=a0, gap0=gap0, leader=RecordedLeader(rec, i0), duration=(rec.n - 1 - i0) * rec.dt,
                  dt=rec.dt, limits=PROFILES["none"], controller=model, config=spec.config(theta, rec.dt))
    return simulate(sc)


def _stop_and_go():
    """A leader that brakes to a standstill and moves off: the plant's stop inside a step is exercised."""
    t = np.arange(601) * 0.1
    v_l = np.clip(15.0 - 1.5 * t, 0.0, None) + np.clip(0.8 * (t - 30.0), 0.0, 12.0)
    a_l = np.gradient(v_l, 0.1)
    x_l = 25.0 + np.concatenate([[0.0], np.cumsum(0.5 * (v_l[1:] + v_l[:-1]) * 0.1)])
    z = np.zeros_like(t)
    return record(t, v_l, a_l, x_l, np.full_like(t, 15.0), z, z)


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("case", ["sine", "stop"])
def test_lean_loop_is_simulate_bit_for_bit(model, case):
    rec = model_record("idm", THETA["idm"], duration=40.0) if case == "sine" else _stop_and_go()
    i0 = 5 if case == "sine" else 0
    run = run_model(MODELS[model], THETA[model], rec, i0)
    res = _simulate(rec, model, THETA[model], i0)
    m = res.t.size  # simulate() records the state before each of its steps: one sample less
    assert m == run.t.size - 1
    for key in ("x", "v", "a", "gap"):
        assert np.array_equal(getattr(res, key), getattr(run, key)[:m]), key
    if case == "stop":
        assert run.v.min() == 0.0 or model == "gm"  # the followers come to rest (GM's speed law never reaches 0)


def test_a_collision_ends_the_run_with_the_gap_at_zero():
    t, v_l, a_l, x_l = sine_leader(duration=20.0, gap0=5.0)
    z = np.zeros_like(t)
    rec = record(t, v_l, a_l, x_l, np.full_like(t, 30.0), z, z)
    run = run_model(MODELS["gm"], [0.01, 0.0, 0.0, 2.0], rec)  # barely reacts, 10 m/s faster, 5 m behind
    assert run.collision
    k = int(np.argmax(run.gap <= 0.0))
    assert np.all(run.gap[k + 1:] == 0.0) and np.all(np.isfinite(run.gap))
