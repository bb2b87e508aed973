"""The banded interior point (controllers/mpc_qp/ipm.py) against independent solvers of the same QP.

Oracles: clarabel (an interior point of its own, through qpsolvers, tight
tolerances), OSQP (polished, tight), and a dense KKT solve of the active set that
clarabel's solution shows (np.linalg.solve on the full system: the exact optimum).
The QPs are mpc-qp's own at observations where different constraints bind: none,
the jerk and acceleration limits, the time gap (soft rows), the set speed, a
current acceleration outside the limits, braking near a stop (relaxed speed rows).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.mpc_qp import MpcQpController
from mpc_acc.controllers.mpc_qp.ipm import BandedIpm
from mpc_acc.limits import PROFILES

IPM_ONLY = {"banded": 0, "fast_path": 0, "parametric": 0, "kkt_cache": 0, "step_budget": 0.0}

OBSERVATIONS = {
    "steady": Observation(0.0, 20.0, 0.0, 26.0, 20.0, 0.0),
    "closing": Observation(0.0, 25.0, 0.0, 60.0, 15.0, 0.0),
    "braking_leader": Observation(0.0, 20.0, 0.0, 14.0, 18.0, -3.0),
    "outside_envelope": Observation(0.0, 22.0, -2.0, 15.0, 20.0, -6.0),
    "accel_below_limit": Observation(0.0, 15.0, -4.0, 30.0, 15.0, 0.0),
    "near_stop": Observation(0.0, 1.0, -2.5, 8.0, 0.0, 0.0),
    "over_set_speed": Observation(0.0, 33.0, 0.0, math.inf, math.nan, math.nan),
}


def _cfg(N=50, **options):
    return ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=250.0, horizon=N, v_set=30.0,
                            solver="ipm", options={"shield": False, **IPM_ONLY, **options})


def _qp(name, N=50):
    """mpc-qp's QP at an observation (deviation coordinates) and the controller's own plan."""
    ctrl = MpcQpController(_cfg(N))
    obs = OBSERVATIONS[name]
    plan = ctrl.plan(obs, t_rem=0.0)
    return ctrl, ctrl.data, plan


def _dense(step):
    P = step.P.toarray()
    A = step.A.toarray()
    return P, A, step.q.copy(), step.lbd.copy(), step.ubd.copy()


def _clarabel(P, A, q, lb, ub):
    import qpsolvers

    eq = lb == ub
    fin_u, fin_l = (ub < 1e20) & ~eq, (lb > -1e20) & ~eq
    G = np.vstack([A[fin_u], -A[fin_l]])
    h = np.concatenate([ub[fin_u], -lb[fin_l]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return qpsolvers.solve_qp(sp.csc_matrix(P), q, sp.csc_matrix(G), h, sp.csc_matrix(A[eq]), lb[eq],
                                  solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
                                  max_iter=500)


def _osqp(P, A, q, lb, ub):
    import osqp

    s = osqp.OSQP()
    s.setup(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), np.maximum(lb, -1e30), np.minimum(ub, 1e30),
            eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True, verbose=False)
    r = s.solve()
    assert r.info.status_val in (1, 2)
    return np.asarray(r.x)


def _active_set_kkt(P, A, q, lb, ub, x_ref, tol=1e-7):
    """The exact optimum for the rows active at ``x_ref``: the dense KKT of those rows as equalities."""
    Ax = A @ x_ref
    act = (np.abs(Ax - lb) <= tol) | (np.abs(Ax - ub) <= tol)
    rhs_b = np.where(np.abs(Ax - lb) <= tol, lb, ub)[act]
    Aa = A[act]
    n, k = P.shape[0], Aa.shape[0]
    K = np.block([[P, Aa.T], [Aa, np.zeros((k, k))]])
    sol = np.linalg.lstsq(K, np.concatenate([-q, rhs_b]), rcond=None)[0]
    return sol[:n]


def _kkt_residual(P, A, q, lb, ub, x, y):
    """Stationarity, feasibility and complementarity (with the multipliers' signs) of (x, y)."""
    Ax = A @ x
    stat = np.abs(P @ x + q + A.T @ y).max()
    feas = max(float((lb - Ax).max()), float((Ax - ub).max()), 0.0)
    # y < 0 only at a lower bound, y > 0 only at an upper one.
    lo_gap = np.where(y < 0, np.abs(y) * np.abs(Ax - lb), 0.0)
    up_gap = np.where(y > 0, y * np.abs(ub - Ax), 0.0)
    fin = np.isfinite(lo_gap) & np.isfinite(up_gap)
    return stat, feas, float(max(lo_gap[fin].max(), up_gap[fin].max()))


STATE_JERK = slice(0, 4 * 50 + 3)  # gap, v, a of every stage end and the jerks (not the slacks)


@pytest.mark.parametrize("name", sorted(OBSERVATIONS))
def test_same_qp_optimum_as_clarabel_osqp_and_dense_kkt(name):
    ctrl, step, plan = _qp(name)
    assert plan.ok and plan.status == "solved (interior point)"
    P, A, q, lb, ub = _dense(step)
    ipm = BandedIpm(ctrl.layout)
    r = ipm.solve(step.Px, step.Ax, q, lb, ub)
    assert r.converged and r.reason == "converged"
    x = r.x
    # The controller's plan is that solution (absolute coordinates).
    nx = 3 * 51
    np.testing.assert_allclose(plan.jerk, (x + step.z_ref)[nx:nx + 50], rtol=0, atol=1e-12)
    # KKT conditions checked on the dense system, independently of the banded one.
    stat, feas, comp = _kkt_residual(P, A, q, lb, ub, x, r.y)
    assert stat < 1e-7 and feas < 1e-8 and comp < 1e-8, (stat, feas, comp)
    xc = _clarabel(P, A, q, lb, ub)
    assert xc is not None
    assert np.abs(x - xc)[STATE_JERK].max() < 1e-6
    xo = _osqp(P, A, q, lb, ub)
    assert np.abs(x - xo)[STATE_JERK].max() < 1e-6
    xk = _active_set_kkt(P, A, q, lb, ub, xc)
    assert np.abs(x - xk)[STATE_JERK].max() < 1e-6


def test_binding_constraints_are_exercised():
    # The cases above are not all unconstrained: the soft time-gap rows, the jerk bounds and
    # the relaxed speed rows bind somewhere (else the test above would prove little).
    seen = set()
    for name in OBSERVATIONS:
        ctrl, step, _ = _qp(name)
        r = BandedIpm(ctrl.layout).solve(step.Px, step.Ax, step.q, step.lbd, step.ubd)
        L = ctrl.layout
        for block in ("jerk", "accel", "v_min", "time_gap", "v_set"):
            if np.abs(r.y[L.rows(block)]).max() > 1e-6:
                seen.add(block)
        if not step.v_plain:
            seen.add("speed_floor")
    assert {"jerk", "time_gap", "v_set", "speed_floor"} <= seen, seen


@pytest.mark.parametrize("name", ["braking_leader", "outside_envelope", "closing"])
def test_warm_start_reaches_the_same_optimum(name):
    ctrl, step, _ = _qp(name)
    ipm = BandedIpm(ctrl.layout)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    cold = ipm.solve(*args)
    # From a perturbed copy of the optimum (what the last step's solution, shifted, gives).
    rng = np.random.default_rng(3)
    warm = ipm.solve(*args, warm=(cold.x + 0.05 * rng.standard_normal(cold.x.size), cold.y))
    assert warm.converged
    assert np.abs(warm.x - cold.x)[STATE_JERK].max() < 1e-6


def test_iteration_cap_and_deadline_stop_the_method():
    ctrl, step, _ = _qp("braking_leader")
    ipm = BandedIpm(ctrl.layout)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    r = ipm.solve(*args, max_iter=2)
    assert not r.converged and r.reason == "iteration cap" and r.iterations == 2
    assert np.isfinite(r.x).all()
    # With a measured iteration cost, no iteration starts that would end past the deadline.
    assert ipm.calibrate(*args) > 0.0
    import time

    r = ipm.solve(*args, deadline=time.perf_counter() + 0.5 * ipm.iter_cost_s)
    assert r.reason == "deadline" and r.iterations == 0


@pytest.mark.parametrize("caps,want", [((100, 3), "deadline"), ((100, 0), "deadline"),
                                       ((100, 100), "interior point: iteration cap")])
def test_a_failed_warm_start_that_the_clock_cuts_is_a_deadline_miss(caps, want):
    # A warm start that stalls is started again cold with the iterations the time left allows.
    # When the clock cut that cap short (3 of 100) or left no time for it (0), the step ran out
    # of time: a deadline miss, not the method's failure; with the whole cap (100) a cold start
    # that hits it is the method's (IPM_CAP; no OSQP backup here, which would take a failure over
    # but never a deadline miss). The method's answers are stubbed: the path's own rule is under test.
    from mpc_acc.controllers.mpc_qp.ipm import IpmResult

    ctrl = MpcQpController(_cfg(50, ipm_backup=False))
    obs = OBSERVATIONS["steady"]
    assert ctrl.plan(obs).ok  # the warm start of the next step
    path = ctrl.paths["ipm"]
    solve, calls = path.ipm.solve, []

    def stub(*args, **kw):
        r = solve(*args, **kw)
        warm = args[5] is not None
        calls.append((warm, kw["max_iter"]))
        return IpmResult(r.x, r.y, kw["max_iter"], False, "stalled" if warm else "iteration cap", 1.0)

    left = iter(caps)
    path.ipm.solve = stub
    path.cap = lambda deadline: next(left)
    nxt = Observation(ctrl.config.dt, obs.v, obs.a, obs.gap, obs.v_l, obs.a_l)
    plan = ctrl.plan(nxt)
    assert not plan.ok and plan.status == want
    assert calls[0][0] and (len(calls) == 1) == (caps[1] == 0)  # warm first; cold only with time left
    if caps[1] > 0:
        assert calls[1] == (False, caps[1])


@pytest.mark.parametrize("v0", [0.3, 1.0, 2.0, 4.0])
@pytest.mark.parametrize("a0", [-0.5, -1.5, -2.5, -4.0])
@pytest.mark.parametrize("N, t_rem", [(50, 0.0), (5, 49.9)])
def test_speed_rows_relaxed_exactly_when_v_nonnegative_is_infeasible(v0, a0, N, t_rem):
    # The plain QP (v_k >= 0) is infeasible exactly when the relaxation is applied; relaxed,
    # the QP has a solution (the one the IPM finds). N = 5 stretched to a far arrival has
    # 12 s stages, on which a constant jerk recovers the deceleration more slowly than the
    # continuous ramp (found in stress runs: infeasible QPs the relaxation missed).
    ctrl = MpcQpController(_cfg(N))
    obs = Observation(0.0, v0, a0, 10.0, 0.0, 0.0)
    plan = ctrl.plan(obs, t_rem=t_rem)
    step = ctrl.data
    P, A, q, lb, ub = _dense(step)
    L = ctrl.layout
    rows = L.rows("v_min")
    plain_lb = lb.copy()
    plain_lb[rows] = (0.0 - A[rows] @ step.z_ref)
    feasible_plain = _clarabel(P, A, q, plain_lb, ub) is not None
    assert feasible_plain == step.v_plain, (v0, a0)
    assert plan.ok
    # Continuous-time check of the bound on the uniform grid: v0 - a0^2 / (2 jerk limit) < 0 is necessary.
    if not step.v_plain and t_rem == 0.0:
        assert v0 - a0 * a0 / (2 * 2.5) < 0.0


def test_polish_hook_ends_the_method_with_its_answer():
    # The hook is asked once the mean complementarity falls below each POLISH_MU; an answer
    # ends the method with it, a refusal lets it go on to its own tolerance.
    from mpc_acc.controllers.mpc_qp.ipm import POLISH_MU

    ctrl, step, _ = _qp("braking_leader")
    ipm = BandedIpm(ctrl.layout, compiled=False)  # a polish runs the numpy iterations: compare like with like
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    full = ipm.solve(*args)
    asked: list[float] = []

    def refuse(x, y):
        asked.append(float(np.abs(x - full.x).max()))
        return None

    r = ipm.solve(*args, polish=refuse)
    assert r.reason == "converged" and len(asked) == len(POLISH_MU)
    assert r.iterations == full.iterations and np.array_equal(r.x, full.x)
    exact = (full.x + 1.0, full.y)
    r = ipm.solve(*args, polish=lambda x, y: exact)
    assert r.reason == "polished" and r.converged and r.x is exact[0] and r.iterations < full.iterations


def test_polished_closed_loop_matches_the_unpolished_one():
    # With the soft banded path's exact polish, behind a leader braking at 5 m/s^2 (soft rows
    # bind): the polish answers some interior-point steps, and the closed loop is the same to
    # the interior point's tolerance.
    from mpc_acc.catalog import shipped_path
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller

    runs = {}
    for polish in (0, 1):
        sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=5", "simulation.duration=12",
                                                          "controller.options.step_budget=0",
                                                          f"controller.options.ipm_polish={polish}"])
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        runs[polish] = (simulate(sc, ctrl), ctrl.inner.paths["ipm"])
    assert runs[1][1].polished > 0 and runs[0][1].polished == 0
    assert np.abs(runs[1][0].jerk_cmd - runs[0][0].jerk_cmd).max() < 1e-5
    assert np.abs(runs[1][0].gap - runs[0][0].gap).max() < 1e-6


@pytest.mark.parametrize("backup", [True, False])
def test_a_solve_the_method_fails_is_handed_to_osqp(backup):
    # N = 5 stretched to a far arrival (12 s stages) while braking below a_min: a badly scaled
    # QP (terminal weights ~1e7 against jerk weights ~0.2) on which the interior point with the
    # band LU fails; with the backup OSQP answers it, at clarabel's optimum. (Whether the band
    # LU fails is a matter of rounding: of t_rem = 45.0, 45.1, ..., 51.0 it fails on 25, among
    # them 49.7, which the Riccati recursion solves; 49.9 failed until the arrival horizon was
    # rounded to data.T_QUANTUM.)
    ctrl = MpcQpController(_cfg(5, ipm_backup=backup, ipm_riccati=False))
    plan = ctrl.plan(Observation(0.0, 2.0, -4.0, 10.0, 0.0, 0.0), t_rem=49.7)
    path = ctrl.paths["ipm"]
    assert path.hits == 0
    if not backup:
        assert not plan.ok and plan.status.startswith("interior point")
        return
    assert plan.ok and plan.status == "solved" and path.handed_over == 1
    P, A, q, lb, ub = _dense(ctrl.data)
    x = _clarabel(P, A, q, lb, ub)
    assert x is not None
    z = np.concatenate([np.column_stack([plan.gap, plan.v, plan.a]).ravel(), plan.jerk])
    ref = ctrl.data.z_ref[:z.size]
    mine = np.zeros_like(x)
    mine[:z.size] = z - ref
    mine[z.size:] = x[z.size:]  # the slacks are not in the plan
    cost = lambda v: 0.5 * v @ P @ v + q @ v  # noqa: E731
    # OSQP's ADMM tolerance (its polish may not apply): 1.5e-6 relative measured.
    assert abs(cost(mine) - cost(x)) <= 1e-5 * max(1.0, abs(cost(x)))
    assert float(np.max(A @ mine - ub)) <= 1e-5 and float(np.max(lb - A @ mine)) <= 1e-5


def test_riccati_solves_the_badly_scaled_qp_the_band_lu_fails():
    # The QP above: the Riccati recursion (stage by stage, 3 x 3 blocks) keeps the accuracy the
    # band LU of the whole KKT system loses; the interior point answers it itself, at clarabel's
    # optimum (cost and rows), without OSQP.
    pytest.importorskip("numba")
    ctrl = MpcQpController(_cfg(5, ipm_backup=True))
    plan = ctrl.plan(Observation(0.0, 2.0, -4.0, 10.0, 0.0, 0.0), t_rem=49.7)
    path = ctrl.paths["ipm"]
    assert path.ipm.riccati
    assert plan.ok and path.hits == 1 and path.handed_over == 0
    P, A, q, lb, ub = _dense(ctrl.data)
    x = _clarabel(P, A, q, lb, ub)
    assert x is not None
    z = np.concatenate([np.column_stack([plan.gap, plan.v, plan.a]).ravel(), plan.jerk])
    mine = np.zeros_like(x)
    mine[:z.size] = z - ctrl.data.z_ref[:z.size]
    mine[z.size:] = x[z.size:]  # the slacks are not in the plan
    cost = lambda v: 0.5 * v @ P @ v + q @ v  # noqa: E731
    assert abs(cost(mine) - cost(x)) <= 1e-7 * max(1.0, abs(cost(x)))
    assert float(np.max(A @ mine - ub)) <= 1e-6 and float(np.max(lb - A @ mine)) <= 1e-6


@pytest.mark.parametrize(("scenario", "dt"),
                         [("leader_brake", "0.05"), ("leader_brake", "0.1"), ("sine_leader", "0.05")])
def test_short_horizons_solve_every_step(scenario, dt):
    # Horizons of 0.25-0.5 s (N = 5): before, 1-2 steps of each of these runs failed (interior
    # point at its cap after a stalled warm start, or a QP infeasible on 12 s stages).
    from mpc_acc.catalog import shipped_path
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(shipped_path(scenario), ["controller.horizon=5", f"simulation.dt={dt}",
                                                "controller.options.step_budget=0"])
    r = simulate(sc, "mpc-qp")
    assert r.solver["failures"] == 0 and r.solver["fallbacks"] == 0
    assert r.metrics["collisions"] == 0


def test_riccati_hands_a_solve_it_loses_to_the_band_lu():
    # Stress case 844 at lag 0.5 s (tools.stress.random_case): at one step the Riccati recursion
    # ends "numerical" after 13 warm iterations (barrier weights of ~1e10 cancel in its
    # subtraction) where the band LU converges; before the fallback the cold retry failed too and
    # OSQP ran out of the step's budget. Now the band LU takes over from the same start: no
    # failure, nothing handed to OSQP, the closed loop of the band LU alone to 1e-6.
    pytest.importorskip("numba")
    from dataclasses import replace

    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller
    from mpc_acc.tools.stress import random_case

    runs = []
    for riccati in (True, False):
        sc = random_case(np.random.default_rng(844), PROFILES["jis-d0801"], duration=20.0, controller="mpc-qp",
                         lag=0.5)
        cfg = sc.config_for("mpc-qp")
        # (prepare off: the step as measured, reached from the last step's answer)
        cfg = replace(cfg, options={**cfg.options, "step_budget": 0.0, "ipm_riccati": riccati, "prepare": False})
        ctrl = make_controller("mpc-qp", cfg)
        inner = ctrl
        while not hasattr(inner, "paths"):
            inner = inner.inner
        runs.append((simulate(sc, ctrl), inner.paths["ipm"]))
    (a, pa), (b, pb) = runs
    assert pa.ipm.riccati and pa.ipm.riccati_fallbacks >= 1 and pa.handed_over == 0
    assert a.solver["failures"] == 0 and a.solver["deadline_misses"] == 0
    assert not pb.ipm.riccati and pb.ipm.riccati_fallbacks == 0
    np.testing.assert_allclose(a.jerk_cmd, b.jerk_cmd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("name", ["steady", "braking_leader", "outside_envelope", "near_stop"])
def test_certify_takes_a_converged_answer_as_it_is_and_refuses_others(name, compiled):
    # certify is solve's stopping test before any iteration, without the start's floors: the
    # method's own converged answer passes it unchanged (no iteration); the same answer moved by
    # 1e-4 in the primal, or with its dual scaled, does not (the stationarity or the
    # complementarity residual is then far above 1e-9).
    ctrl, step, _ = _qp(name)
    ipm = BandedIpm(ctrl.layout, compiled=compiled)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    r = ipm.solve(*args, max_iter=200)
    assert r.converged
    got = ipm.certify(*args, (r.x, r.y))
    assert got is not None and got.iterations == 0 and got.reason == "converged"
    assert np.array_equal(got.x, r.x)
    assert ipm.certify(*args, (r.x + 1e-4, r.y)) is None
    assert ipm.certify(*args, (r.x, 1.5 * r.y)) is None
    # The inputs are left as they were (a later warm solve reads them).
    assert np.array_equal(args[3], step.lbd) and np.array_equal(args[4], step.ubd)


def test_centred_warm_starts_end_the_stalls(monkeypatch):
    # Behind a leader braking at 10 m/s^2 a warm start whose multipliers are only floored
    # stalls (20 iterations with the mean complementarity above STALL_MU, then a cold start):
    # measured once on this run. Centred (ipm_warm_centre, the default), no solve stalls and
    # none needs more than WARM_CAP. Oracle: the same closed loop with the option off (every
    # step answers its own QP's optimum either way: the commands agree to the interior
    # point's tolerance, the metrics exactly).
    from mpc_acc.catalog import shipped_path
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller
    from mpc_acc.controllers.mpc_qp.paths.ipm import WARM_CAP

    log = []
    solve = BandedIpm.solve

    def logged(self, *args, **kw):
        r = solve(self, *args, **kw)
        if kw.get("max_iter", 50) > 0:  # (not certify's test)
            log.append((kw.get("stall", 0), r.reason, r.iterations))
        return r

    monkeypatch.setattr(BandedIpm, "solve", logged)
    runs = {}
    for centre in (False, True):
        log.clear()
        sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=10", "controller.options.step_budget=0",
                                                          f"controller.options.ipm_warm_centre={str(centre).lower()}"])
        res = simulate(sc, make_controller("mpc-qp", sc.config_for("mpc-qp")))
        warm = [(reason, it) for stall, reason, it in log if stall]
        runs[centre] = res, warm
    (off, warm_off), (on, warm_on) = runs[False], runs[True]
    assert sum(reason == "stalled" for reason, _ in warm_off) >= 1
    assert warm_on and all(reason == "converged" and it <= WARM_CAP for reason, it in warm_on)
    np.testing.assert_allclose(on.jerk_cmd, off.jerk_cmd, rtol=0, atol=1e-6)
    for key in ("min_gap", "rms_jerk", "collisions"):
        assert on.metrics[key] == pytest.approx(off.metrics[key], abs=1e-9), key


def test_the_kernel_is_loaded_at_construction_without_a_budget(monkeypatch):
    # With step_budget = 0 nothing is calibrated; the interior point's kernel is still compiled or
    # loaded when the controller is built (one one-iteration solve of the typical QP), not inside
    # the first step that reaches it (0.5-1 s loaded, 10-20 s compiled). The first step is then
    # the same as without it.
    calls = []
    solve = BandedIpm.solve

    def logged(self, *args, **kw):
        calls.append(kw.get("max_iter"))
        return solve(self, *args, **kw)

    monkeypatch.setattr(BandedIpm, "solve", logged)
    cfg = ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=250.0, horizon=50, v_set=30.0,
                           solver="ipm", options={"shield": False, "step_budget": 0.0})
    ctrl = MpcQpController(cfg)
    assert calls == [1]
    obs = OBSERVATIONS["outside_envelope"]
    ctrl.reset(obs)
    cmd = ctrl.step(obs)
    calls.clear()
    monkeypatch.setattr(BandedIpm, "warm_up", lambda self, *args: None)
    other = MpcQpController(cfg)
    assert calls == []
    other.reset(obs)
    assert other.step(obs).jerk == cmd.jerk and math.isfinite(cmd.jerk)
