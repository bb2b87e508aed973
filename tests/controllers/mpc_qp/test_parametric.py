"""The parametric form of mpc-qp's banded solve (controllers/mpc_qp/parametric.py, paths/parametric.py).

Oracles: the banded solve itself (the same QP solved directly on each step's data),
an interior-point solver (clarabel) on the same observation, and the leader
prediction function the map's basis is taken from.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from qp_kkt import exact_first_jerk, exact_reference, kkt_violation

from mpc_acc.catalog import shipped_path
from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_qp import parametric
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.limits import PROFILES


def _cfg(**kw):
    # No time budget: which path answers a step must not depend on the machine's load.
    kw.setdefault("options", {"step_budget": 0.0})
    return ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=1000.0, horizon=50, **kw)


@settings(max_examples=300, deadline=None)
@given(v=st.floats(0.0, 40.0), a_l=st.floats(-4.0, 4.0), t_accel=st.floats(0.5, 10.0),
       t_end=st.floats(0.5, 12.0), n=st.integers(2, 60))
def test_prediction_is_linear_within_its_regime(v, a_l, t_accel, t_end, n):
    # Wherever regime() says the prediction is linear, it must equal the combination of
    # the two unit responses; where it says not (None), the leader must stop inside.
    tk = np.concatenate([[0.0], np.cumsum(np.full(n, t_end / n))])
    which = parametric.regime(v, a_l, float(tk[-1]), t_accel)
    want = leader_prediction(v, a_l, tk, t_accel)
    if which is None:
        assert a_l < 0.0 and float(tk[-1]) >= v / -a_l - 1e-9
        # With the stage ends, a stop inside the horizon is a stop regime (linear in v_l, a_l and
        # the stop's distance), unless a stage end lies just before the stop (stopped, short of it).
        which = parametric.regime(v, a_l, float(tk[-1]), t_accel, tk)
        t_stop = v / -a_l
        if which is None:
            assert np.any((tk >= t_stop - 1e-9) & (tk < t_stop))
            return
        k = which - parametric.STOP
        assert k >= 0 and np.all(tk[:k] < t_stop - 1e-9) and np.all(tk[k:] >= t_stop)
        per_v, per_a, per_x = parametric.prediction_basis(leader_prediction, tk, t_accel, which)
        x_stop = parametric.stop_distance(v, a_l)
        for got_v, got_a, got_x, w in zip(per_v, per_a, per_x, want, strict=True):
            np.testing.assert_allclose(v * got_v + a_l * got_a + x_stop * got_x, w, rtol=1e-12, atol=1e-12)
        return
    per_v, per_a = parametric.prediction_basis(leader_prediction, tk, t_accel, which)
    for got_v, got_a, w in zip(per_v, per_a, want, strict=True):
        np.testing.assert_allclose(v * got_v + a_l * got_a, w, rtol=1e-12, atol=1e-12)


def _steady_controller(v_l: float = 15.0, offset: float = 0.5):
    """mpc-qp after a few steps of steady following (its parametric map built)."""
    cfg = _cfg()
    gap = cfg.headway(v_l, v_l) + offset
    ctrl = MpcQpController(cfg)
    obs = Observation(0.0, v_l, 0.0, gap, v_l, 0.0)
    ctrl.reset(obs)
    for i in range(5):
        ctrl.step(replace(obs, t=0.1 * i))
    assert ctrl.param_hits > 0 and ctrl.parametric_maps
    return cfg, ctrl


def _kkt_violation(cfg, obs, z, y):
    """Largest violation of the QP's KKT conditions at (z, y), from the QP's own data.

    The data (P, q, A, bounds, target) are those the general path builds for ``obs``
    (a controller without the parametric path); the conditions are OSQP's: primal
    feasibility, stationarity ``P (z - z_ref) + q + A^T y = 0`` and dual signs (y > 0
    only on rows at their upper bound, y < 0 only at their lower bound).
    """
    ref = MpcQpController(replace(cfg, options={"parametric": 0}))
    want = ref.plan(obs, t_rem=0.0)
    assert want.ok and want.status == "solved (banded KKT)"  # the QP below is this step's
    qp = ref.data
    assert qp.P.shape == (ref.layout.n, ref.layout.n) and abs(qp.P - qp.P.T).max() == 0.0
    return kkt_violation(qp, z, y)


@pytest.mark.parametrize(("v_l", "offset"), [(15.0, 0.5), (0.0, -0.5)])
def test_map_certifies_only_the_qp_optimum(v_l, offset):
    # Random observations around a steady state (same P, grid and regime as its map),
    # and the points where the map's acceptance flips, found by bisection between an
    # accepted and a rejected one: wherever the map accepts, (z, y) must satisfy the
    # KKT conditions of the QP built from the same observation by the general path,
    # and the plan must equal the interior-point solution (clarabel). Behind a stopped
    # leader, too close, the map's active set holds the v >= 0 bounds, so the sign
    # conditions of their multipliers are exercised as well.
    cfg, ctrl = _steady_controller(v_l, offset)
    pm = ctrl.parametric_maps[-1]
    assert pm.key[3] == parametric.PLAIN and pm.eq_residual < 1e-10
    assert bool(np.any(pm.active[0] | pm.active[1])) == (v_l == 0.0)
    clarabel = MpcQpController(_cfg(solver="clarabel"))
    rng = np.random.default_rng(3)
    nx, N = 3 * (cfg.horizon + 1), cfg.horizon

    def sample():
        if v_l == 0.0:
            # Stopped, or nearly, behind the stopped leader: too close stays stopped (the
            # map's active set), not too close moves off (another active set).
            v0, a0, vl = (0.0 if rng.uniform() < 0.5 else rng.uniform(0.0, 0.05)), 0.0, 0.0
            gap = cfg.headway(vl, vl) + rng.uniform(-1.5, 0.5)
        else:
            v0, a0, vl = 15.0 + rng.uniform(-4.0, 4.0), rng.uniform(-1.5, 1.5), 15.0 + rng.uniform(-0.45, 0.45)
            gap = cfg.headway(vl, vl) + rng.uniform(-12.0, 12.0)
        return np.array([gap, v0, a0, vl])

    def accepts(p):
        return pm.evaluate(*parametric.theta(p[0], p[1], p[2], p[3], 0.0))

    def check(p, compare):
        th, norm = parametric.theta(p[0], p[1], p[2], p[3], 0.0)
        out = pm.evaluate(th, norm)
        obs = Observation(0.0, p[1], p[2], p[0], p[3], 0.0)
        primal, stat, sign = _kkt_violation(cfg, obs, pm.primal(out), pm.dual(th))
        assert primal <= 1.1e-7 and stat <= 1e-8 and sign <= 1e-8, (p, primal, stat, sign)
        if compare:
            want = clarabel.plan(obs, t_rem=0.0)
            zs, vl, al = pm.plan(out)
            np.testing.assert_allclose(zs[0:nx:3], want.gap, atol=1e-5)
            np.testing.assert_allclose(zs[1:nx:3], want.v, atol=1e-6)
            # Clarabel's own accuracy at standstill (degenerate: every v >= 0 active) is ~1e-5
            # in jerk; the KKT check above is the exact oracle.
            np.testing.assert_allclose(zs[nx:nx + N], want.jerk, atol=1e-5 if v_l > 0.0 else 5e-5)
            np.testing.assert_allclose(vl, want.v_l, atol=1e-12)
            np.testing.assert_allclose(al, want.a_l, atol=1e-12)

    pts = [sample() for _ in range(40)]
    good = [p for p in pts if accepts(p) is not None]
    bad = [p for p in pts if accepts(p) is None]
    assert len(good) > 3 and len(bad) > 3, (len(good), len(bad))
    for p in good[:10]:
        check(p, compare=True)
    for p_in, p_out in zip(good[:8], bad[:8], strict=False):
        for _ in range(45):  # to ~1e-13 of the segment
            mid = 0.5 * (p_in + p_out)
            if accepts(mid) is not None:
                p_in = mid
            else:
                p_out = mid
        check(p_in, compare=False)


def test_map_rejects_non_finite_data():
    _, ctrl = _steady_controller()
    pm = ctrl.parametric_maps[-1]
    for bad in (math.nan, math.inf):
        th, norm = parametric.theta(40.0, bad, 0.0, 15.0, 0.0)
        assert pm.evaluate(th, norm) is None


def test_step_falls_back_to_banded_path_when_map_rejects():
    # A sudden large closing speed after steady following: the map must decline and the
    # general path answer with the QP's optimum (a_min and the jerk limit bind).
    cfg, ctrl = _steady_controller()
    gap = cfg.headway(15.0, 15.0) + 0.5
    hits = ctrl.param_hits
    obs = Observation(0.5, 22.0, 0.0, gap, 15.0, 0.0)
    cmd = ctrl.step(obs)
    plan = ctrl.last_plan
    assert ctrl.param_hits == hits and plan.status != "solved (parametric KKT)"
    assert cmd.solver_ok
    want = MpcQpController(_cfg(solver="clarabel")).plan(obs, t_rem=0.0)
    # Exact paths to rounding; OSQP is polished or eps_retry = 1e-6 accurate (3.5e-4 in jerk
    # measured on other steps; see test_mpc_qp).
    exact = plan.status in ("solved (banded KKT)", "solved (cached KKT)")
    np.testing.assert_allclose(plan.jerk, want.jerk, atol=1e-5 if exact else 5e-4)


def test_no_map_with_a_speed_dependent_jerk_limit():
    # iso-15622-2018's jerk limit depends on speed, so the jerk bounds change every step
    # and a map's bounds would be stale: the path must stay off (and the run unchanged).
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(shipped_path("stop_and_go"), ["simulation.duration=30", "limits.profile=iso-15622-2018"])
    assert not sc.config.limits.jerk_is_constant
    runs = []
    for on in (1, 0):
        cfg = replace(sc.config, options={**sc.config.options, "parametric": on})
        ctrl = MpcQpController(cfg)
        runs.append((simulate(replace(sc, config=cfg), ctrl), ctrl))
    assert runs[0][1].param_hits == 0 and runs[0][1].banded_hits > 0
    np.testing.assert_array_equal(runs[0][0].jerk_cmd, runs[1][0].jerk_cmd)


@pytest.mark.parametrize("scenario", ["leader_brake", "stop_and_go", "cut_in", "us06", "sine_leader"])
def test_parametric_path_does_not_change_closed_loop(scenario):
    # Whole runs with and without the parametric path: the map is the banded solve in
    # another order of operations, so the runs must agree to rounding (not solver
    # tolerance), with the map answering a good share of the steps; stop_and_go also
    # exercises the capped-acceleration regime of an accelerating leader. (Without the
    # preparation, whose answers would start the two runs' steps from other guesses: an
    # interior-point answer in one and an exact one in the other differ by the interior
    # point's tolerance.)
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(shipped_path(scenario), ["simulation.duration=60"])
    runs = {}
    regimes: list[int] = []
    for on in (1, 0):
        # (steady_lane off: the lane answers without the path's try_solve, which this test records.)
        cfg = replace(sc.config, options={**sc.config.options, "parametric": on, "t_arrival_max": 0.0,
                                          "prepare": False, "steady_lane": False})
        ctrl = MpcQpController(cfg)
        if on:
            path = ctrl.paths["parametric"]
            try_map = path.try_solve

            def record(step, try_map=try_map):
                sol = try_map(step)
                if sol is not None:
                    regimes.append(step.param_key[3])
                return sol

            path.try_solve = record
        runs[on] = (simulate(replace(sc, config=cfg), ctrl), ctrl)
    (res1, c1), (res0, c0) = runs[1], runs[0]
    assert c0.param_hits == 0 and c1.param_hits > 0.2 * sc.steps
    assert c1.failures == c0.failures == 0
    np.testing.assert_allclose(res1.jerk_cmd, res0.jerk_cmd, atol=1e-9)
    np.testing.assert_allclose(res1.gap, res0.gap, atol=1e-9)
    assert len(regimes) == c1.param_hits
    if scenario == "stop_and_go":
        assert regimes.count(parametric.CAPPED) > 0 and regimes.count(parametric.PLAIN) > 0


def test_equality_residual_bound_is_enforced():
    # The equality rows are not re-checked per step; their residual is bounded by
    # eq_residual |theta|_1, which must stay within the row tolerance.
    cfg, ctrl = _steady_controller()
    pm = ctrl.parametric_maps[-1]
    th, norm = parametric.theta(cfg.headway(15.0, 15.0) + 0.5, 15.0, 0.0, 15.0, 0.0)
    assert pm.evaluate(th, norm) is not None
    assert replace(pm, eq_residual=2.0 * parametric.ROW_TOL / norm).evaluate(th, norm) is None


@pytest.mark.parametrize("scenario", ["udds", "stop_and_go"])
def test_maps_built_between_steps_give_the_same_plans(scenario):
    # The map a banded answer teaches is built by idle(), after the command; a loop that never
    # calls idle() gets it built at the start of the next step instead: the same commands, the
    # same maps and path counts, and idle() then finds nothing left to build. (Without the
    # preparation, which idle() also does: it changes the steps' starting guesses, see
    # test_prepare.py.)
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller

    sc = load_scenario(shipped_path(scenario), ["simulation.duration=60", "controller.options.step_budget=0",
                                                "controller.options.prepare=false"])
    runs = []
    for call_idle in (True, False):
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        inner = ctrl.inner
        built = []  # (taken in idle(), a lesson was pending) of every learn() call
        learn, idle = inner._chain.learn, inner.idle
        where = {"idle": False}

        def counting(learn=learn, built=built, where=where):
            did = learn()
            built.append((where["idle"], did))
            return did

        def idling(sent=None, idle=idle, where=where):
            where["idle"] = True
            idle(sent)
            where["idle"] = False

        inner._chain.learn = counting
        inner.idle = idling
        if not call_idle:
            ctrl.idle = lambda sent=None: None  # the loop's idle() does nothing: the next step catches up
        runs.append((simulate(sc, ctrl), inner, built))
    (a, ca, ba), (b, cb, bb) = runs
    np.testing.assert_array_equal(a.jerk_cmd, b.jerk_cmd)
    assert ca.paths["parametric"].hits == cb.paths["parametric"].hits > 100
    assert len(ca.paths["parametric"].maps) == len(cb.paths["parametric"].maps) > 0
    taken_a = [in_idle for in_idle, did in ba if did]
    taken_b = [in_idle for in_idle, did in bb if did]
    assert len(taken_a) == len(taken_b) > 0  # as many lessons, between steps or at the next one
    assert all(taken_a) and not any(taken_b)


def test_stop_regime_maps_answer_the_braking_leaders_steps():
    # leader_brake's leader brakes to a stop: for ~50 steps its stop lies inside the horizon, in
    # a stage that moves one back each step. The preparation builds the map of the next step's
    # stop regime (parametric.STOP + k) in time, so those steps are answered by maps too, each its
    # QP's optimum: the first jerk against an exact solve of the same QP (an independent solver at
    # 1e-12), within the certificate's tolerance as the banded answers are.
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller
    from mpc_acc.controllers.mpc_qp.solution import SolveStatus

    pytest.importorskip("clarabel")
    sc = load_scenario(shipped_path("leader_brake"), ["simulation.duration=20", "controller.options.step_budget=0"])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner, rec = ctrl.inner, []
    step = inner.step

    def recording(obs):
        cmd = step(obs)
        data = inner.data
        v_l = max(obs.v_l, 0.0)
        stop = obs.a_l < 0.0 and parametric.regime(v_l, obs.a_l, data.t_end, 10.0, data.tk) not in (
            None, parametric.PLAIN, parametric.CAPPED)
        stop_maps = sum(pm.key[3] >= parametric.STOP for pm in inner.parametric_maps)
        rec.append((obs, cmd.info["t_rem"], float(inner.last_plan.jerk[0]), cmd.info["status"], stop and stop_maps))
        return cmd

    inner.step = recording
    simulate(sc, ctrl)
    answered = [r for r in rec if r[4] and r[3] == SolveStatus.PARAMETRIC]
    assert len(answered) >= 30, len(answered)
    ref = exact_reference(sc.config_for("mpc-qp"))
    errors = [abs(j - exact_first_jerk(ref, obs, t_rem)) for obs, t_rem, j, _, _ in answered]
    assert max(errors) <= 1e-5
