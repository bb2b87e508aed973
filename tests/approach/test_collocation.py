"""The collocation OCP against the closed form (the oracle)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from mpc_acc.approach.closed_form import solve_closed_form
from mpc_acc.approach.collocation import CollocationSettings, get_ocp, solve_collocation
from mpc_acc.approach.problem import Approach, load_approach
from mpc_acc.approach.trajectory import limit_violations
from mpc_acc.errors import InputError
from mpc_acc.limits import PROFILES
from problems import PAPER_UNLIMITED

# The transcription is exact for a quadratic jerk (degree >= 3); what is left is
# IPOPT's tolerance of 1e-12 on the KKT conditions, a few nm on these cases.
TOL = {"x": 1e-6, "v": 1e-6, "a": 1e-6}


def _max_err(res, ap, t):
    a = res.dense(t)
    b = solve_closed_form(ap, t=t).trajectory
    return {k: float(np.max(np.abs(getattr(a, k) - getattr(b, k)))) for k in ("x", "v", "a", "jerk")}


@pytest.mark.parametrize("scheme", ["legendre", "radau"])
@pytest.mark.parametrize("degree", [3, 4, 5])
@pytest.mark.parametrize("intervals", [1, 7, 40])
def test_polynomial_control_reproduces_quintic(scheme, degree, intervals):
    ap = Approach(v_f0=22, a_f0=0.5, gap0=150, v_l0=12, a_l0=0.3, P=6, tau_d=1.2, d=5, d_l=7, p=2.367,
                  limits=PROFILES["none"])
    res = solve_collocation(ap, CollocationSettings(intervals=intervals, degree=degree, scheme=scheme))
    assert res.success
    e = _max_err(res, ap, np.linspace(0, ap.tf, 1001))
    for k, tol in TOL.items():
        assert e[k] <= tol, (k, e)
    assert res.cost == pytest.approx(solve_closed_form(ap).cost, rel=1e-8)


def test_degree_two_cannot_represent_quadratic_jerk():
    """With a linear jerk per interval the quintic is not in the space: errors must show."""
    ap = PAPER_UNLIMITED
    res = solve_collocation(ap, CollocationSettings(intervals=2, degree=2))
    e = _max_err(res, ap, np.linspace(0, ap.tf, 1001))
    assert e["jerk"] > 1e-4
    assert res.cost > solve_closed_form(ap).cost


@pytest.mark.parametrize("profile", ["jis-d0801", "iso-15622-2018"])
def test_limits_not_binding_keep_the_quintic(paper, profile):
    ap = replace(paper, limits=PROFILES[profile])
    res = solve_collocation(ap)
    assert res.success and res.active_constraints == []
    e = _max_err(res, ap, np.linspace(0, ap.tf, 2001))
    for k, tol in TOL.items():
        assert e[k] <= tol


@pytest.mark.parametrize("profile", ["jis-d0801", "iso-15622-2018"])
def test_hard_case_honours_limits_everywhere(problems_dir, profile):
    ap = load_approach(problems_dir / "hard_approach.toml", [f"limits.profile={profile}"])
    cf = solve_closed_form(ap)
    assert not limit_violations(cf.trajectory, ap.limits)["ok"], "the case must be hard"
    res = solve_collocation(ap)
    assert res.success
    for tr in (res.trajectory, res.dense(np.linspace(0, res.tf, 5001))):
        v = limit_violations(tr, ap.limits, tol=1e-6)
        assert v["ok"], v
    assert res.cost >= cf.cost
    assert "accel_min" in res.active_constraints
    # Terminal state is still the paper's target.
    s = res.trajectory.summary()
    assert s["final_gap"] == pytest.approx(ap.P + ap.tau_d * ap.v_l0, abs=1e-6)
    assert abs(s["final_rel_speed"]) < 1e-8


def test_speed_dependent_jerk_limit_allows_more_at_low_speed():
    """ISO 15622:2018 allows ~3.9 m/s^3 at 6 m/s where JIS allows 2.5: a low-speed approach
    that needs 3.1 m/s^3 is unconstrained under ISO and jerk-limited under JIS."""
    ap = Approach(v_f0=6.0, a_f0=0, gap0=12.0, v_l0=1.0, a_l0=0, P=3.0, tau_d=0.3, p=2.367,
                  limits=PROFILES["iso-15622-2018"])
    cf = solve_closed_form(ap)
    assert 2.5 < cf.summary()["max_abs_jerk"] < float(ap.limits.jerk_limit(6.0))
    iso = solve_collocation(ap)
    jis_ap = replace(ap, limits=PROFILES["jis-d0801"])
    jis = solve_collocation(jis_ap)
    assert iso.success and jis.success
    assert iso.active_constraints == [] and iso.cost == pytest.approx(cf.cost, rel=1e-8)
    assert "jerk" in jis.active_constraints and jis.cost > cf.cost
    d_jis = jis.dense(np.linspace(0, ap.tf, 4001))
    assert limit_violations(d_jis, jis_ap.limits)["ok"]
    assert np.max(np.abs(d_jis.jerk)) == pytest.approx(2.5, abs=1e-6)


def test_constant_control_converges_at_second_order(paper):
    ap = replace(paper, limits=PROFILES["none"])
    t = np.linspace(0, ap.tf, 2001)
    errs = []
    for n in (10, 20, 40, 80):
        res = solve_collocation(ap, CollocationSettings(intervals=n, degree=1, control="constant"))
        errs.append(_max_err(res, ap, t)["x"])
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8) and np.all(orders < 2.2)


def test_free_final_time_matches_one_dimensional_minimum(paper):
    """min_tf J(tf) + w tf with J from the closed form, against the OCP with free tf."""
    ap = replace(paper, limits=PROFILES["none"])
    w = 1e-3

    def total(tf):
        return solve_closed_form(ap.with_tf(tf)).cost + w * tf

    ref = minimize_scalar(total, bounds=(5.0, 200.0), method="bounded", options={"xatol": 1e-9})
    res = solve_collocation(ap, CollocationSettings(intervals=10, free_tf=True), weight=w)
    assert res.success
    assert res.tf == pytest.approx(ref.x, rel=1e-5)
    assert res.objective == pytest.approx(ref.fun, rel=1e-8)


def test_solver_is_built_once_per_shape(paper):
    s = CollocationSettings(intervals=12)
    ocp = get_ocp(s, paper.limits)
    assert get_ocp(s, paper.limits) is ocp
    r1 = ocp.solve(paper)
    r2 = ocp.solve(replace(paper, gap0=250.0))
    assert r1.tf != r2.tf and r2.success


def test_infeasible_problem_reports_status_without_nan():
    # 40 m/s onto a stopped car 40 m ahead in 3 s: impossible within -3 m/s^2.
    ap = Approach(v_f0=40, a_f0=0, gap0=60, v_l0=0, a_l0=0, P=5, tau_d=1, tf_given=3.0,
                  limits=PROFILES["jis-d0801"])
    res = solve_collocation(ap)
    assert not res.success
    assert res.status != "Solve_Succeeded"
    assert np.all(np.isfinite(res.trajectory.x))


@pytest.mark.parametrize("kw", [{"intervals": 0}, {"degree": 12}, {"scheme": "lobatto"},
                                {"control": "spline"}, {"tol": -1.0}])
def test_bad_settings_raise(kw):
    with pytest.raises(InputError):
        CollocationSettings(**kw)
