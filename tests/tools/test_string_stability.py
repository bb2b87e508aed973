"""The frequency sweep: measured gain against the analytic transfer function of linear laws."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mpc_acc.cli import main
from mpc_acc.closedloop.scenario import SCENARIO_SCHEMA, scenario_from_dict
from mpc_acc.schema import apply_overrides
from mpc_acc.tools.string_stability import LinearLaw, default_scenario_data, fit_amplitude, linear_gain, sweep


def _scenario(controller, overrides=()):
    return scenario_from_dict(apply_overrides(default_scenario_data(controller), list(overrides), SCENARIO_SCHEMA))


def test_fit_amplitude_ignores_offset_drift_and_other_frequencies():
    t = np.arange(0.0, 60.0, 0.1)
    w = 2 * math.pi / 6.0
    y = 20 + 0.01 * t + 0.3 * np.sin(w * t + 0.4) + 0.05 * np.sin(3 * w * t)
    amp, phase, _ = fit_amplitude(t, y, w)
    # a harmonic of 17 % leaks into the drift term, and from there 3e-4 into the amplitude
    assert amp == pytest.approx(0.3, rel=1e-3) and phase == pytest.approx(0.4, abs=1e-3)
    amp, phase, _ = fit_amplitude(t, y - 0.05 * np.sin(3 * w * t), w)
    assert amp == pytest.approx(0.3, rel=1e-9) and phase == pytest.approx(0.4, abs=1e-9)


def test_first_order_law_gain_matches_its_transfer_function():
    """a = k (v_l - v) (GM with l = m = 0 and no delay): |Gamma| = k dt / |z - 1 + k dt| as sampled, exactly."""
    k = 0.6
    sc = _scenario("gm", ["gm.l=0", "gm.m=0", "gm.tau_d=0", f"gm.c={k}"])
    periods = [2.0, 10.0, 40.0]
    out = sweep(sc, "gm", periods, size=2)
    z = np.exp(2j * np.pi * 0.1 / np.array(periods))
    exact = np.abs(k * 0.1 / (z - 1 + k * 0.1))
    assert np.allclose(out["gain"], exact, rtol=1e-6, atol=0)
    assert np.allclose(out["analytic_gain"], exact, rtol=1e-12)
    # and it is the first-order low pass k / sqrt(w^2 + k^2) in the limit dt -> 0
    w = 2 * np.pi / np.array(periods)
    assert np.allclose(out["analytic_gain_continuous"], k / np.sqrt(w**2 + k**2), rtol=1e-12)
    assert out["string_stable"] and out["max_gain"] < 1.0


def test_helly_with_delay_matches_its_transfer_function():
    """Helly is linear (gamma = 0), with a 1 s reaction delay: a string-unstable law, caught by both."""
    out = sweep(_scenario("helly"), "helly", [8.0, 30.0], size=2)
    assert np.allclose(out["gain"], out["analytic_gain"], rtol=1e-5)
    assert max(out["gain"]) > 1.05 and not out["string_stable"]


def test_linear_gain_with_lag_tends_to_continuous():
    law = LinearLaw(k_s=0.1, k_dv=0.5, k_v=0.1, tau=0.3)
    periods = np.geomspace(2, 80, 7)
    fine = linear_gain(law, periods, dt=1e-4, lag=0.3)
    assert np.allclose(fine, linear_gain(law, periods, lag=0.3), rtol=1e-3)


def test_string_stability_json(capsys):
    rc = main(["string-stability", "--controller", "gm", "--periods", "5", "20", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"periods_s", "gain", "max_gain", "period_of_max_s", "string_stable"}
    assert out["periods_s"] == [5.0, 20.0] and len(out["gain"]) == 2


@pytest.mark.parametrize(("args", "message"), [
    (["--periods", "0.1"], "--periods 0.1 out of range"),
    (["--amplitude", "9"], "--amplitude 9.0 out of range"),
    (["--controller", "nope"], "--controller 'nope' unknown"),
])
def test_bad_sweep_input_exits_2(capsys, args, message):
    assert main(["string-stability", *args]) == 2
    assert message in capsys.readouterr().err
