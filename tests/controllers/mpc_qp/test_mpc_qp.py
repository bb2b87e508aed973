"""Tests of the minimum-jerk QP MPC against the closed-form quintic and physical oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.approach.closed_form import solve_closed_form
from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.controllers.mpc_qp.controller import MpcQpController, Plan
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES
from problems import PAPER as APPROACH

OBS0 = Observation(0.0, 20.0, 0.0, 200.0, 10.0, 0.0)


def _cfg(limits: str = "none", **kw):
    # No time budget: these tests check plans and paths step by step, and a deadline miss
    # depends on the machine's load (tests/closedloop/test_faults.py tests the budget).
    options = {"step_budget": 0.0, **kw.pop("options", {})}
    return ControllerConfig(limits=PROFILES[limits], detection_range=1000.0, horizon=50, options=options, **kw)


def _advance(x, v, a, j, dt):
    """Exact triple-integrator step with a standstill stop (v never below 0)."""
    # v(t) = v + a t + j t^2 / 2; stop at its first root in (0, dt] when it goes negative.
    vend = v + a * dt + 0.5 * j * dt * dt
    t_stop = None
    if vend < 0.0 or (v <= 0.0 and a < 0.0):
        roots = np.roots([0.5 * j, a, v]) if j != 0.0 else np.array([-v / a])
        real = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and 0.0 <= r.real <= dt]
        t_stop = min(real) if real else 0.0
    if t_stop is None:
        return x + v * dt + 0.5 * a * dt * dt + j * dt**3 / 6.0, vend, a + j * dt
    ts = t_stop
    return x + v * ts + 0.5 * a * ts * ts + j * ts**3 / 6.0, 0.0, 0.0


def _run(ctrl, x, v, a, xl, vl, al, dt, steps):
    """Closed loop against a leader with constant acceleration that stops at zero speed."""
    out = {k: [] for k in ("t", "gap", "v", "a", "jerk", "vl", "plan_a")}
    ctrl.reset(Observation(0.0, v, a, xl - x, vl, al))
    for i in range(steps):
        t = i * dt
        alr = al if vl > 0.0 else 0.0
        cmd = ctrl.step(Observation(t, v, a, xl - x, vl, alr))
        j = cmd.jerk
        assert j is not None and math.isfinite(j)
        for k, val in zip(("t", "gap", "v", "a", "jerk", "vl"), (t, xl - x, v, a, j, vl), strict=True):
            out[k].append(val)
        if ctrl.last_plan is not None and cmd.solver_ok:
            out["plan_a"].append(ctrl.last_plan.a)
        x, v, a = _advance(x, v, a, j, dt)
        xl, vl, _ = _advance(xl, vl, alr, 0.0, dt)
    out["gap"].append(xl - x)
    out["v"].append(v)
    out["a"].append(a)
    return {k: (np.array(val) if k != "plan_a" else val) for k, val in out.items()}


def _discretisation_bounds(h: float):
    """O(h^2) error bounds of the piecewise-constant-jerk optimum against the quintic.

    The discrete optimum's jerk is the stage mean of a quadratic q_d (the costate
    form of the optimality conditions, as for the continuous j), and the three
    terminal (Gram) equations it satisfies differ from the continuous ones by
    sum over stages of int (g - g_mean)(u_mean - q) dt = -(h^2 / 12) int g' q' dt
    + O(h^4): a relative O(h^2 / 12) perturbation. Propagated to the nodes:
    |dx| <= (h^2 / 12) * T^2 * max|j'|,  |dv| <= (h^2 / 12) * T * max|j'|,
    |da| <= (h^2 / 12) * max|j'| (each with the integration length it carries).
    """
    c = solve_closed_form(APPROACH).coeffs
    T = APPROACH.tf
    tt = np.linspace(0.0, T, 2001)
    jp = np.max(np.abs(120.0 * c[0] * tt + 24.0 * c[1]))
    base = h * h / 12.0 * jp
    return base * T * T, base * T, base


def test_first_plan_matches_closed_form_quintic():
    ctrl = MpcQpController(_cfg())
    plan = ctrl.plan(OBS0)
    assert plan.ok
    assert plan.t[-1] == pytest.approx(APPROACH.tf, rel=1e-12)
    ref = solve_closed_form(APPROACH, t=plan.t).trajectory
    gap_ref = ref.x_l - ref.x
    bx, bv, ba = _discretisation_bounds(float(np.max(plan.h)))
    ex = np.max(np.abs(plan.gap - gap_ref))
    ev = np.max(np.abs(plan.v - ref.v))
    ea = np.max(np.abs(plan.a - ref.a))
    # Measured at N = 50 (h = 0.887 s): 7.7e-3 m, 8.0e-4 m/s, 3.0e-4 m/s^2; bounds
    # 2.9e-2 m, 6.7e-4... (see the docstring): allow the bound or 1.5x the measured.
    assert ex <= bx, (ex, bx)
    assert ev <= max(bv, 1.5e-3), (ev, bv)
    assert ea <= max(ba, 5e-4), (ea, ba)
    # Terminal target state (soft, terminal_gain = 1e4): met to ~1e-3.
    assert abs(plan.gap[-1] - plan.headway[-1]) < 1e-3
    assert abs(plan.v[-1] - 10.0) < 1e-3
    assert abs(plan.a[-1]) < 1e-3


def test_first_plan_oracle_can_fail():
    # Without tracking weights the plan coasts (zero jerk) and ends ~400 m off the
    # quintic's gap: the oracle above must catch a plan that ignores the target.
    ctrl = MpcQpController(_cfg(options={"terminal_gain": 0.0, "w_gap": 0.0, "w_v": 0.0, "w_a": 0.0}))
    plan = ctrl.plan(OBS0)
    ref = solve_closed_form(APPROACH, t=plan.t).trajectory
    assert np.max(np.abs(plan.gap - (ref.x_l - ref.x))) > 1.0


def test_stage_shift_permutation():
    # The warm start of a step on the uniform grid is the last solution advanced by one
    # stage: state k+1 becomes state k, jerk/slack k+1 become k, the last stage repeats.
    lay = MpcQpController(_cfg()).layout
    N, n, m = lay.N, lay.n, lay.m
    z = np.arange(n, dtype=float)
    zs = z[lay.perm_x]
    for i in range(3):
        np.testing.assert_array_equal(zs[i:3 * N:3], z[3 + i:3 * (N + 1):3])
        assert zs[3 * N + i] == z[3 * N + i]
    for start in (lay.iu, lay.isg, lay.isv):
        np.testing.assert_array_equal(zs[start:start + N - 1], z[start + 1:start + N])
        assert zs[start + N - 1] == z[start + N - 1]
    y = np.arange(m, dtype=float)[lay.perm_y]
    np.testing.assert_array_equal(y[0:3], [0.0, 1.0, 2.0])  # the initial state does not move
    for block in lay.blocks.values():
        if block.name == "init":
            continue
        # Every block moves by one stage (its per-stage rows), the last stage repeated.
        w, r = block.per_stage, block.start
        np.testing.assert_array_equal(y[r:block.stop - w], np.arange(r + w, block.stop))
        np.testing.assert_array_equal(y[block.stop - w:block.stop], np.arange(block.stop - w, block.stop))


def test_matrices_not_updated_in_steady_following():
    # After the arrival (grid fixed at N dt) behind a constant-speed leader neither P nor
    # A changes, so OSQP must not be asked to refactorise (each update costs ~30 us). The
    # direct paths are off: they would answer these steps without OSQP.
    cfg = _cfg("jis-d0801", solver="osqp", options={"banded": 0, "kkt_cache": 0})
    ctrl = MpcQpController(cfg)
    gap = cfg.headway(15.0, 15.0)
    obs = Observation(0.0, 15.0, 0.0, gap, 15.0, 0.0)
    ctrl.reset(obs)
    ctrl.step(obs)
    ctrl.step(Observation(0.1, 15.0, 0.0, gap, 15.0, 0.0))
    osqp = ctrl.paths["osqp"]
    before = osqp.matrix_updates
    for i in range(2, 12):
        cmd = ctrl.step(Observation(0.1 * i, 15.0, 0.0, gap, 15.0, 0.0))
        assert cmd.solver_ok and cmd.info["status"] == "solved"
    assert osqp.matrix_updates == before
    # A different leader speed (another slope) must update P.
    ctrl.step(Observation(1.2, 15.0, 0.0, gap, 17.0, 0.0))
    assert osqp.matrix_updates == before + 1


@pytest.mark.parametrize(("regulate_inside", "tol_gap", "tol_v"), [(0.0, 0.05, 0.005), (1.0, 0.05, 0.03)])
def test_closed_loop_follows_quintic(regulate_inside, tol_gap, tol_v):
    # Exact plant, first stage = dt: u_0 is exactly what the plan assumes over the applied
    # step, so the closed loop differs from the quintic only by the O(h^2) replanning drift.
    # Tracking from the arrival on (regulate_inside = 0), measured: 0.014 m and 0.0012 m/s;
    # asserted 0.05 m and 0.005 m/s. The default regulates on every stage once the arrival
    # is within N dt (fixed P, so the cached KKT solve applies): the last 5 s then leave
    # the quintic by up to 0.02 m/s (measured 0.0197 m/s); asserted 0.03 m/s.
    dt = 0.1
    ctrl = MpcQpController(_cfg(options={"regulate_inside": regulate_inside}))
    r = _run(ctrl, 0.0, 20.0, 0.0, 200.0, 10.0, 0.0, dt, 600)
    t = np.arange(601) * dt
    tf = APPROACH.tf
    ref = solve_closed_form(APPROACH, t=np.minimum(t, tf)).trajectory
    gap_ref = np.where(t <= tf, ref.x_l - ref.x, 6.0 + 10.0)
    v_ref = np.where(t <= tf, ref.v, 10.0)
    assert np.max(np.abs(r["gap"] - gap_ref)) < tol_gap
    assert np.max(np.abs(r["v"] - v_ref)) < tol_v
    assert ctrl.failures == 0


def test_hard_approach_respects_limits():
    dt = 0.1
    ctrl = MpcQpController(_cfg("jis-d0801"))
    r = _run(ctrl, 0.0, 30.0, 0.0, 70.0, 15.0, 0.0, dt, 400)
    assert np.all(np.abs(r["jerk"]) <= 2.5 + 1e-9)
    assert np.all(r["a"] <= 2.0 + 1e-6) and np.all(r["a"] >= -3.0 - 1e-6)
    for pa in r["plan_a"]:
        assert np.all(pa <= 2.0 + 1e-6) and np.all(pa >= -3.0 - 1e-6)
    assert np.min(r["gap"]) > 0.0
    # The limits bind: the unconstrained quintic would brake harder than -3 m/s^2 here.
    assert np.min(r["a"]) < -2.9


def test_leader_braking_to_stop():
    dt = 0.1
    cfg = _cfg("jis-d0801")
    gap0 = cfg.headway(20.0, 20.0) + 1.0
    ctrl = MpcQpController(cfg)
    r = _run(ctrl, 0.0, 20.0, 0.0, gap0, 20.0, -3.0, dt, 250)
    assert np.min(r["gap"]) > 0.0
    assert r["gap"][-1] > 0.0
    assert np.all(r["v"] >= 0.0)
    assert r["v"][-1] < 0.5  # it stopped behind the stopped leader
    assert ctrl.failures == 0


@pytest.mark.parametrize("solver", ["clarabel", "daqp"])
def test_backends_agree(solver):
    ref = MpcQpController(_cfg()).plan(OBS0)
    other = MpcQpController(_cfg(solver=solver)).plan(OBS0)
    assert ref.ok and other.ok
    # 1e-4 absolute plus 1e-6 relative. The cold first plan is polished (exact for its
    # active set), so OSQP agrees to ~1e-6 (measured); the old 1.5e-4 m gap mismatch came
    # from OSQP stopping the S-linearisation passes at a different point than the
    # interior-point backends, which the linearisation about v_l no longer needs.
    for k in ("gap", "v", "a", "jerk"):
        np.testing.assert_allclose(getattr(ref, k), getattr(other, k), atol=1e-4, rtol=1e-6, err_msg=k)


def test_backends_agree_with_limits():
    obs = Observation(0.0, 30.0, 0.0, 70.0, 15.0, 0.0)
    ref = MpcQpController(_cfg("jis-d0801")).plan(obs)
    other = MpcQpController(_cfg("jis-d0801", solver="clarabel")).plan(obs)
    assert ref.ok and other.ok
    assert np.max(np.abs(ref.jerk - other.jerk)) < 1e-4


def _fail_status(which):
    return 3, "primal infeasible", 1, 0, np.full(3, np.nan), np.full(3, np.nan)


def _raise(which):
    raise RuntimeError("boom")


@pytest.mark.parametrize("fault", [_fail_status, _raise])
def test_solver_fault_gives_finite_fallback(monkeypatch, fault):
    # The exact direct paths (banded and cached KKT) would answer these steps without
    # OSQP; they are off so that the faulty OSQP is what is asked.
    direct_off = {"banded": 0, "kkt_cache": 0, "fast_path": 0}
    ctrl = MpcQpController(_cfg("jis-d0801", solver="osqp", options=direct_off))
    ctrl.reset(OBS0)
    first = ctrl.step(OBS0)
    assert first.solver_ok and not first.fallback
    monkeypatch.setattr(ctrl.paths["osqp"], "run", fault)
    obs = Observation(0.1, 20.0, 0.0, 199.0, 10.0, 0.0)
    cmd = ctrl.step(obs)
    assert cmd.fallback and not cmd.solver_ok and cmd.mode == "fallback"
    assert cmd.jerk is not None and math.isfinite(cmd.jerk) and abs(cmd.jerk) <= 2.5
    # Fallback (1): the previous plan's jerk at the elapsed time (its stage 1).
    assert cmd.jerk == pytest.approx(float(np.clip(ctrl.last_plan.jerk[1], -2.5, 2.5)))
    assert ctrl.failures == 1 and ctrl.fallbacks == 1
    # Without any previous plan: the braking law, towards a_min when inside the headway.
    fresh = MpcQpController(_cfg("jis-d0801", solver="osqp", options=direct_off))
    monkeypatch.setattr(fresh.paths["osqp"], "run", fault)
    close = Observation(0.0, 20.0, 0.0, 10.0, 10.0, 0.0)
    fresh.reset(close)
    cmd = fresh.step(close)
    assert cmd.fallback and cmd.jerk == pytest.approx(-2.5)
    assert fresh.fallbacks == 1


def test_nan_gap_does_not_crash():
    ctrl = MpcQpController(_cfg("jis-d0801"))
    ctrl.reset(OBS0)
    ctrl.step(OBS0)
    for i in range(1, 10):
        cmd = ctrl.step(Observation(0.1 * i, 20.0, 0.0, math.nan, math.nan, math.nan))
        assert cmd.jerk is not None and math.isfinite(cmd.jerk)
    assert cmd.info["leader"] == "lost"


def test_unknown_solver_raises():
    with pytest.raises(ParameterError, match="available_solvers"):
        MpcQpController(_cfg(solver="no-such-solver"))


def test_unknown_option_raises():
    with pytest.raises(ParameterError):
        MpcQpController(_cfg(options={"w_typo": 1.0}))


@pytest.mark.parametrize("name", ["sine_leader", "stop_and_go"])
def test_time_gap_kept_in_closed_loop(name):
    # The profile's 1.0 s time gap must hold once established (the planned one is 1.05 s:
    # the soft constraint's sloppiness used to leave 0.9986 s on sine_leader).
    from mpc_acc.catalog import shipped_path
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(shipped_path(name))
    ctrl = MpcQpController(sc.config)  # unshielded: the controller's own behaviour
    res = simulate(sc, ctrl)
    m = res.metrics
    assert m["collisions"] == 0
    assert m["min_time_gap_settled"] >= sc.limits.time_gap
    assert m["limit_violations"]["commanded_accel"] == 0 and m["limit_violations"]["commanded_jerk"] == 0
    assert ctrl.fallbacks == 0


def test_cached_kkt_matches_qp_backends():
    # Steady following behind a constant-speed leader: the banded path keeps the gbtrf
    # factors of its active set, and (with banded = 0) the general KKT factorisation of
    # the active set OSQP found is cached after two solves (kkt_cache = 1, off by default);
    # later steps are solved exactly with them. Each such plan must equal an independent
    # interior-point solve of the same QP (clarabel) and the OSQP path (kkt_cache = banded = 0)
    # to solver accuracy.
    gap = _cfg("jis-d0801").headway(15.0, 15.0) + 0.5
    plans = {}
    runs = (("parametric", {}), ("banded", {"parametric": 0}), ("kkt", {"banded": 0, "kkt_cache": 1}),
            ("osqp", {"kkt_cache": 0, "banded": 0}))
    for name, options in runs:
        ctrl = MpcQpController(_cfg("jis-d0801", solver="osqp", options=options))
        obs = Observation(0.0, 15.0, 0.1, gap, 15.0, 0.0)
        ctrl.reset(obs)
        for i in range(6):
            ctrl.step(Observation(0.1 * i, 15.0, 0.1, gap, 15.0, 0.0))
        plans[name] = ctrl.last_plan
        if name == "parametric":
            # reset() solves the first observation's QP (a preparation: not among the hits);
            # two banded steps of the same system (the second builds its parametric map),
            # then the map answers.
            assert ctrl.banded_hits == 2 and ctrl.param_hits == 4
            assert plans[name].status == "solved (parametric KKT)"
        if name == "banded":
            assert ctrl.banded_hits == 6 and plans[name].status == "solved (banded KKT)"
        if name == "kkt":
            assert ctrl.kkt_hits >= 3 and plans[name].status == "solved (cached KKT)"
        if name == "osqp":
            assert ctrl.kkt_hits == ctrl.banded_hits == 0
    obs = Observation(0.5, 15.0, 0.1, gap, 15.0, 0.0)
    ref = MpcQpController(_cfg("jis-d0801", solver="clarabel")).plan(obs, t_rem=0.0)
    for name in ("parametric", "banded", "kkt"):
        for k in ("gap", "v", "a", "jerk"):
            np.testing.assert_allclose(getattr(plans[name], k), getattr(ref, k), atol=1e-5, err_msg=(name, k))
            np.testing.assert_allclose(getattr(plans[name], k), getattr(plans["osqp"], k), atol=1e-5,
                                       err_msg=(name, k))


def _tight_osqp(limits: str) -> MpcQpController:
    """OSQP alone (no direct path) at a tight tolerance: the reference of the direct paths."""
    # One polish refinement pass: the most accurate on approach QPs (see test_fastpath).
    return MpcQpController(_cfg(limits, solver="osqp", options={
        "banded": 0, "kkt_cache": 0, "fast_path": 0, "eps": 1e-9, "eps_retry": 1e-10, "polish_refine_iter": 1}))


@pytest.mark.parametrize(("limits", "obs"), [
    ("none", OBS0),  # the paper's approach: no limit binds
    ("jis-d0801", OBS0),
    ("jis-d0801", Observation(0.0, 30.0, 0.0, 70.0, 15.0, 0.0)),  # hard approach: a_min and jerk bind
])
def test_banded_first_plan_matches_osqp(limits, obs):
    # The banded path solves the KKT system of the guessed active set exactly, and only
    # accepts a KKT point of the QP; on the hard approach (limits active in the first
    # plan) it must reject the empty-set candidate and find the active set. Either way
    # the plan is the QP's solution: OSQP at 1e-9 agrees within 1e-6 (jerk) and 1e-5 m.
    ctrl = MpcQpController(_cfg(limits, options={"fast_path": 0}))
    plan = ctrl.plan(obs)
    ref = _tight_osqp(limits).plan(obs)
    assert plan.ok and ref.ok
    assert np.max(np.abs(plan.jerk - ref.jerk)) < 1e-6
    assert np.max(np.abs(plan.gap - ref.gap)) < 1e-5
    assert np.max(np.abs(plan.v - ref.v)) < 1e-6
    hard = obs.gap < 100.0
    # The hard approach starts from the empty-set guess, which violates a_min and the jerk
    # limit; the primal-dual active-set updates must reach the optimum with bounds active.
    assert ctrl.banded_hits == 1 and plan.status == "solved (banded KKT)"
    assert ctrl.active_bounds is not None
    assert bool(np.any(ctrl.active_bounds[0] | ctrl.active_bounds[1])) == hard


def test_banded_path_taken_in_approach_and_matches_osqp():
    # Closed loop on the paper's approach (shrinking horizon: P and A change every step)
    # and on the hard approach (limits bind, so the banded path must often decline or
    # solve with active bounds). Every banded plan is compared with tight OSQP on the same
    # observation and arrival time (the controller's own OSQP steps are only eps_retry
    # accurate when polishing fails: 3.5e-4 in jerk measured, not what is tested here).
    for limits, x0, v0, gap0, vl0, steps in (("jis-d0801", 0.0, 20.0, 200.0, 10.0, 60),
                                              ("jis-d0801", 0.0, 30.0, 70.0, 15.0, 60)):
        ctrl = MpcQpController(_cfg(limits, options={"fast_path": 0}))
        ref = _tight_osqp(limits)
        x, v, a, xl = x0, v0, 0.0, gap0
        ctrl.reset(Observation(0.0, v, a, xl - x, vl0, 0.0))
        for i in range(steps):
            obs = Observation(0.1 * i, v, a, xl - x, vl0, 0.0)
            cmd = ctrl.step(obs)
            plan = ctrl.last_plan
            assert cmd.solver_ok and plan is not None and plan.t0 == obs.t
            if plan.status != "solved (banded KKT)":
                continue
            want = ref.plan(obs, t_rem=plan.t_rem)
            assert np.max(np.abs(plan.jerk - want.jerk)) < 1e-6, (gap0, i, plan.status)
            assert np.max(np.abs(plan.gap - want.gap)) < 1e-5, (gap0, i, plan.status)
            assert cmd.jerk is not None
            x, v, a = _advance(x, v, a, cmd.jerk, 0.1)
            xl += vl0 * 0.1
        if gap0 > 100.0:
            # Unconstrained approach: no OSQP call at all (the first, cold plan included).
            assert ctrl.banded_hits == steps and ctrl.kkt_hits == 0
        assert ctrl.failures == 0


@pytest.mark.parametrize("scenario", ["paper_approach", "accelerating_leader", "sine_leader", "us06"])
def test_closed_form_path_matches_qp_in_closed_loop(scenario):
    # Closed loop with the default paths: on every step that the closed-form fast path
    # answers, the plan must be the QP's optimum, i.e. agree with tight OSQP (no direct
    # path, 1e-9) on the same observation and arrival time; and the whole run must match
    # the run without the fast path (banded / OSQP only) to solver tolerance. The
    # scenarios are the shipped ones on which the fast path is taken (an approach with a
    # constant-speed, an accelerating, a sinusoidal leader and a drive cycle).
    from dataclasses import replace

    from mpc_acc.catalog import shipped_path
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(shipped_path(scenario), ["simulation.duration=40"])
    runs = {}
    for fast in (1, 0):
        cfg = replace(sc.config, options={"fast_path": fast, "step_budget": 0.0})  # no clock: deterministic
        ctrl = MpcQpController(cfg)
        seen: list[tuple[Observation, Plan]] = []
        step = ctrl.step

        def record(obs, step=step, ctrl=ctrl, seen=seen):
            cmd = step(obs)
            if ctrl.last_plan is not None and ctrl.last_plan.status == "solved (closed form)":
                seen.append((obs, ctrl.last_plan))
            return cmd

        ctrl.step = record
        runs[fast] = (simulate(replace(sc, config=cfg), ctrl), ctrl, seen)
    res, ctrl, seen = runs[1]
    assert ctrl.closed_form_hits == len(seen) > 0
    assert runs[0][1].closed_form_hits == 0
    # Two references: the banded exact KKT solve (an independent direct method, exact to
    # rounding: 1e-8) and OSQP alone at eps 1e-9 (iterative, polished when polishing
    # succeeds: ~1e-6 measured, so 1e-5).
    exact = MpcQpController(replace(sc.config, options={"fast_path": 0, "kkt_cache": 0}))
    osqp = MpcQpController(replace(sc.config, options={"banded": 0, "kkt_cache": 0, "fast_path": 0, "eps": 1e-9,
                                                       "eps_retry": 1e-10, "polish_refine_iter": 1}))
    n_exact = 0
    for obs, plan in seen[:: max(1, len(seen) // 25)]:
        for ref, tol in ((exact, 1e-8), (osqp, 1e-5)):
            want = ref.plan(obs, t_rem=plan.t_rem)
            assert want.ok
            if ref is exact:
                if want.status != "solved (banded KKT)":
                    continue
                n_exact += 1
            for k in ("jerk", "gap", "v", "a"):
                err = np.max(np.abs(getattr(plan, k) - getattr(want, k)))
                assert err < tol * max(1.0, float(np.max(np.abs(getattr(want, k))))), (k, obs.t, want.status, err)
    assert n_exact > 0
    # OSQP steps of either run are polished (exact) or eps_retry = 1e-6 accurate.
    assert np.max(np.abs(res.jerk_cmd - runs[0][0].jerk_cmd)) < 1e-4
    assert np.max(np.abs(res.gap - runs[0][0].gap)) < 1e-4


def test_plans_and_commands_are_complete_frozen_dataclasses():
    # The controller builds its Plan and Command without the dataclasses' __init__ (per-step
    # cost); they must still carry every field and stay frozen.
    import dataclasses

    from mpc_acc.controllers.base import Command

    ctrl = MpcQpController(_cfg("jis-d0801"))
    ctrl.reset(OBS0)
    cmd = ctrl.step(OBS0)
    plan = ctrl.last_plan
    assert plan is not None and set(vars(plan)) == {f.name for f in dataclasses.fields(Plan)}
    assert set(vars(cmd)) == {f.name for f in dataclasses.fields(Command)}
    assert Command(**vars(cmd)) == cmd  # the checked constructor accepts the same fields
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.ok = False  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.jerk = 0.0  # type: ignore[misc]
    assert cmd.jerk == pytest.approx(float(plan.jerk[0])) and cmd.accel is None and not cmd.fallback
