"""The closed form against the paper's statements and independent computations."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from mpc_acc.approach.closed_form import (
    P_MONOTONE,
    P_STAR,
    approach_coefficients,
    evaluate,
    extrema,
    is_monotone,
    jerk_cost,
    peak_decel_factor,
    peak_decel_time,
    quintic_coefficients,
    solve_closed_form,
)
from mpc_acc.approach.problem import Approach


def paper_eq14(L, dv, da, al0, tau, tf):
    """The paper's Eq. 14, typed in as printed."""
    c0 = 6 * L / tf**5 - (3 * dv + 6 * al0 * tau) / tf**4 - da / (2 * tf**3)
    c1 = -15 * L / tf**4 + (8 * dv + 15 * al0 * tau) / tf**3 + 3 * da / (2 * tf**2)
    c2 = 10 * L / tf**3 - (6 * dv + 10 * al0 * tau) / tf**2 - 3 * da / (2 * tf)
    return c0, c1, c2


def test_coefficients_reduce_to_paper_eq14():
    rng = np.random.default_rng(1)
    for _ in range(50):
        vf, vl = rng.uniform(5, 35, 2)
        af, al = rng.uniform(-1, 1, 2)
        s0, P, tau, tf = rng.uniform(50, 300), rng.uniform(2, 8), rng.uniform(0.3, 2), rng.uniform(5, 60)
        c = approach_coefficients(vf, af, s0, vl, al, P, tau, tf)
        L = s0 - P - tau * vl
        ref = paper_eq14(L, vf - vl, af - al, al, tau, tf)
        np.testing.assert_allclose(c[:3], ref, rtol=1e-9, atol=1e-14)
        assert c[3] == pytest.approx(af / 2) and c[4] == pytest.approx(vf) and c[5] == 0.0


def test_boundary_conditions_hold_for_random_states():
    rng = np.random.default_rng(2)
    n = 200
    v0, a0, xT, vT, aT = rng.uniform(0, 30, n), rng.uniform(-2, 2, n), rng.uniform(50, 500, n), \
        rng.uniform(0, 30, n), rng.uniform(-2, 2, n)
    tf = rng.uniform(2, 60, n)
    c = quintic_coefficients(v0, a0, xT, vT, aT, tf)
    x, v, a, _ = evaluate(c, np.zeros(n))
    np.testing.assert_allclose([x, v, a], [np.zeros(n), v0, a0], atol=1e-12)
    x, v, a, _ = evaluate(c, tf)
    np.testing.assert_allclose(x, xT, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(v, vT, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(a, aT, rtol=1e-9, atol=1e-9)


def test_derivatives_are_consistent():
    c = quintic_coefficients(20.0, 0.3, 300.0, 12.0, -0.2, 30.0)
    t = np.linspace(0.5, 29.5, 50)
    eps = 1e-5
    xp, vp, ap, _ = evaluate(c, t + eps)
    xm, vm, am, _ = evaluate(c, t - eps)
    _, v, a, j = evaluate(c, t)
    np.testing.assert_allclose((xp - xm) / (2 * eps), v, rtol=1e-7)
    np.testing.assert_allclose((vp - vm) / (2 * eps), a, atol=1e-7)
    np.testing.assert_allclose((ap - am) / (2 * eps), j, atol=1e-7)


def test_jerk_cost_matches_quadrature():
    c = quintic_coefficients(25.0, -0.4, 250.0, 11.0, 0.1, 27.0)
    ref, _ = quad(lambda t: evaluate(c, t)[3] ** 2, 0.0, 27.0, epsabs=1e-14, epsrel=1e-12)
    assert float(jerk_cost(c, 27.0)) == pytest.approx(ref, rel=1e-10)


def test_quintic_is_optimal_against_perturbations():
    """Any admissible perturbation (zero state at both ends) increases J."""
    tf = 20.0
    c = quintic_coefficients(20.0, 0.0, 300.0, 10.0, 0.0, tf)
    t = np.linspace(0, tf, 4001)
    base = jerk_cost(c, tf)
    rng = np.random.default_rng(3)
    for _ in range(10):
        # Perturbation in position with zero value, slope and curvature at both ends.
        k = rng.integers(1, 4)
        amp = rng.normal() * 0.5
        s = t / tf
        dx = amp * (s * (1 - s)) ** 3 * np.sin(k * math.pi * s)
        j_extra = np.gradient(np.gradient(np.gradient(dx, t), t), t)
        _, _, _, j = evaluate(c, t)
        pert = np.trapezoid((j + j_extra) ** 2, t)
        assert pert > base


def test_paper_case_target(paper):
    """Figs. 1-3: final headway 16 m, zero relative speed and acceleration at tf."""
    cf = solve_closed_form(paper)
    s = cf.summary()
    assert paper.P + paper.tau_d * paper.v_l0 == 16.0
    assert s["final_gap"] == pytest.approx(16.0, abs=1e-9)
    assert s["final_rel_speed"] == pytest.approx(0.0, abs=1e-10)
    assert s["final_rel_accel"] == pytest.approx(0.0, abs=1e-10)
    assert cf.tf == pytest.approx(2.367 * 184 / 10)


@pytest.mark.parametrize("p", [1.5, 1.6, 1.667, 2.0, 2.367, 2.5, 2.6, 3.0, 4.0])
def test_monotone_speed_exactly_in_eq17_range(paper, p):
    cf = solve_closed_form(replace(paper, p=p), samples=20001)
    monotone = bool(np.all(np.diff(cf.trajectory.v) <= 1e-12))
    assert monotone == bool(is_monotone(p))


def test_eq17_endpoints_are_sharp(paper):
    lo, hi = P_MONOTONE
    for p, expect in ((lo, True), (lo - 1e-3, False), (hi, True), (hi + 1e-3, False)):
        cf = solve_closed_form(replace(paper, p=p))
        ex = cf.summary()
        assert (ex["max_accel"] <= 1e-12) == expect, p


def test_paper_curve_shapes(paper):
    """p = 1.5 accelerates first, p = 3.0 accelerates just before the target."""
    cf = solve_closed_form(replace(paper, p=1.5), samples=20001)
    tr = cf.trajectory
    i = int(np.argmax(tr.a))
    assert tr.a[i] > 0 and tr.t[i] < 0.5 * cf.tf
    cf = solve_closed_form(replace(paper, p=3.0), samples=20001)
    tr = cf.trajectory
    i = int(np.argmax(tr.a))
    assert tr.a[i] > 0 and tr.t[i] > 0.75 * cf.tf


def test_peak_decel_time_eq18_matches_numerical_minimum(paper):
    for p in np.linspace(P_MONOTONE[0], P_MONOTONE[1], 17):
        cf = solve_closed_form(replace(paper, p=float(p)))
        res = minimize_scalar(lambda t, c=cf.coeffs: float(evaluate(c, t)[2]), bounds=(0, cf.tf),
                              method="bounded", options={"xatol": 1e-10})
        assert float(peak_decel_time(p, cf.tf)) == pytest.approx(res.x, abs=1e-5)


def test_peak_decel_time_is_regular_at_p_2():
    """The paper's Eq. 18 is 0/0 at p = 2; the limit is tf / 2."""
    assert float(peak_decel_time(2.0, 10.0)) == pytest.approx(5.0, abs=1e-12)
    near = peak_decel_time(np.array([2.0 - 1e-7, 2.0 + 1e-7]), 10.0)
    np.testing.assert_allclose(near, 5.0, atol=1e-5)


def test_p_star_minimises_peak_deceleration_over_monotone_range(paper):
    assert pytest.approx(2.367, abs=5e-4) == P_STAR
    res = minimize_scalar(lambda p: float(peak_decel_factor(p)), bounds=P_MONOTONE, method="bounded",
                          options={"xatol": 1e-10})
    assert res.x == pytest.approx(P_STAR, abs=1e-6)
    # Cross-check the factor on the paper's case by sampling the trajectory.
    peaks = {}
    for p in (P_MONOTONE[0], 2.0, P_STAR, P_MONOTONE[1]):
        cf = solve_closed_form(replace(paper, p=p), samples=40001)
        peaks[p] = -cf.trajectory.a.min()
        assert peaks[p] == pytest.approx(float(peak_decel_factor(p)) * 10.0**2 / 184.0, rel=1e-6)
    assert min(peaks, key=lambda q: peaks[q]) == P_STAR


def test_extrema_are_exact():
    rng = np.random.default_rng(4)
    n = 300
    c = quintic_coefficients(rng.uniform(5, 30, n), rng.uniform(-1, 1, n), rng.uniform(50, 400, n),
                             rng.uniform(0, 30, n), rng.uniform(-1, 1, n), rng.uniform(3, 50, n))
    tf = rng.uniform(3, 50, n)
    c = quintic_coefficients(rng.uniform(5, 30, n), rng.uniform(-1, 1, n), rng.uniform(50, 400, n),
                             rng.uniform(0, 30, n), rng.uniform(-1, 1, n), tf)
    ex = extrema(c, tf)
    s = np.linspace(0, 1, 20001)
    _, _, a, j = evaluate(c[:, None, :], tf[:, None] * s[None, :])
    # The exact extreme is never beaten by samples, and samples come within O(dt^2).
    assert np.all(ex["min_accel"] <= a.min(axis=1) + 1e-12)
    assert np.all(ex["max_accel"] >= a.max(axis=1) - 1e-12)
    np.testing.assert_allclose(ex["min_accel"], a.min(axis=1), atol=1e-6)
    np.testing.assert_allclose(ex["max_abs_jerk"], np.abs(j).max(axis=1), atol=1e-6)


def test_batch_matches_scalar_and_is_vectorised():
    rng = np.random.default_rng(5)
    n = 100_000
    args = [rng.uniform(15, 30, n), np.zeros(n), rng.uniform(100, 300, n), rng.uniform(5, 12, n),
            np.zeros(n), np.full(n, 6.0), np.full(n, 1.0), rng.uniform(20, 50, n)]
    c = approach_coefficients(*args)
    assert c.shape == (n, 6)
    x, _, _, _ = evaluate(c, args[7])
    assert np.all(np.isfinite(x)) and x.shape == (n,)
    for i in (0, 17, n - 1):
        ci = approach_coefficients(*[arr[i] for arr in args])
        np.testing.assert_allclose(c[i], ci, rtol=1e-13)


def test_general_headway_with_unequal_decelerations():
    ap = Approach(v_f0=22, a_f0=0.5, gap0=150, v_l0=12, a_l0=0.3, P=6, tau_d=1.2, d=5, d_l=7, p=2.367)
    cf = solve_closed_form(ap)
    vT = 12 + 0.3 * ap.tf
    S = 6 + 1.2 * vT + vT**2 / 10 - vT**2 / 14
    assert cf.summary()["final_gap"] == pytest.approx(S, abs=1e-8)
