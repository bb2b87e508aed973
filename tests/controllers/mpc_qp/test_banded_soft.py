"""The banded exact path with soft rows (controllers/mpc_qp/paths/banded_soft.py, banded_layout.py).

Oracles: the KKT conditions of the QP rebuilt independently for the same observation
(dense P and A of a controller without the path, as test_parametric does), an
interior-point solver (clarabel through qpsolvers, tight tolerances) on that QP, and
the runs with the path switched off.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from qp_kkt import kkt_violation

from mpc_acc.catalog import shipped_path
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.controllers.mpc_qp.banded_layout import banded_layout
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.controllers.mpc_qp.paths import banded_soft
from mpc_acc.controllers.mpc_qp.paths.banded_soft import BandedSoftPath
from mpc_acc.controllers.mpc_qp.solution import SolveStatus
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory
from mpc_acc.limits import PROFILES

SOFT = SolveStatus.BANDED_SOFT

# Closed-loop starts (x, v, a, x_leader, v_leader, a_leader) where soft rows bind: too
# close behind a leader braking at 4 and 5 m/s^2 (a_min is -3), and faster than v_set
# (30 m/s) without a leader in range.
CASES = {
    "brake4": (0.0, 20.0, 0.0, 22.0, 20.0, -4.0),
    "brake5": (0.0, 20.0, 0.0, 30.0, 20.0, -5.0),
    "fast": (0.0, 34.0, 0.0, 1e4, 30.0, 0.0),
}
STEPS = {"brake4": 60, "brake5": 40, "fast": 60}
"""Closed-loop steps of each case (brake5 ends at standstill, whose steps OSQP takes ~0.1 s each)."""


def _cfg(**kw) -> ControllerConfig:
    # No time budget: these runs compare step by step, and a deadline miss (OSQP's time limit)
    # depends on the machine's load.
    options = {"step_budget": 0.0, **kw.pop("options", {})}
    return ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=150.0, horizon=50, options=options, **kw)


def _advance(x: float, v: float, a: float, j: float, dt: float) -> tuple[float, float, float]:
    """Triple-integrator step, held at standstill (the follower and the leader never reverse)."""
    vn = v + a * dt + 0.5 * j * dt * dt
    if vn < 0.0:
        return x, 0.0, 0.0
    return x + v * dt + 0.5 * a * dt * dt + j * dt**3 / 6.0, vn, a + j * dt


def _soft_steps(case: str):
    """Run a closed loop; return the controller and, per soft-path answer, (obs, t_rem, z, y)."""
    x, v, a, xl, vl, al = CASES[case]
    steps = STEPS[case]
    ctrl = MpcQpController(_cfg())
    path = ctrl.paths["banded_soft"]
    found = []
    solve = path.try_solve

    def recording(step):
        sol = solve(step)
        if sol is not None:
            obs = Observation(step.t0, step.v0, step.a0, step.gap0 if step.leader else math.inf, step.v_l, step.a_l)
            found.append((obs, step.t_rem, sol.z.copy(), ctrl.last_dual.copy()))
        return sol

    path.try_solve = recording
    dt = 0.1
    ctrl.reset(Observation(0.0, v, a, xl - x, vl, al))
    for i in range(steps):
        cmd = ctrl.step(Observation(i * dt, v, a, xl - x, vl, al if vl > 0.0 else 0.0))
        x, v, a = _advance(x, v, a, cmd.jerk, dt)
        xl, vl, _ = _advance(xl, vl, al if vl > 0.0 else 0.0, 0.0, dt)
    return ctrl, found


def _reference_qp(obs: Observation, t_rem: float):
    """The QP of ``obs`` built by a controller without the soft path (OSQP answers it)."""
    ref = MpcQpController(_cfg(options={"banded_soft": 0}))
    plan = ref.plan(obs, t_rem=t_rem)
    assert plan.ok and plan.status != SOFT
    return ref.data


def _clarabel(qp) -> np.ndarray:
    """The QP solved by clarabel through qpsolvers, tight tolerances (absolute coordinates)."""
    P, A, lb, ub = qp.P, sp.csr_matrix(qp.A), qp.lower, qp.upper
    eq = lb == ub
    lo = ~eq & np.isfinite(lb)
    up = ~eq & np.isfinite(ub)
    G = sp.vstack([A[np.flatnonzero(up)], -A[np.flatnonzero(lo)]], format="csc")
    h = np.concatenate([ub[up], -lb[lo]])
    z = qpsolvers.solve_qp(P, qp.q - P @ qp.z_ref, G, h, sp.csc_matrix(A[np.flatnonzero(eq)]), lb[eq],
                           solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
                           tol_ktratio=1e-10, max_iter=500)
    assert z is not None
    return np.asarray(z)


def test_soft_layout_holds_every_row_and_slack():
    # The slacks are unknowns and every inequality row a candidate; the bandwidth is the
    # interior-point method's (kl = ku = 6) at any N, and the systems without the slacks
    # (the banded and parametric paths') are as before.
    for N in (3, 50):
        lay = QpLayout(N, 1.05)
        soft = banded_layout(lay, True, soft=True)
        assert (soft.kl, soft.ku) == (6, 6) and soft.M == 11 * N + 6
        np.testing.assert_array_equal(soft.variables, np.arange(lay.n))
        first = lay.kind_rows(RowKind.BOUND).start
        np.testing.assert_array_equal(soft.cand_rows, np.arange(first, lay.m))
        soft_rows = np.arange(lay.kind_rows(RowKind.SOFT).start, lay.kind_rows(RowKind.SOFT).stop)
        np.testing.assert_array_equal(soft.bound_rows, soft_rows)  # the rows with a multiplier unknown
        np.testing.assert_array_equal(np.sort(np.concatenate([soft.fix_rows, soft_rows])), soft.cand_rows)
        assert np.unique(soft.fix_var).size == soft.fix_var.size  # one fixing row per variable
        full, again = banded_layout(lay, True), banded_layout(lay, True, soft=False)
        assert (full.kl, full.M) == (7, lay.isg + 3 * (N + 1) + lay.bound_rows.size)
        np.testing.assert_array_equal(full.flat, again.flat)


@pytest.mark.parametrize("case", sorted(CASES))
def test_soft_answers_are_the_qp_optimum(case):
    # Wherever the soft path answers in these closed loops, (z, y) must satisfy the KKT
    # conditions of the QP rebuilt from the observation by a controller without the path,
    # with a soft row active, and z must equal clarabel's solution of that QP.
    # Tolerances: rows within ROW_TOL (1e-7, the certificate's), stationarity and signs to
    # rounding of the exact solve. Clarabel (tolerances 1e-12) agrees to 1e-6 on the
    # commanded jerk everywhere and on the plan behind the leader braking at 4 m/s^2; its
    # own accuracy is less where the plan stops (the alternating jerks of a degenerate
    # standstill tail, 2e-6) and in free cruise (2e-5): there its objective is never lower
    # than the path's, and the path's KKT residuals are ~1e-12 on a system of condition
    # ~4e7, so the difference is clarabel's.
    ctrl, found = _soft_steps(case)
    assert ctrl.banded_soft_hits == len(found) >= 10, (case, len(found))
    soft_rows = ctrl.layout.kind_rows(RowKind.SOFT)
    N, nx = ctrl.layout.N, 3 * (ctrl.layout.N + 1)
    # (brake5: 5.5e-6 at one step of a degenerate standstill tail since the interior point's
    # polish changed which steps this path answers; the KKT check above holds there to rounding.)
    plan_tol = {"brake4": 1e-6, "brake5": 1e-5, "fast": 2e-5}[case]
    for obs, t_rem, z, y in found[:: max(1, len(found) // 6)]:
        qp = _reference_qp(obs, t_rem)
        primal, stat, sign = kkt_violation(qp, z, y)
        assert primal <= 1e-7 and stat <= 1e-8 and sign <= 1e-9, (case, obs, primal, stat, sign)
        assert np.abs(y[soft_rows]).max() > 1e-6  # a soft row is active: the banded path could not
        zc = _clarabel(qp)
        assert abs(z[nx] - zc[nx]) <= 1e-6, obs  # the commanded jerk
        np.testing.assert_allclose(z[:nx + N], zc[:nx + N], atol=plan_tol, err_msg=str(obs))
        cost = lambda w, qp=qp: 0.5 * (w - qp.z_ref) @ (qp.P @ (w - qp.z_ref)) + qp.q @ w  # noqa: E731
        assert cost(z) <= cost(zc) + 1e-9


@pytest.mark.parametrize("case", sorted(CASES))
def test_no_soft_answer_has_a_wrong_signed_multiplier(case):
    # Every answer of the path in the closed loop, checked against the dense KKT of the QP
    # the controller itself built for that step (no rebuilding: every step, cheaply).
    ctrl = MpcQpController(_cfg())
    path = ctrl.paths["banded_soft"]
    solve = path.try_solve
    worst = [0.0, 0.0, 0.0]

    def checking(step):
        sol = solve(step)
        if sol is not None:
            v = kkt_violation(step, sol.z, ctrl.last_dual)
            worst[:] = np.maximum(worst, v)
        return sol

    path.try_solve = checking
    x, v, a, xl, vl, al = CASES[case]
    ctrl.reset(Observation(0.0, v, a, xl - x, vl, al))
    for i in range(STEPS[case]):
        cmd = ctrl.step(Observation(0.1 * i, v, a, xl - x, vl, al if vl > 0.0 else 0.0))
        x, v, a = _advance(x, v, a, cmd.jerk, 0.1)
        xl, vl, _ = _advance(xl, vl, al if vl > 0.0 else 0.0, 0.0, 0.1)
    assert ctrl.banded_soft_hits > 0
    assert worst[0] <= 1e-7 and worst[1] <= 1e-8 and worst[2] <= 1e-9, worst


def _live_soft_steps():
    """The controller each time its last step (its ``data``) was one the soft path answered (after 0.5 s)."""
    x, v, a, xl, vl, al = CASES["brake4"]
    # OSQP as the last resort: the run these tests were built on (the interior point's answers
    # differ within its tolerance, and so does the state at which the soft path answers).
    ctrl = MpcQpController(_cfg(solver="osqp"))
    ctrl.reset(Observation(0.0, v, a, xl - x, vl, al))
    found = False
    for i in range(60):
        cmd = ctrl.step(Observation(0.1 * i, v, a, xl - x, vl, al))
        if ctrl.last_plan.status == SOFT and i > 5:
            found = True
            yield ctrl
        x, v, a = _advance(x, v, a, cmd.jerk, 0.1)
        xl, vl, _ = _advance(xl, vl, al, 0.0, 0.1)
    if not found:
        raise AssertionError("the soft path never answered")  # pragma: no cover


def _live_soft_step():
    """A controller whose last step (its ``data``) the soft path answered, with that step's active set."""
    return next(_live_soft_steps())


def _fresh_path(ctrl, max_updates: int, guess):
    """A soft path of its own on the controller's last step, starting from ``guess``."""
    mem = SolutionMemory(ctrl.layout)
    mem.soft_active = guess
    return BandedSoftPath(ctrl.data, mem, max_updates), mem


def _optimal_set(ctrl):
    """The active set of the controller's last (soft-path) answer, read off its dual."""
    cand = ctrl.paths["banded_soft"].layout.cand_rows
    y = ctrl.last_dual[cand]
    return y < 0.0, y > 0.0


def _without_most_binding_soft_row(ctrl):
    """The optimal set of the controller's last (soft-path) answer without its most binding soft row."""
    lower, upper = _optimal_set(ctrl)
    soft_idx = np.flatnonzero(np.isin(ctrl.paths["banded_soft"].layout.cand_rows,
                                      np.arange(ctrl.layout.kind_rows(RowKind.SOFT).start,
                                                ctrl.layout.kind_rows(RowKind.SOFT).stop)))
    on = soft_idx[(lower | upper)[soft_idx]]
    assert on.size
    y = ctrl.last_dual[ctrl.paths["banded_soft"].layout.cand_rows]
    drop = on[np.argmax(np.abs(y[on]))]  # the soft row that binds most
    lo, up = lower.copy(), upper.copy()
    lo[drop] = up[drop] = False
    return lo, up


def test_refuses_when_the_guess_is_wrong_and_the_updates_run_out():
    # The optimal set without its most binding soft row: the candidate violates it. Without
    # updates the path must refuse (and forget the guess); with enough it reaches the
    # optimum, the controller's plan.
    ctrl = _live_soft_step()
    lo, up = _without_most_binding_soft_row(ctrl)
    path, mem = _fresh_path(ctrl, 0, (lo, up))
    assert path.try_solve(ctrl.data) is None
    assert path.hits == 0 and path.factorisations == 1 and mem.soft_active is None and mem.primal is None
    # Two updates: the row enters with its slack at zero, which the other active rows
    # contradict (a conflict), then its slack is freed.
    path, mem = _fresh_path(ctrl, 2, (lo, up))
    sol = path.try_solve(ctrl.data)
    assert sol is not None and sol.status == SOFT and path.factorisations == 3
    np.testing.assert_allclose(sol.z[ctrl.layout.iu:ctrl.layout.isg], ctrl.last_plan.jerk, atol=1e-9)
    assert mem.soft_active is not None


def test_a_step_solved_ahead_searches_at_most_step_tries_candidates():
    # The wrong guess above, which takes 3 candidates (two updates): on a step whose QP the
    # preparation solved ahead, the step's own search stops at STEP_TRIES (2) and leaves the
    # step to the next path; on a step nothing solved ahead (the preparation's own search: the
    # last one solved ahead is the step before) it keeps the whole budget and reaches the optimum.
    assert banded_soft.STEP_TRIES == 2
    ctrl = _live_soft_step()
    guess = _without_most_binding_soft_row(ctrl)
    step = ctrl.data
    for ahead_at, answers in ((step.t0, False), (step.t0 - step.dt, True), (math.nan, True)):
        path, mem = _fresh_path(ctrl, 6, guess)
        mem.ahead_at = ahead_at
        sol = path.try_solve(step)
        if answers:
            assert sol is not None and sol.status == SOFT and path.factorisations == 3, ahead_at
            np.testing.assert_allclose(sol.z[ctrl.layout.iu:ctrl.layout.isg], ctrl.last_plan.jerk, atol=1e-9)
        else:
            assert sol is None and path.factorisations == banded_soft.STEP_TRIES and mem.soft_active is None


def test_a_search_on_the_same_system_starts_from_the_factors_it_left():
    # The compiled search keeps the LU of the set it ended on. A search on the same base (grid,
    # P) from that set factorises nothing; from another set it starts again from the first row
    # the set changes. Either way the answer is bit for bit that of a fresh path, which
    # factorises from scratch; once the base is rebuilt the factors are not used.
    ctrl = _live_soft_step()
    step = ctrl.data
    best, wrong = _optimal_set(ctrl), _without_most_binding_soft_row(ctrl)

    def fresh(guess):
        path, mem = _fresh_path(ctrl, 2, guess)
        sol = path.try_solve(step)
        assert sol is not None and sol.status == SOFT
        return sol.z.tobytes(), mem.dual.tobytes(), path.factorisations

    path, mem = _fresh_path(ctrl, 2, wrong)
    assert path.compiled
    assert path.try_solve(step) is not None and path.factorisations == 3
    for guess, made in ((best, 0), (wrong, 3), (best, 0)):
        mem.soft_active = guess
        before = path.factorisations
        sol = path.try_solve(step)
        assert sol is not None and sol.status == SOFT
        z, y, fresh_made = fresh(guess)
        assert (sol.z.tobytes(), mem.dual.tobytes()) == (z, y)
        assert path.factorisations - before == made and fresh_made == (1 if guess is best else 3)
    path._base_last = None  # a new base (as for another grid or P): the buffers are not its factors
    mem.soft_active = best
    before = path.factorisations
    sol = path.try_solve(step)
    assert sol is not None and sol.z.tobytes() == fresh(best)[0] and path.factorisations - before == 1


def test_a_wrong_signed_multiplier_is_refused(monkeypatch):
    # The optimal active set plus one more row held at its bound, among those whose
    # candidate meets every row of the QP: only the multiplier signs tell it is not the
    # optimum. The path must refuse it (no updates; compiled, the default, or in numpy); with
    # the sign check switched off it would answer a plan that violates the KKT sign conditions.
    # The first soft-path step that has such a candidate (which step that is depends on the
    # run's path history to rounding).
    checked = banded_soft.wrong_signs
    for ctrl in _live_soft_steps():
        step = ctrl.data
        lower, upper = _optimal_set(ctrl)
        cand = ctrl.paths["banded_soft"].layout.cand_rows
        lb, ub = step.lbd[cand], step.ubd[cand]
        for i in np.flatnonzero(~(lower | upper)):
            for side, bound in (("lower", lb[i]), ("upper", ub[i])):
                if not math.isfinite(bound):
                    continue
                lo, up = lower.copy(), upper.copy()
                (lo if side == "lower" else up)[i] = True
                monkeypatch.setattr(banded_soft, "wrong_signs", lambda lam, lo_, up_: np.zeros(lam.size, dtype=bool))
                unguarded, umem = _fresh_path(ctrl, 0, (lo, up))
                unguarded.compiled = False  # the numpy search, whose sign check is switched off
                sol = unguarded.try_solve(step)
                monkeypatch.setattr(banded_soft, "wrong_signs", checked)
                if sol is None:
                    continue  # a violated row refuses this one, not its sign
                _, _, sign = kkt_violation(step, sol.z, umem.dual)
                if sign <= 1e-9:
                    continue  # the extra row is optimal too (a zero multiplier)
                for compiled in (True, False):
                    guarded, gmem = _fresh_path(ctrl, 0, (lo, up))
                    guarded.compiled = compiled and guarded.compiled
                    assert guarded.try_solve(step) is None and gmem.soft_active is None
                return
    raise AssertionError("no candidate refused for its multiplier sign alone")  # pragma: no cover


def test_factorisations_per_step_are_bounded():
    # leader_brake behind a leader braking at 5 m/s^2: however the steps go, the banded
    # and the soft paths together try at most 1 + banded_iter candidates, or the banded
    # path's plus MIN_TRIES when it used them all; each candidate is one factorisation.
    sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=5", "controller.options.step_budget=0"])
    ctrl = MpcQpController(sc.config)  # no time budget: the paths' counts must not depend on the load
    soft, banded = ctrl.paths["banded_soft"], ctrl.paths["banded"]
    most = 1 + ctrl.options.banded_iter
    solve = soft.try_solve
    seen = []

    def counting(step):
        before = soft.factorisations
        sol = solve(step)
        seen.append((banded.tried, soft.factorisations - before))
        return sol

    soft.try_solve = counting
    simulate(sc, ctrl)
    assert ctrl.banded_soft_hits > 10 and seen
    for tried, made in seen:
        assert made <= max(most - tried, banded_soft.MIN_TRIES), (tried, made)


@pytest.mark.parametrize("scenario", ["stop_and_go", "leader_brake"])
def test_runs_without_soft_answers_are_unchanged(scenario):
    # With the path off the runs are today's; where it never answers (stop_and_go) the
    # run is bit-identical with it on, and behind a leader braking at 4 m/s^2 it answers
    # steps that the last resort (the interior point) answers without it: the same run.
    # w_a = 1 (the default before issue 14): with 6 stop_and_go has time-gap rows and soft answers too.
    # (At the default 3 m/s^2 the banded path, untangling dependent sets, answers them all.)
    extra = ["leader.decel=4"] if scenario == "leader_brake" else []
    sc = load_scenario(shipped_path(scenario), ["simulation.duration=30", *extra])
    runs = {}
    for on in (1, 0):
        cfg = replace(sc.config, options={**sc.config.options, "banded_soft": on, "w_a": 1.0})
        ctrl = MpcQpController(cfg)
        runs[on] = (simulate(replace(sc, config=cfg), ctrl), ctrl)
    assert "banded_soft" not in runs[0][1].paths and runs[0][1].banded_soft_hits == 0
    if scenario == "stop_and_go":
        assert runs[1][1].banded_soft_hits == 0
        np.testing.assert_array_equal(runs[1][0].jerk_cmd, runs[0][0].jerk_cmd)
    else:
        assert runs[1][1].banded_soft_hits > 0
        np.testing.assert_allclose(runs[1][0].gap, runs[0][0].gap, atol=1e-3)


def test_options_and_status():
    o = MpcQpOptions()
    assert o.banded_soft is True and o.kkt_cache is False
    assert SOFT == "solved (banded KKT, soft rows)"
    assert "banded_soft" not in MpcQpController(_cfg(options={"banded": 0})).paths  # needs the banded path
    assert list(MpcQpController(_cfg()).paths) == ["parametric", "closed_form", "banded", "banded_soft", "ipm"]
    assert list(MpcQpController(_cfg(solver="osqp")).paths)[-1] == "osqp"


@pytest.mark.parametrize("overrides", [["leader.decel=5"], ["leader.decel=8"], []])
def test_compiled_search_is_the_numpy_one(overrides):
    # The search compiled (numba) against the same search in numpy, in closed loop behind a
    # braking leader (the soft path answers 7-54 steps): the same steps answered by each
    # path and the same closed loop to rounding.
    pytest.importorskip("numba")
    sc = load_scenario(shipped_path("leader_brake"), [*overrides, "controller.options.step_budget=0"])
    runs = []
    for compiled in (True, False):
        ctrl = MpcQpController(sc.config)
        soft = ctrl.paths["banded_soft"]
        assert soft.compiled
        soft.compiled = compiled
        runs.append((simulate(sc, ctrl), ctrl))
    (a, ca), (b, cb) = runs
    assert ca.banded_soft_hits == cb.banded_soft_hits >= 7
    assert ca.banded_hits == cb.banded_hits and ca.paths["ipm"].hits == cb.paths["ipm"].hits
    np.testing.assert_allclose(a.jerk_cmd, b.jerk_cmd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.gap, b.gap, rtol=0, atol=1e-9)
