"""The banded exact path (controllers/mpc_qp/paths/banded.py): its fixing form against the oracles.

Oracles: the same path in the multiplier form (a multiplier unknown per bound row,
the system before the fixing form), and the KKT conditions of the QP itself
(tests/qp_kkt.py) at every sampled answer with an active bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from qp_kkt import kkt_violation

from mpc_acc.catalog import shipped_path
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers.mpc_qp.controller import MpcQpController

RUNS = {
    "leader_brake": ("leader_brake", []),
    "stop_and_go": ("stop_and_go", ["simulation.duration=60"]),
    "us06": ("us06", ["simulation.duration=40", "simulation.dt=0.05"]),
}


def _run(case: str, fixing: bool, check=None, compiled: bool = False):
    scenario, overrides = RUNS[case]
    # No time budget: which path answers must not depend on the machine's load. No preparation:
    # the banded path's own guesses, as measured (the prepared guesses move us06's degenerate
    # standstill step, see below, onto a different sequence of accepted sets; test_prepare.py).
    sc = load_scenario(shipped_path(scenario), [*overrides, "controller.options.step_budget=0",
                                                "controller.options.prepare=false"])
    ctrl = MpcQpController(sc.config)
    banded = ctrl.paths["banded"]
    assert banded.fixing  # the default
    banded.fixing = fixing
    banded.compiled = compiled and banded.compiled
    if check is not None:
        solve = banded.try_solve

        def checking(step):
            sol = solve(step)
            if sol is not None:
                check(ctrl, step, sol)
            return sol

        banded.try_solve = checking
    return simulate(sc, ctrl), ctrl


@pytest.mark.parametrize("case", sorted(RUNS))
def test_fixing_form_is_the_multiplier_form(case):
    # The same linear system after eliminating the bound rows: the same answers to rounding,
    # so the same steps answered by each path and the same closed loop. One exception,
    # measured: us06 at t = 5.25 s, at a standstill, the two forms accept different active
    # sets (v_1 >= 0 or v_2 >= 0 binding, the other row within ROW_TOL of zero); both are KKT
    # points to 1e-12 within the certificate's tolerances, the costs differ by 2.4e-7 (the
    # fixing form's is the lower), the commanded jerk by 1.7e-3 m/s^3 for two steps.
    _same_loop(case, _run(case, True, compiled=True), _run(case, False))


def _same_loop(case, run_a, run_b):
    (a, ca), (b, cb) = run_a, run_b
    assert ca.banded_hits == cb.banded_hits > 50
    assert ca.banded_soft_hits == cb.banded_soft_hits
    jerk_tol = 2e-3 if case == "us06" else 1e-9
    np.testing.assert_allclose(a.jerk_cmd, b.jerk_cmd, rtol=0, atol=jerk_tol)
    np.testing.assert_allclose(a.gap, b.gap, rtol=0, atol=1e-6)
    assert np.sum(np.abs(a.jerk_cmd - b.jerk_cmd) > 1e-9) <= 2


@pytest.mark.parametrize("case", sorted(RUNS))
def test_fixing_answers_satisfy_the_kkt_conditions(case):
    # Every answer with an active bound (the multipliers recovered from the stationarity rows):
    # rows within ROW_TOL, stationarity and the multipliers' signs to rounding.
    seen = []

    def check(ctrl, step, sol):
        lower, upper = ctrl.paths["banded"]._memory.active
        if not (lower | upper).any() or len(seen) >= 60:
            return
        z, y = sol.z, ctrl.last_dual
        primal, stat, sign = kkt_violation(step, z, y)
        seen.append((primal, stat, sign))

    _run(case, True, check, compiled=True)
    assert len(seen) >= 20
    worst = np.max(np.array(seen), axis=0)
    assert worst[0] <= 1e-7 and worst[1] <= 1e-8 and worst[2] <= 1e-9, worst


@pytest.mark.parametrize("case", sorted(RUNS))
def test_compiled_candidates_are_the_numpy_ones(case):
    # The candidate loop compiled (numba) against the same loop in numpy, both in the fixing
    # form: the same steps answered by each path, the same closed loop to rounding.
    pytest.importorskip("numba")
    # (us06's degenerate standstill step, see above: the compiled loop accepts the other set.)
    run_a, run_b = _run(case, True, compiled=True), _run(case, True, compiled=False)
    assert run_a[1].paths["banded"].compiled and not run_b[1].paths["banded"].compiled
    _same_loop(case, run_a, run_b)


# ---------------------------------------------------------------- dependent active sets

def _accel_jerk_rank(lower, upper, acc_pos, jerk_pos, h):
    """(rank, count) of the active acceleration and jerk rows as functionals of the jerks u.

    The oracle of :func:`kernels.untangle`: ``a_{k+1} = a_0 + sum_{j <= k} h_j u_j`` (a_0 is
    the fixed initial state), so the acceleration row of ``a_{k+1}`` is the prefix
    ``(h_0, ..., h_k, 0, ...)`` and the jerk row of ``u_k`` the unit vector ``e_k``.
    """
    N = jerk_pos.size
    rows = []
    for k in range(N):
        if lower[acc_pos[k]] or upper[acc_pos[k]]:
            rows.append(np.where(np.arange(N) <= k, h, 0.0))
        if lower[jerk_pos[k]] or upper[jerk_pos[k]]:
            rows.append(np.eye(N)[k])
    if not rows:
        return 0, 0
    return int(np.linalg.matrix_rank(np.array(rows))), len(rows)


@pytest.mark.parametrize("compiled", [False, True])
def test_untangle_leaves_independent_rows_and_drops_only_jerk_rows(compiled):
    from mpc_acc.controllers.mpc_qp import kernels
    from mpc_acc.controllers.mpc_qp.banded_layout import chain_positions
    from mpc_acc.controllers.mpc_qp.layout import QpLayout

    if compiled:
        pytest.importorskip("numba")
        untangle = kernels.kernels() and kernels.untangle  # the jitted function
    else:
        untangle = getattr(kernels.untangle, "py_func", kernels.untangle)
    N = 8
    L = QpLayout(N, 1.2)
    acc_pos, jerk_pos = chain_positions(L, L.bound_rows)
    h = np.linspace(0.1, 0.8, N)
    rng = np.random.default_rng(3)
    dropped_any = False
    for _ in range(400):
        lower = rng.random(L.bound_rows.size) < 0.35
        upper = (rng.random(L.bound_rows.size) < 0.2) & ~lower
        lo, up = lower.copy(), upper.copy()
        untangle(lo, up, acc_pos, jerk_pos)
        rank, count = _accel_jerk_rank(lo, up, acc_pos, jerk_pos, h)
        assert rank == count  # what is left is independent
        changed = (lo != lower) | (up != upper)
        assert np.all(np.isin(np.flatnonzero(changed), jerk_pos))  # only jerk rows go
        assert not np.any(lo & ~lower) and not np.any(up & ~upper)  # nothing enters
        r0, c0 = _accel_jerk_rank(lower, upper, acc_pos, jerk_pos, h)
        if r0 == c0:
            assert not changed.any()  # an independent set is left alone
        else:
            dropped_any = True
            assert rank == r0  # the rows dropped were the redundant ones: the span is the same
    assert dropped_any


def test_a_dependent_update_is_untangled_to_the_optimum(monkeypatch):
    # us06 at dt = 0.05, t = 10 s (measured: 28 of the first 120 s's banded answers come
    # after an untangled update): two controllers in the same state, one with kernels.untangle
    # switched off. Its update fixes a_k, u_k and a_{k+1}; the candidate of that singular set
    # violates its own active rows, the update changes nothing and the banded path gives the
    # step up. Untangled, the next candidate is the optimum: the banded path answers, the KKT
    # conditions hold, and the plan is the one the other paths find without it.
    from mpc_acc.controllers.base import Observation
    from mpc_acc.controllers.mpc_qp import kernels

    sc = load_scenario(shipped_path("us06"), ["simulation.duration=10.05", "simulation.dt=0.05",
                                              "controller.options.step_budget=0"])

    def build():
        ctrl = MpcQpController(sc.config)
        ctrl.paths["banded"].compiled = False  # the numpy loop, which calls kernels.untangle
        return ctrl

    seen: list[Observation] = []
    rec = build()
    step = rec.step

    def recording(obs):
        seen.append(obs)
        return step(obs)

    rec.step = recording
    simulate(sc, rec)
    target = 200  # t = 10.0 s
    assert abs(seen[target].t - 10.0) < 1e-9
    ctrls = [build(), build()]
    for ctrl in ctrls:
        ctrl.reset(seen[0])
        for obs in seen[:target]:
            ctrl.step(obs)
    untangled, plain = ctrls
    calls = []
    real = kernels.untangle

    def counting(*args):
        dropped = real(*args)
        calls.append(dropped)
        return dropped

    monkeypatch.setattr(kernels, "untangle", counting)
    untangled.step(seen[target])
    assert any(calls)
    assert untangled.last_plan.status == "solved (banded KKT)"
    primal, stat, sign = kkt_violation(untangled.data, untangled._memory.primal, untangled.last_dual)
    assert primal <= 1e-7 and stat <= 1e-8 and sign <= 1e-9
    monkeypatch.setattr(kernels, "untangle", lambda *args: False)
    plain.step(seen[target])
    assert plain.last_plan.status != "solved (banded KKT)" and plain.last_plan.ok
    np.testing.assert_allclose(plain.last_plan.jerk, untangled.last_plan.jerk, rtol=0, atol=1e-6)


def test_a_cycle_of_updates_ends_the_step_in_both_loops():
    # us06 at dt = 0.05 with room for 31 candidates: some steps' updates return to a set tried
    # before (measured over the whole cycle: 10 steps, 5 of them at t = 113.0-113.35 s), which
    # would then repeat forever. Those end at once, in the compiled loop and the numpy one
    # alike (the same counts and the same closed loop). (At the default banded_iter = 6 no
    # step of us06 gets that far.)
    pytest.importorskip("numba")
    results = []
    for compiled in (True, False):
        sc = load_scenario(shipped_path("us06"), ["simulation.duration=114", "simulation.dt=0.05",
                                                  "controller.options.step_budget=0",
                                                  "controller.options.banded_iter=30",
                                                  # the steps' own guesses, as measured (the prepared
                                                  # ones start closer and cycle in no step counted)
                                                  "controller.options.prepare=false"])
        ctrl = MpcQpController(sc.config)
        banded = ctrl.paths["banded"]
        banded.compiled = compiled and banded.compiled
        tried = []
        solve = banded.try_solve

        def counting(step, solve=solve, banded=banded, tried=tried):
            sol = solve(step)
            tried.append((banded.tried, sol is not None))
            return sol

        banded.try_solve = counting
        results.append((simulate(sc, ctrl), banded.cycles, tried))
    (a, cycles_a, tried_a), (b, cycles_b, tried_b) = results
    # (Past ~8 candidates the two loops' rounding, LAPACK's solves against the kernel's, can
    # tip a row across ROW_TOL and the candidate counts part; the answers are the QP's optimum.)
    assert cycles_a > 0 and cycles_b > 0
    cap = 31
    assert max(t for t, _ in tried_a) <= cap and max(t for t, _ in tried_b) <= cap
    np.testing.assert_allclose(a.jerk_cmd, b.jerk_cmd, rtol=0, atol=1e-6)


def test_a_candidate_refactorised_from_the_last_set_is_the_fresh_one(monkeypatch):
    # With the grid and P of the last call, the compiled candidate loop's first LU starts from the
    # factors of the last call's set (from the first row in which the sets differ). Oracle: the
    # same call with no factors kept (a whole LU): every output, the LU buffers and the pivots,
    # bit for bit, on each such call of a stop-and-go run and of us06 at dt = 0.05.
    pytest.importorskip("numba")
    import inspect

    from mpc_acc.controllers.mpc_qp import kernels

    names = list(inspect.signature(kernels._candidates).parameters)
    at = {k: names.index(k) for k in ("ab", "reuse", "factored", "lower", "upper")}
    run = kernels.candidates
    checked = []

    def both(*args):
        if not args[at["reuse"]]:
            return run(*args)
        moved = bool(np.any((args[at["lower"]] | args[at["upper"]]) != args[at["factored"]]))
        fresh = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        fresh[at["reuse"]] = False
        fresh[at["ab"]] = np.full_like(fresh[at["ab"]], np.nan)  # nothing kept
        out_fresh = run(*fresh)
        out = run(*args)
        same = out == out_fresh and all(a.tobytes() == b.tobytes()
                                        for a, b in zip(args, fresh, strict=True) if isinstance(a, np.ndarray))
        checked.append((same, moved))
        return out

    monkeypatch.setattr(kernels, "candidates", both)
    for case in ("stop_and_go", "us06"):
        _run(case, True, compiled=True)
    assert all(same for same, _ in checked)
    assert sum(moved for _, moved in checked) >= 3  # first candidates that started from another set's factors
