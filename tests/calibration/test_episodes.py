"""Episode detection and the closed-form episode fit: synthetic approaches made by the closed form are recovered."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import record

from mpc_acc.approach.closed_form import P_STAR, approach_coefficients, evaluate
from mpc_acc.calibration.episode_fit import fit_episodes, split_headway
from mpc_acc.calibration.episodes import EpisodeOptions, find_episodes
from mpc_acc.errors import ProblemError


def approach(p: float, P: float, tau_d: float, v_f0: float = 20.0, v_l0: float = 10.0, gap0: float = 150.0,
             a_l0: float = 0.0, lead_in: float = 5.0, tail: float = 10.0):
    """Constant speed until lead_in, then the paper's quintic (Eq. 14, d = d_l), then the leader's speed."""
    dt = 0.1
    L = gap0 + v_l0 * lead_in - v_f0 * lead_in - P - tau_d * v_l0  # L at the start of the quintic
    tf = p * L / (v_f0 - v_l0)
    n = round((lead_in + tf + tail) / dt) + 1
    t = np.arange(n) * dt
    tau = np.clip(t - lead_in, 0.0, None)
    v_l = np.where(t < lead_in, v_l0, v_l0 + a_l0 * tau)
    a_l = np.where(t < lead_in, 0.0, a_l0)
    x_l = gap0 + v_l0 * t + 0.5 * a_l0 * tau**2
    c = approach_coefficients(v_f0, 0.0, gap0 + (v_l0 - v_f0) * lead_in, v_l0, a_l0, P, tau_d, tf)
    xq, vq, aq, _ = evaluate(c, np.minimum(tau, tf))
    vT = float(evaluate(c, tf)[1])
    x = np.where(t < lead_in, v_f0 * t, v_f0 * lead_in + xq + vT * (tau - np.minimum(tau, tf)))
    v = np.where(t < lead_in, v_f0, np.where(tau <= tf, vq, vT))
    a = np.where(t < lead_in, 0.0, np.where(tau <= tf, aq, 0.0))
    return record(t, v_l, a_l, x_l, v, a, x), tf


def test_one_episode_from_the_peak_to_zero_relative_speed():
    rec, tf = approach(P_STAR, 6.0, 1.0)
    (ep,) = find_episodes(rec)
    assert ep.t0 == pytest.approx(5.0, abs=0.11)  # the peak closing speed: where the quintic starts
    assert ep.dv0 == pytest.approx(10.0)
    assert rec.t[ep.i1] <= 5.0 + tf + 0.1


@pytest.mark.parametrize("p", [1.8, P_STAR, 3.0])
def test_closed_form_episode_is_recovered(p):
    # Behind a constant-speed leader p and the headway P + tau_d v_l are what an episode determines.
    rec, tf = approach(p, 6.0, 1.0)
    fits, splits = fit_episodes([(rec, e) for e in find_episodes(rec)])
    (f,) = fits
    assert f.tf == pytest.approx(tf, rel=1e-3)
    assert f.headway_m == pytest.approx(16.0, abs=0.02)
    assert f.params["p"] == pytest.approx(p, rel=2e-3)
    assert f.rmse_gap_m < 0.01 and f.rmse_speed_mps < 0.01
    assert splits[rec.name].method == "paper tau_d"  # one episode: P and tau_d cannot be split


def test_headway_split_across_episodes_recovers_P_and_tau_d():
    recs = [approach(P_STAR, 6.0, 0.8, v_f0=vl + 8.0, v_l0=vl, gap0=90.0)[0] for vl in (8.0, 14.0, 20.0, 26.0)]
    items = [(r, e) for r in recs for e in find_episodes(r)]
    items = [(r.__class__(**{**r.__dict__, "name": "one:2"}), e) for r, e in items]  # one driver
    fits, splits = fit_episodes(items)
    sp = splits["one:2"]
    assert sp.method == "regression"
    assert sp.P == pytest.approx(6.0, abs=0.05) and sp.tau_d == pytest.approx(0.8, abs=0.005)
    assert all(f.params["p"] == pytest.approx(P_STAR, rel=2e-3) for f in fits)
    assert split_headway(np.array([10.0]), np.array([20.0])).tau_d == 0.249  # too few: the paper's


def test_rate_does_not_depend_on_batching():
    rec, _ = approach(2.0, 4.0, 0.5)
    one = fit_episodes([(rec, e) for e in find_episodes(rec)])[0][0]
    many = fit_episodes([(rec, e) for e in find_episodes(rec)] * 300)[0]
    assert all(m.tf == one.tf and m.headway_m == one.headway_m for m in many)


def test_thresholds_are_checked():
    with pytest.raises(ProblemError, match="dv_end"):
        EpisodeOptions(dv_peak=0.2, dv_end=0.3)
