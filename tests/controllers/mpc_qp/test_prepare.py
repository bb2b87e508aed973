"""mpc-qp's preparation of the next step between steps (``prepare``, MpcQpController.idle).

Oracles: the simulator's plant (the observation the preparation predicts is the one
that comes, where the leader keeps its acceleration over the step), the same runs
without the preparation (every step answers its own QP's optimum either way, so the
commands agree to the solvers' tolerance), and each step's status (the paths' counters
count the steps' answers only).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from qp_kkt import exact_first_jerk, exact_reference

from mpc_acc.catalog import shipped_path
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import make_controller
from mpc_acc.controllers.mpc_qp.solution import SolveStatus


def _run(scenario, *overrides, prepare=True):
    # No time budget: which path answers a step must not depend on the machine's load.
    sc = load_scenario(shipped_path(scenario), ["controller.options.step_budget=0",
                                                f"controller.options.prepare={str(prepare).lower()}",
                                                *overrides])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner = ctrl.inner
    statuses = []
    step = inner.step

    def recording(obs, step=step):
        cmd = step(obs)
        statuses.append(cmd.info["status"])
        return cmd

    inner.step = recording
    return simulate(sc, ctrl), inner, statuses


@pytest.mark.parametrize("scenario,overrides", [("us06", ("simulation.duration=150",)),
                                                ("leader_brake", ("leader.decel=4",))])
def test_prepared_runs_are_the_same_runs_with_fewer_interior_point_steps(scenario, overrides):
    # With and without the preparation each step answers its own QP's optimum: the closed loops
    # agree to the interior point's tolerance (steps it answered in one run are answered exactly
    # in the other), and the steps that reach the interior point are fewer (us06's first 150 s:
    # 22 -> 8; leader_brake at 4 m/s^2: 6 -> 1). (Not at 5 m/s^2 past 18 s: the follower stops
    # there, and the plant's standstill rule, a negative acceleration reset to zero when the speed
    # reaches zero within a step, turns a 1e-10 difference into a 0.03 m/s^3 one.)
    # prepare_maps off: the preparation's warm start alone (its maps answer steps the banded path
    # answered, within the certificate's tolerance: test_prepared_maps_answer_within_the_certificate).
    on, c_on, s_on = _run(scenario, *overrides, "controller.options.prepare_maps=false", prepare=True)
    off, c_off, s_off = _run(scenario, *overrides, prepare=False)
    # One preparation after each step and one of the first step, by reset().
    assert c_on.prepared == len(s_on) + 1 and c_off.prepared == 0 and c_on.prepare_failures == 0
    assert c_on.failures == c_off.failures == 0
    np.testing.assert_allclose(on.jerk_cmd, off.jerk_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(on.gap, off.gap, rtol=0, atol=1e-6)
    assert on.metrics["collisions"] == off.metrics["collisions"]
    ipm_on, ipm_off = s_on.count(SolveStatus.IPM), s_off.count(SolveStatus.IPM)
    assert ipm_off > 0 and ipm_on < ipm_off


def test_the_paths_count_the_steps_answers_only():
    # The preparation's solves leave the paths' counters as they were: each path's hits are the
    # steps it answered (from the steps' own statuses), and the interior point's iterations those
    # of the steps' solves.
    _, ctrl, statuses = _run("leader_brake", "leader.decel=5")
    count = Counter(statuses)
    assert ctrl.prepared > 0
    for name, status in (("parametric", SolveStatus.PARAMETRIC), ("closed_form", SolveStatus.CLOSED_FORM),
                         ("banded", SolveStatus.BANDED), ("banded_soft", SolveStatus.BANDED_SOFT),
                         ("ipm", SolveStatus.IPM)):
        assert ctrl.paths[name].hits == count[status], name
    assert count[SolveStatus.IPM] > 0 and ctrl.paths["ipm"].iterations >= count[SolveStatus.IPM]


def test_the_predicted_observation_is_the_one_that_comes():
    # Behind a leader braking at 8 m/s^2 (beyond the follower's -3 m/s^2: the shield brakes in
    # emergency on some steps, so the command that went out is not the controller's own): the
    # preparation's observation equals the plant's next one wherever the leader kept its
    # acceleration over the step and neither car stopped within it, with the jerk that went out.
    sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=8", "controller.options.step_budget=0"])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner = ctrl.inner
    predicted, seen = {}, {}
    plan, step = inner._solve, inner.step

    def preparing(t0, v0, a0, gap0, v_l, a_l, *rest, plan=plan):
        predicted[round(t0, 9)] = (v0, a0, gap0, v_l, a_l)
        return plan(t0, v0, a0, gap0, v_l, a_l, *rest)

    def stepping(obs, step=step):
        seen[round(obs.t, 9)] = (obs.v, obs.a, obs.gap, obs.v_l, obs.a_l)
        inner._solve = plan  # the step's own solve is not recorded
        try:
            return step(obs)
        finally:
            inner._solve = preparing

    inner.step = stepping
    inner._solve = preparing
    res = simulate(sc, ctrl)
    assert res.solver["shield_overrides"] + res.solver["emergencies"] > 0
    dt = sc.config.dt
    compared = 0
    for t, p in predicted.items():
        before = seen.get(round(t - dt, 9))
        now = seen.get(t)
        if before is None or now is None:
            continue
        # The leader kept its acceleration and both cars still move at the end of the step.
        if before[4] != now[4] or now[3] <= 0.0 or now[0] <= 0.0:
            continue
        np.testing.assert_allclose(p, now, rtol=0, atol=1e-9)
        compared += 1
    assert compared > 20


def test_a_failed_preparation_leaves_the_next_step_to_its_own_solve(monkeypatch):
    # A preparation that raises is dropped: the steps still answer their QPs (the same run as
    # without the preparation, bit for bit: nothing of the failed solve is kept).
    off, _, _ = _run("stop_and_go", "simulation.duration=30", prepare=False)
    sc = load_scenario(shipped_path("stop_and_go"), ["simulation.duration=30", "controller.options.step_budget=0"])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner = ctrl.inner
    plan = inner._solve
    calls = {"prepare": 0}

    def failing_solve_ahead(*args, inner=inner):
        # Every preparation: idle()'s of the next steps and reset()'s of the first.
        calls["prepare"] += 1

        def broken(*args, **kw):
            raise FloatingPointError("injected")

        inner._solve = inner._steady = broken  # the chain and the steady lane alike
        try:
            type(inner)._solve_ahead(inner, *args)
        finally:
            inner._solve = plan
            del inner._steady

    monkeypatch.setattr(inner, "_solve_ahead", failing_solve_ahead)
    res = simulate(sc, ctrl)
    assert calls["prepare"] > 0 and inner.prepared == 0 and inner.prepare_failures == calls["prepare"]
    assert inner.failures == 0
    np.testing.assert_array_equal(res.jerk_cmd, off.jerk_cmd)
    assert math.isfinite(float(np.sum(res.jerk_cmd)))


def test_a_prepared_interior_point_answer_leaves_its_exact_set(monkeypatch):
    # Behind a leader braking at 8 m/s^2 the predicted QP is the next one (constant deceleration,
    # the plant is the model). When only the interior point answers it, the preparation hands the
    # active set its dual shows to the soft path's exact solve (PREPARE_POLISH_TRIES candidates):
    # the next step then starts from that exact set. Oracle: the same run without that solve
    # (tries = 0): the same closed loop to rounding, fewer interior-point steps (12 -> 6).
    from mpc_acc.controllers.mpc_qp import controller as mpc_qp_controller

    with_set, c_with, s_with = _run("leader_brake", "leader.decel=8")
    monkeypatch.setattr(mpc_qp_controller, "PREPARE_POLISH_TRIES", 0)
    without, c_without, s_without = _run("leader_brake", "leader.decel=8")
    np.testing.assert_allclose(with_set.jerk_cmd, without.jerk_cmd, rtol=0, atol=1e-9)
    assert c_with.failures == c_without.failures == 0
    assert 0 < s_with.count(SolveStatus.IPM) < s_without.count(SolveStatus.IPM)


def test_a_step_whose_prepared_qp_no_exact_solve_found_goes_to_the_interior_point():
    # Behind a leader braking at 10 m/s^2 (outside the envelope) only the interior point answers
    # most prepared QPs, and the exact solve of the set it shows fails too. The next step then
    # skips the banded paths' candidates, which the prepared QP already failed, and the interior
    # point warm-starts from the prepared answer. Oracle: the same run with the skip undone
    # (SolutionMemory.hard_at cleared after each preparation): the same commands bit for bit,
    # with more banded candidates. ipm_certify off: the skip alone (the prepared answers' test,
    # which those steps also get, is test_certified_prepared_answers_are_the_steps_optima).
    runs = []
    for skip in (True, False):
        sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=10", "controller.options.step_budget=0",
                                                          "controller.options.ipm_certify=false"])
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        inner = ctrl.inner
        if not skip:
            prepare = inner._prepare

            def undone(*args, prepare=prepare, inner=inner):
                prepare(*args)
                inner._memory.hard_at = math.nan

            inner._prepare = undone
        step = inner.step
        seen = {"skipped": 0, "candidates": 0}

        def counting(obs, step=step, inner=inner, seen=seen):
            hard = abs(obs.t - inner._memory.hard_at) < 1e-9
            cmd = step(obs)
            seen["skipped"] += hard and inner.paths["banded"].tried == 0
            seen["candidates"] += inner.paths["banded"].tried
            return cmd

        inner.step = counting
        runs.append((simulate(sc, ctrl), seen))
    (a, sa), (b, sb) = runs
    np.testing.assert_array_equal(a.jerk_cmd, b.jerk_cmd)
    assert sa["skipped"] > 5 and sb["skipped"] == 0
    assert sa["candidates"] + sa["skipped"] <= sb["candidates"]


def test_prepared_maps_answer_within_the_certificate():
    # prepare_maps builds the map of each prepared banded answer at once, so the next step, whose
    # QP the preparation predicted, is answered by it: more parametric steps behind the braking
    # leader. Each answer is still its own QP's optimum within the certificate's row tolerance
    # (ROW_TOL = 1e-7): every step's first jerk against the exact optimum of the same QP (an
    # independent solver at 1e-12), as close as the banded paths' answers are without the maps
    # (2e-6 measured on this run, 4e-6 on us06).
    pytest.importorskip("clarabel")
    runs = {}
    for maps in (True, False):
        sc = load_scenario(shipped_path("leader_brake"), ["simulation.duration=20", "controller.options.step_budget=0",
                                                          f"controller.options.prepare_maps={str(maps).lower()}"])
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        inner, rec = ctrl.inner, []
        step = inner.step

        def recording(obs, step=step, inner=inner, rec=rec):
            cmd = step(obs)
            rec.append((obs, cmd.info["t_rem"], float(inner.last_plan.jerk[0]), cmd.info["status"]))
            return cmd

        inner.step = recording
        runs[maps] = (simulate(sc, ctrl), rec)
    (on, rec_on), (off, rec_off) = runs[True], runs[False]
    hits = [sum(r[3] == SolveStatus.PARAMETRIC for r in rec) for rec in (rec_on, rec_off)]
    assert hits[0] > hits[1] + 20
    ref = exact_reference(sc.config_for("mpc-qp"))
    errors = [abs(j - exact_first_jerk(ref, obs, t_rem)) for obs, t_rem, j, _ in rec_on]
    assert max(errors) <= 1e-5
    for key in ("min_gap", "rms_jerk"):
        assert abs(on.metrics[key] - off.metrics[key]) <= 1e-3
    assert on.metrics["collisions"] == off.metrics["collisions"]


def test_certified_prepared_answers_are_the_steps_optima():
    # Behind a leader braking at 10 m/s^2 the interior point answers the emergency's steps; the
    # leader keeps its acceleration and the plant is the planning model, so each observation is
    # the predicted one and the prepared answer already passes the method's stopping test on the
    # step's actual QP (ipm_certify): no iteration. Oracles: an exact solve of each such step's QP
    # (Clarabel at 1e-12: the first jerk within the interior point's tolerance) and the same run
    # with ipm_certify off (warm solves instead: the closed loop within 1e-6, more iterations).
    pytest.importorskip("clarabel")
    on, c_on, s_on = _run("leader_brake", "leader.decel=10", "simulation.duration=12")
    off, c_off, s_off = _run("leader_brake", "leader.decel=10", "simulation.duration=12",
                             "controller.options.ipm_certify=false")
    ip_on, ip_off = c_on.paths["ipm"], c_off.paths["ipm"]
    assert ip_off.certified == 0 and ip_on.certified >= 15, ip_on.certified
    # What simulate reports (through the shield): the path's count.
    assert on.solver["ipm_certified"] == ip_on.certified and off.solver["ipm_certified"] == 0
    assert ip_on.hits == ip_off.hits and ip_on.iterations < ip_off.iterations / 3
    assert s_on == s_off
    np.testing.assert_allclose(on.jerk_cmd, off.jerk_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(on.gap, off.gap, rtol=0, atol=1e-6)
    # Each certified step's first jerk against the exact optimum of its QP.
    sc = load_scenario(shipped_path("leader_brake"), ["leader.decel=10", "simulation.duration=12",
                                                      "controller.options.step_budget=0"])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner, rec = ctrl.inner, []
    step = inner.step

    def recording(obs):
        before = inner.paths["ipm"].certified
        cmd = step(obs)
        if inner.paths["ipm"].certified > before:
            rec.append((obs, cmd.info["t_rem"], float(inner.last_plan.jerk[0])))
        return cmd

    inner.step = recording
    simulate(sc, ctrl)
    assert len(rec) == ip_on.certified
    ref = exact_reference(sc.config_for("mpc-qp"))
    errors = [abs(j - exact_first_jerk(ref, obs, t_rem)) for obs, t_rem, j in rec]
    assert max(errors) <= 1e-6, max(errors)


@pytest.mark.parametrize("obs0,same_path", [((0.0, 15.0, 0.0, 27.0, 15.0, 0.0), True),  # following: banded
                                             ((0.0, 22.0, 0.0, 80.0, 15.0, 0.0), True),  # approach: closed form
                                             ((0.0, 20.0, 0.3, math.inf, 0.0, 0.0), False)])  # free cruise
def test_reset_prepares_the_first_step_from_the_first_observation(obs0, same_path):
    # reset() solves the first observation's QP as idle() prepares the later steps. Oracle: the
    # same controller without that preparation. The first step answers the same optimum (the
    # plans agree to the interior point's tolerance; following and approaching, by the same path
    # with the same hits) and finds its horizon's grid built (without the preparation it builds
    # it). Free cruise: without it the first step has no active set to guess and goes to the
    # interior point; with it, the preparation's exact solve of the set that answer shows gives
    # the step its exact answer by the banded path.
    from mpc_acc.controllers.base import Observation
    from mpc_acc.controllers.mpc_qp.controller import PATH_COUNTERS

    sc = load_scenario(shipped_path("leader_brake"), ["controller.options.step_budget=0"])
    obs = Observation(*obs0)
    runs = {}
    for prepared in (True, False):
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp")).inner
        if not prepared:
            ctrl._prepare_first = lambda obs: None
        ctrl.reset(obs)
        assert ctrl.prepared == int(prepared) and ctrl.prepare_failures == 0
        hits = {n: p.hits for n, p in ctrl.paths.items()}
        grids = set(ctrl.data._grid_cache)
        cmd = ctrl.step(obs)
        new_grids = set(ctrl.data._grid_cache) - grids
        runs[prepared] = cmd, ctrl.last_plan, {n: p.hits - hits[n] for n, p in ctrl.paths.items()}, new_grids
    assert "hits" in PATH_COUNTERS
    (c1, p1, h1, g1), (c0, p0, h0, g0) = runs[True], runs[False]
    assert c1.solver_ok and c0.solver_ok and sum(h1.values()) == sum(h0.values()) == 1
    assert (c1.info["status"] == c0.info["status"] and h1 == h0) == same_path
    for k in ("gap", "v", "a", "jerk"):
        np.testing.assert_allclose(getattr(p1, k), getattr(p0, k), rtol=0, atol=1e-9 if same_path else 1e-6,
                                   err_msg=k)
    assert not g1 and g0


def test_a_first_observation_without_a_follower_state_is_not_prepared():
    # Nothing to plan from: reset() leaves the first step to start cold, and it falls back.
    from mpc_acc.controllers.base import Observation

    sc = load_scenario(shipped_path("leader_brake"), ["controller.options.step_budget=0"])
    ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp")).inner
    obs = Observation(0.0, math.nan, 0.0, 30.0, 15.0, 0.0)
    ctrl.reset(obs)
    assert ctrl.prepared == 0 and ctrl.prepare_failures == 0
    cmd = ctrl.step(obs)
    assert cmd.fallback and math.isfinite(cmd.jerk)


@pytest.mark.parametrize("scenario,overrides,option", [("leader_brake", ("leader.decel=10",), "miss_accel"),
                                                       ("cut_in", (), "miss_gap")])
def test_a_step_that_missed_its_prediction_goes_to_the_interior_point_at_once(scenario, overrides, option):
    # The leader braking at 10 m/s^2 from a constant speed (a_l 0 predicted, -10 observed), or a car
    # cutting in (the gap shorter by metres): the banded paths' guesses from the prepared answer
    # failed there (measured: 1-2 candidates and 2 soft factorisations, 0.3-0.4 ms, before the
    # interior point answered). With miss_accel / miss_gap the step goes to the interior point
    # without them. Oracle: the same run with the threshold out of reach: the same commands bit for
    # bit (the interior point starts from the same point), and there the banded paths did try.
    def run(threshold):
        sc = load_scenario(shipped_path(scenario), ["controller.options.step_budget=0",
                                                    f"controller.options.{option}={threshold}", *overrides])
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        inner = ctrl.inner
        banded, soft = inner.paths["banded"], inner.paths["banded_soft"]
        tried = []
        step = inner.step

        def recording(obs, step=step):
            made = soft.factorisations
            cmd = step(obs)
            tried.append((cmd.info["status"], banded.tried, soft.factorisations - made))
            return cmd

        inner.step = recording
        return simulate(sc, ctrl), tried

    (on, t_on), (off, t_off) = run(3.0 if option == "miss_accel" else 1.0), run(1e9)
    np.testing.assert_array_equal(on.jerk_cmd, off.jerk_cmd)
    assert [s for s, _, _ in t_on] == [s for s, _, _ in t_off]
    # The steps where the threshold sent the step on: interior-point steps with no candidate in
    # this run and some in the other.
    skipped = [k for k, ((s, b1, f1), (_, b0, f0)) in enumerate(zip(t_on, t_off, strict=True))
               if s == SolveStatus.IPM and b1 + f1 == 0 and b0 + f0 > 0]
    assert len(skipped) >= 1
    k = skipped[0]
    if option == "miss_accel":
        assert abs(on.a_l[k] - on.a_l[k - 1]) > 3.0
    else:
        assert on.gap[k] < on.gap[k - 1] - 1.0


@pytest.mark.parametrize("scenario,overrides", [("us06", ("simulation.dt=0.05", "simulation.duration=120")),
                                                ("us06", ("simulation.duration=300",))])
def test_the_prepared_arrival_horizon_is_the_one_the_step_asks_for(scenario, overrides):
    # The preparation plans for t + dt, the simulator observes at (k + 1) dt: the two arrival
    # horizons t_arrival - t differ by a rounding, and the horizon's length keys its grid (and
    # everything built on it). Rounded to T_QUANTUM, the step finds the grid prepared for it:
    # no step of these approaches builds a grid (before: 768 steps of us06 at dt = 0.05). Oracle
    # without the rounding: the same run, whose steps did build grids within 1e-9 s of one in the
    # cache, with the same metrics to 1e-6.
    from mpc_acc.controllers.mpc_qp import data as data_mod

    builds = {}
    results = {}
    for quantum in (data_mod.T_QUANTUM, None):
        sc = load_scenario(shipped_path(scenario), ["controller.options.step_budget=0", *overrides])
        ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        data = ctrl.inner.data
        grid = data.grid
        in_step = [False]
        near = []

        def counting(T_h, grid=grid, data=data, in_step=in_step, near=near):
            if in_step[0]:
                near.append(any(abs(k - T_h) < 1e-9 for k in data._grid_cache))
            return grid(T_h)

        data.grid = counting
        step = ctrl.step

        def stepping(obs, step=step, in_step=in_step):
            in_step[0] = True
            try:
                return step(obs)
            finally:
                in_step[0] = False

        ctrl.step = stepping
        old = data_mod.T_QUANTUM
        if quantum is None:
            data_mod.T_QUANTUM = 1e-300  # round(x / q) * q is x to an ulp: no rounding at 1e-9 s
        try:
            results[quantum] = simulate(sc, ctrl)
        finally:
            data_mod.T_QUANTUM = old
        builds[quantum] = near
    assert builds[data_mod.T_QUANTUM] == []
    assert sum(builds[None]) > 10  # the mismatch this guards against: grids built next to their twin
    a, b = results[data_mod.T_QUANTUM].metrics, results[None].metrics
    for k in ("min_gap", "rms_jerk"):
        assert a[k] == pytest.approx(b[k], abs=1e-6), k
