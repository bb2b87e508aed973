"""Tests of the minimum-jerk NLP MPC against the closed-form quintic and the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.approach.closed_form import evaluate, quintic_coefficients, solve_closed_form
from mpc_acc.approach.problem import Approach
from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_nlp import MpcNlpController, MpcNlpOptions, NlpStatus, NlpWeights
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES
from problems import PAPER

OBS0 = Observation(t=0.0, v=20.0, a=0.0, gap=200.0, v_l=10.0, a_l=0.0)


def _ctrl(profile: str = "none", **kw) -> MpcNlpController:
    kw.setdefault("detection_range", 250.0)
    return MpcNlpController(ControllerConfig(limits=PROFILES[profile], **kw))


@pytest.fixture(scope="module")
def free_ctrl() -> MpcNlpController:
    # N equal stages: the grid the O(h^2) error analysis of _pwc_error is derived for.
    return _ctrl("none", options={"uniform_stages": True})


def _pwc_error(coeffs: np.ndarray, T: float, h: float, t: np.ndarray):
    """Leading-order error (x, v, a) of the piecewise-constant-jerk optimum at the stage ends.

    Derivation. The discrete problem minimises sum u_k^2 h subject to the exact
    terminal state, which is linear in u with gradients int_stage g_i, where
    g_i in {(T-s)^2/2, T-s, 1}. KKT gives u_k = stage mean of a quadratic q
    (u = P_h q, P_h the L2 projection on piecewise constants). For a quadratic
    q, on a stage with midpoint t_m: int (s - t_m) q ds = q'(t_m) h^3/12
    exactly, so at the stage ends (with k = h^2/12)
        a_h = a_q,   v_h = v_q + k (q(t) - q(0)),
        x_h = x_q + k (a_q(t) - a_0 - t q(0)) + O(h^4).
    Meeting the terminal state forces q = j* + r with r the quadratic-jerk
    (quintic) correction from rest that ends at (-k (a*(T) - a_0 - T j*(0)),
    -k (j*(T) - j*(0)), 0). Hence the plan minus the quintic is, to O(h^4),
    e_x = x_r + k (a* - a_0 - t j*(0)), e_v = v_r + k (j* - j*(0)), e_a = a_r:
    O(h^2) with the constants computed here from the closed form itself.
    """
    k = h * h / 12.0
    _, _, a, j = evaluate(coeffs, t)
    _, _, aT, jT = evaluate(coeffs, T)
    cr = quintic_coefficients(0.0, 0.0, -k * (aT - a[0] - T * j[0]), -k * (jT - j[0]), 0.0, T)
    xr, vr, ar, _ = evaluate(cr, t)
    return xr + k * (a - a[0] - t * j[0]), vr + k * (j - j[0]), ar


def test_first_plan_matches_closed_form_quintic(free_ctrl: MpcNlpController) -> None:
    plan = free_ctrl.plan(OBS0)
    assert plan.success, plan.status
    N = free_ctrl.config.horizon
    tf = PAPER.tf
    assert tf == pytest.approx(43.5528, abs=1e-4)
    assert plan.h == pytest.approx(tf / N, rel=1e-12)
    assert plan.t[-1] == pytest.approx(tf, rel=1e-12)
    cf = solve_closed_form(PAPER, t=plan.t)
    tr = cf.trajectory
    ex, ev, ea = _pwc_error(cf.coeffs, tf, plan.h, plan.t)
    err_gap = plan.gap - (tr.x_l - tr.x)
    err_v = plan.v - tr.v
    err_a = plan.a - tr.a
    # Tolerance: the derived O(h^2) error bound (+25 %) plus the terminal-penalty
    # and solver error (~1e-6 here, asserted separately below).
    for err, pred, slack in ((err_gap, -ex, 1e-4), (err_v, ev, 1e-5), (err_a, ea, 1e-5)):
        assert np.max(np.abs(err)) <= 1.25 * np.max(np.abs(pred)) + slack
        # The error is the predicted O(h^2) term up to O(h^4) and solver error.
        assert np.max(np.abs(err - pred)) <= 0.05 * np.max(np.abs(pred)) + slack
    # The jerk is the stage mean of the quadratic jerk to O(h^2).
    mid = plan.t[:-1] + 0.5 * plan.h
    _, _, _, jm = evaluate(cf.coeffs, mid)
    assert np.max(np.abs(plan.jerk - jm)) <= 0.02 * np.max(np.abs(jm))
    # Terminal target met (large terminal weights).
    assert plan.gap[-1] - plan.headway[-1] == pytest.approx(0.0, abs=1e-4)
    assert plan.v[-1] == pytest.approx(10.0, abs=1e-4)
    assert plan.a[-1] == pytest.approx(0.0, abs=1e-4)


def test_radau_collocation_gives_the_same_plan(free_ctrl: MpcNlpController) -> None:
    radau = _ctrl("none", options={"transcription": "radau", "uniform_stages": True})
    p1, p2 = free_ctrl.plan(OBS0), radau.plan(OBS0)
    assert p1.success and p2.success
    np.testing.assert_allclose(p2.gap, p1.gap, atol=1e-5)
    np.testing.assert_allclose(p2.jerk, p1.jerk, atol=1e-7)


def _closed_loop(ctrl: MpcNlpController, v: float, gap: float, v_l: float, T: float, dt: float = 0.1):
    """Exact triple-integrator closed loop behind a constant-speed leader."""
    x, a, xl = 0.0, 0.0, gap
    ctrl.reset(Observation(0.0, v, a, gap, v_l, 0.0))
    rows, cmds = [], []
    for i in range(round(T / dt)):
        t = i * dt
        obs = Observation(t, v, a, xl - x, v_l, 0.0)
        cmd = ctrl.step(obs)
        rows.append((t, xl - x, v, a))
        cmds.append(cmd)
        u = cmd.jerk
        assert u is not None and math.isfinite(u)
        x += v * dt + 0.5 * a * dt * dt + u * dt**3 / 6.0
        v += a * dt + 0.5 * u * dt * dt
        a += u * dt
        xl += v_l * dt
    return np.array(rows), cmds


@pytest.mark.parametrize("uniform", [False, True])
def test_closed_loop_follows_quintic(uniform: bool) -> None:
    # Default grid (first stage = dt, u_0 applied as planned) and N equal stages
    # (interpolated jerk readout): both must track the closed form.
    free_ctrl = _ctrl("none", options={"uniform_stages": uniform})
    rows, cmds = _closed_loop(free_ctrl, 20.0, 200.0, 10.0, T=10.0)
    t = rows[:, 0]
    tr = solve_closed_form(PAPER, t=t).trajectory
    assert free_ctrl.failures == 0 and free_ctrl.fallbacks == 0
    assert np.max(np.abs(rows[:, 1] - (tr.x_l - tr.x))) < 0.1
    assert np.max(np.abs(rows[:, 2] - tr.v)) < 0.02
    for c in cmds:
        assert c.solver_ok and not c.fallback and c.mode == "follow"
        assert c.info["t_arrival"] == pytest.approx(PAPER.tf, rel=1e-12)
        assert c.info["solve_time_s"] > 0.0 and c.info["iterations"] >= 0
        assert isinstance(c.info["status"], str)


def test_hard_approach_respects_jis_limits() -> None:
    ctrl = _ctrl("jis-d0801")
    obs = Observation(t=0.0, v=30.0, a=0.0, gap=70.0, v_l=15.0, a_l=0.0)
    plan = ctrl.plan(obs)
    assert plan.success, plan.status
    lim = PROFILES["jis-d0801"]
    ap = Approach(v_f0=30.0, a_f0=0.0, gap0=70.0, v_l0=15.0, a_l0=0.0, P=6.0, tau_d=1.0, p=2.367)
    # The limits must bind, otherwise the test proves nothing.
    assert solve_closed_form(ap).summary()["min_accel"] < lim.a_min
    assert np.max(np.abs(plan.jerk)) <= 2.5 + 1e-6
    assert np.min(plan.a) >= -3.0 - 1e-6 and np.max(plan.a) <= 2.0 + 1e-6
    assert np.max(np.abs(plan.jerk)) > 2.5 - 1e-3  # the jerk limit is active
    rows, cmds = _closed_loop(ctrl, 30.0, 70.0, 15.0, T=3.0)
    assert all(abs(c.jerk) <= 2.5 + 1e-9 for c in cmds)
    assert np.min(rows[:, 3]) >= -3.0 - 1e-6 and np.max(rows[:, 3]) <= 2.0 + 1e-6


def test_terminal_gap_uses_exact_headway() -> None:
    ctrl = _ctrl("none", d=5.0, d_l=7.0)
    plan = ctrl.plan(OBS0)
    assert plan.success, plan.status
    cfg = ctrl.config
    vN, vlN = plan.v[-1], plan.v_l[-1]
    S_exact = cfg.P + cfg.tau_d * vN + vN**2 / (2 * cfg.d) - vlN**2 / (2 * cfg.d_l)
    assert plan.gap[-1] == pytest.approx(S_exact, abs=1e-3)
    # A headway linearised about the initial speed would be off by metres.
    v0 = OBS0.v
    S_lin = cfg.headway(v0, vlN) + (cfg.tau_d + v0 / cfg.d) * (vN - v0)
    assert abs(S_lin - S_exact) > 5.0
    # And the whole plan is the d != d_l closed form (Eq. 14 with Eq. 12's speed terms).
    ap = Approach(v_f0=20.0, a_f0=0.0, gap0=200.0, v_l0=10.0, a_l0=0.0, P=6.0, tau_d=1.0, d=5.0, d_l=7.0,
                  p=2.367)
    assert plan.t[-1] == pytest.approx(ap.tf, rel=1e-12)
    tr = solve_closed_form(ap, t=plan.t).trajectory
    assert np.max(np.abs(plan.gap - (tr.x_l - tr.x))) < 0.05


def test_leader_prediction_stops_at_zero() -> None:
    # mpc-nlp's prediction: positions from the follower's (x0 = gap), no acceleration cap.
    x, v, a = leader_prediction(4.0, -2.0, np.array([0.0, 1.0, 2.0, 5.0]), x0=10.0)
    np.testing.assert_allclose(v, [4.0, 2.0, 0.0, 0.0])
    np.testing.assert_allclose(a, [-2.0, -2.0, 0.0, 0.0])
    np.testing.assert_allclose(x, [10.0, 13.0, 14.0, 14.0])


def test_leader_stop_on_a_summed_stage_end_counts_as_stopped() -> None:
    # Ten 0.1 s stages sum to 0.9999999999999999 s, just below a 1 s stop: that stage end
    # must read "stopped" (v = a = 0), as in mpc-qp's prediction and do-mpc's reference,
    # not "still braking at v = 0" (a = a_l), whatever way the sum rounded.
    tk = np.concatenate(([0.0], np.cumsum(np.full(10, 0.1))))
    assert tk[-1] < 1.0
    x, v, a = leader_prediction(2.0, -2.0, tk, x0=0.0)
    assert v[-1] == 0.0 and a[-1] == 0.0 and a[-2] == -2.0
    xq, vq, aq = leader_prediction(2.0, -2.0, tk, t_accel=3.0)  # mpc-qp's
    np.testing.assert_array_equal(a, aq)
    np.testing.assert_allclose(v, vq, atol=1e-15)
    np.testing.assert_allclose(x, xq, atol=1e-15)


def test_regulation_and_cruise_are_defined() -> None:
    ctrl = _ctrl("jis-d0801", detection_range=150.0)
    # Leader faster (dv <= 0): no reaching time, pure regulation with T_rem = 0.
    p = ctrl.plan(Observation(0.0, 10.0, 0.0, 30.0, 15.0, 0.0))
    assert p.success and p.t_rem == 0.0
    assert p.h == pytest.approx(ctrl.config.dt)
    assert np.all(np.isfinite(p.jerk))
    # No leader: cruise towards v_set within the limits.
    p = ctrl.plan(Observation(0.0, 20.0, 0.0, math.inf, 0.0, 0.0))
    assert p.success and p.mode == "cruise"
    assert p.jerk[0] == pytest.approx(2.5, abs=1e-5)


class _Broken:
    def __init__(self, mode: str) -> None:
        self.mode = mode

    def __call__(self, **kw):
        if self.mode == "raise":
            raise RuntimeError("solver exploded")
        n = np.asarray(kw["x0"]).size
        return {"x": np.full(n, np.nan), "f": np.nan, "lam_x": np.zeros(n), "lam_g": np.zeros(len(kw["lbg"]))}

    def stats(self):
        return {"return_status": "Invalid_Number_Detected", "success": self.mode == "nan-but-ok", "iter_count": 3}


@pytest.mark.parametrize("mode", ["raise", "fail", "nan-but-ok"])
def test_solver_failure_falls_back(monkeypatch: pytest.MonkeyPatch, mode: str) -> None:
    ctrl = _ctrl("jis-d0801")
    obs = Observation(0.0, 30.0, 0.0, 40.0, 15.0, 0.0)  # closer than the target headway
    ctrl.reset(obs)
    monkeypatch.setattr(ctrl.nlp, "solver_cold", _Broken(mode))
    monkeypatch.setattr(ctrl.nlp, "solver_warm", _Broken(mode))
    cmd = ctrl.step(obs)
    assert cmd.fallback and not cmd.solver_ok and cmd.mode == "fallback"
    assert cmd.jerk is not None and math.isfinite(cmd.jerk)
    # No previous plan: the braking law, towards a_min at the jerk limit.
    assert cmd.jerk == pytest.approx(-2.5)
    assert ctrl.failures == 1 and ctrl.fallbacks == 1
    assert cmd.info["fallback_kind"] == "braking_law"


def test_fallback_uses_previous_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    ctrl = _ctrl("none")
    ctrl.reset(OBS0)
    first = ctrl.step(OBS0)
    assert first.solver_ok
    plan = ctrl.last_plan
    assert plan is not None
    monkeypatch.setattr(ctrl.nlp, "solver_warm", _Broken("raise"))
    monkeypatch.setattr(ctrl.nlp, "solver_cold", _Broken("raise"))
    obs = Observation(0.1, 20.0, 0.0, 199.0, 10.0, 0.0)
    cmd = ctrl.step(obs)
    assert cmd.fallback and cmd.info["fallback_kind"] == "previous_plan"
    # The first stage is one control step, so one step on the previous plan is in its stage 1.
    assert plan.t[1] == pytest.approx(0.1, abs=1e-12)
    assert cmd.jerk == pytest.approx(plan.jerk[1])
    assert ctrl.fallbacks == 1 and cmd.jerk is not None and math.isfinite(cmd.jerk)


def test_missing_leader_is_held_then_cautious_cruise() -> None:
    ctrl = _ctrl("jis-d0801", options={"hold_steps": 2})
    obs = Observation(0.0, 20.0, 0.0, 100.0, 15.0, 0.0)
    ctrl.reset(obs)
    ctrl.step(obs)
    kinds = []
    for i in range(1, 5):
        c = ctrl.step(Observation(0.1 * i, 20.0, 0.0, math.nan, math.nan, math.nan))
        assert c.jerk is not None and math.isfinite(c.jerk)
        kinds.append(c.info.get("leader"))
    assert kinds == ["held", "held", "lost", "lost"]
    assert ctrl.step(obs).info["leader"] == "leader"  # the common labels (LeaderStatus)


def test_held_leader_beyond_the_range_is_lost() -> None:
    # The leader 5 m/s faster at 148 m: held, it is predicted beyond the 150 m range at
    # t = 0.5 s. mpc-nlp counts that as lost (cautious cruise), mpc-qp as free.
    ctrl = _ctrl("jis-d0801", detection_range=150.0, options={"hold_steps": 10})
    obs = Observation(0.0, 15.0, 0.0, 148.0, 20.0, 0.0)
    ctrl.reset(obs)
    ctrl.step(obs)
    cmds = [ctrl.step(Observation(0.1 * i, 15.0, 0.0, math.nan, math.nan, math.nan)) for i in range(1, 6)]
    assert [c.info["leader"] for c in cmds] == ["held"] * 4 + ["lost"]
    assert cmds[-1].mode == "cruise" and ctrl.t_arrival is None


def test_a_step_without_own_state_is_no_missing_step_of_the_leader() -> None:
    ctrl = _ctrl("jis-d0801", options={"hold_steps": 2})
    obs = Observation(0.0, 15.0, 0.0, 100.0, 15.0, 0.0)
    ctrl.reset(obs)
    ctrl.step(obs)
    bad = ctrl.step(Observation(0.1, math.nan, 0.0, math.nan, math.nan, math.nan))
    assert bad.fallback and "leader" not in bad.info
    cmds = [ctrl.step(Observation(0.1 * i, 15.0, 0.0, math.nan, math.nan, math.nan)) for i in range(2, 5)]
    assert [c.info["leader"] for c in cmds] == ["held", "held", "lost"]


# -- closed-loop regressions ------------------------------------------------------


def test_leader_brake_closed_loop_keeps_a_gap(problems_dir) -> None:
    """Shortened leader_brake (the leader brakes at 3 m/s^2 to a stop at t = 5 s).

    Regression: the plan used to engage a ~110 s approach on numerical noise in
    steady following, ignore the gap until then and collide at 13.9 s; the
    fix also caught 42 max_iter failures whose previous-plan fallback coasted.
    Oracle: the leader stops 66.7 m on; the follower, 26 m behind at 20 m/s,
    needs 66.7 m plus ~12 m for its jerk-limited ramp to -3 m/s^2, so only a
    plan that brakes within about a second keeps a positive gap within the limits.
    """
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate

    sc = load_scenario(problems_dir / "leader_brake.toml", ["controller.name=mpc-nlp", "simulation.duration=15"])
    # The bare controller, not the registry's safety-shielded one: the shield would hide the bug.
    res = simulate(sc, MpcNlpController(sc.config))
    m, s = res.metrics, res.solver
    assert not res.collision
    assert m["min_gap"] > 0.0
    assert m["limit_violations"]["commanded_accel"] == 0 and m["limit_violations"]["commanded_jerk"] == 0
    assert s["failures"] == 0 and s["fallbacks"] == 0
    # The time-gap limit (1 s) holds throughout, the controller imposes it with a margin.
    assert m["min_time_gap_settled"] >= 1.0
    # Stopped behind the stopped leader at about the standstill distance P.
    assert res.v[-1] < 0.1 and res.gap[-1] == pytest.approx(sc.config.P, abs=0.5)


def test_leader_faster_at_first_is_caught_up() -> None:
    """Leader at 15 m/s, follower at 10 m/s 30 m behind: the gap first grows.

    Regression: regulation with the fixed 1e5 terminal weights hit max_iter
    here and the braking-law fallback let the follower fall behind (final gap
    207 m on stop_and_go). Oracle: the target state of Eq. 12, gap =
    P + tau_d v_l = 21 m at v = v_l = 15 m/s.
    """
    ctrl = _ctrl("jis-d0801", detection_range=150.0)
    rows, cmds = _closed_loop(ctrl, 10.0, 30.0, 15.0, T=30.0)
    assert ctrl.failures == 0 and ctrl.fallbacks == 0
    assert all(c.solver_ok for c in cmds)
    S = ctrl.config.headway(15.0, 15.0)
    assert S == pytest.approx(21.0)
    assert rows[-1, 1] == pytest.approx(S, abs=0.05)
    assert rows[-1, 2] == pytest.approx(15.0, abs=0.01)
    # It caught up instead of falling behind: the gap peaks early and never exceeds 45 m.
    assert np.max(rows[:, 1]) < 45.0
    assert np.all(np.abs([c.jerk for c in cmds]) <= 2.5 + 1e-9)
    assert np.min(rows[:, 3]) >= -3.0 - 1e-9 and np.max(rows[:, 3]) <= 2.0 + 1e-9
    # Time gap above the limit from the start (gap / v >= 1 s).
    assert np.min(rows[:, 1] / rows[:, 2]) >= 1.0


def test_small_closing_speed_does_not_engage_a_long_approach() -> None:
    """dv = 0.1 m/s at 4 m excess gap: p L / dv = 95 s; below engage_dv it regulates."""
    ctrl = _ctrl("jis-d0801", detection_range=150.0)
    obs = Observation(0.0, 20.1, 0.0, 30.0, 20.0, 0.0)
    ctrl.reset(obs)
    cmd = ctrl.step(obs)
    assert cmd.solver_ok and cmd.info["t_rem"] == 0.0 and cmd.info["t_arrival"] is None
    # A clear approach (dv = 5 m/s) engages with tf = p L / dv, capped at t_arrival_max.
    obs = Observation(0.1, 25.0, 0.0, 130.0, 20.0, 0.0)
    cmd = ctrl.step(obs)
    L = 130.0 - ctrl.config.headway(20.0, 20.0)
    assert cmd.info["t_rem"] == pytest.approx(min(ctrl.config.p * L / 5.0, 60.0))


class _FailingWarm:
    """The warm instance reports max_iter; the cold retry is the real solver."""

    def __init__(self, real) -> None:
        self.real = real

    def __call__(self, **kw):
        return self.real(**kw)

    def stats(self):
        return {"return_status": NlpStatus.MAX_ITER.value, "success": False, "iter_count": 100}


def test_failed_warm_start_is_retried_cold(monkeypatch: pytest.MonkeyPatch) -> None:
    ctrl = _ctrl("none")
    ctrl.reset(OBS0)
    assert ctrl.step(OBS0).info["status"] == NlpStatus.SOLVED  # the first step is a cold start
    monkeypatch.setattr(ctrl.nlp, "solver_warm", _FailingWarm(ctrl.nlp.solver_warm))
    cmd = ctrl.step(Observation(0.1, 20.0, 0.0, 199.0, 10.0, 0.0))
    # A retry is not a failure; the status says what happened, in the string simulate counts.
    assert cmd.solver_ok and not cmd.fallback
    assert ctrl.retries == 1 and ctrl.failures == 0
    assert cmd.info["status"] == "Solve_Succeeded (cold retry after warm Maximum_Iterations_Exceeded)"
    assert cmd.info["status"] == NlpStatus.cold_retry(NlpStatus.SOLVED, NlpStatus.MAX_ITER)
    assert cmd.info["iterations"] > 100


# -- options ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("no_such", 1),  # unknown
        ("w_gap_typo", 5.0),
        ("banded", 0.5),  # an mpc-qp option: unknown for mpc-nlp
        ("banded", 0),
        ("tol", 0.0),  # tol in (0, 0.01)
        ("tol", 0.5),
        ("tol", math.nan),
        ("max_iter", 0),
        ("hold_steps", 2.5),
        ("warm_multipliers", 0.5),
        ("transcription", "trapezoidal"),
        ("jerk_output", "mean"),
        ("t_arrival_max", 0.0),
        ("engage_dv", -0.1),
        ("w_u", 0.0),
        ("ipopt", {"max_iter": True}),
        ("ipopt", 3),
        ("weights", {"stage": (1.0, 1.0, 1.0)}),
    ],
)
def test_options_refuse_unknown_keys_and_bad_values(key: str, value: object) -> None:
    with pytest.raises(ParameterError, match=f"controller.options.{key}") as exc:
        MpcNlpOptions.from_mapping({key: value}, owner="mpc-nlp")
    assert "\n" not in str(exc.value)
    with pytest.raises(ParameterError):
        _ctrl(options={key: value})


def test_options_convert_and_stay_immutable() -> None:
    o = MpcNlpOptions.from_mapping({"hold_steps": 3.0, "uniform_stages": 1, "tol": 1e-6, "w_u": 2,
                                    "ipopt": {"linear_solver": "mumps"}, "shield": False},
                                   owner="mpc-nlp")
    assert o.hold_steps == 3 and isinstance(o.hold_steps, int)
    assert o.uniform_stages is True and o.w_u == 2.0 and isinstance(o.w_u, float)
    assert o.ipopt == (("linear_solver", "mumps"),) and o.ipopt_options == {"linear_solver": "mumps"}
    hash(o)  # every field is immutable
    with pytest.raises(AttributeError):
        o.tol = 1e-3  # type: ignore[misc]
    assert {name for name, *_ in MpcNlpOptions.describe()} >= {"w_u", "w_gap", "w_v", "w_a", "tol", "ipopt"}
    assert all(doc for *_, doc in MpcNlpOptions.describe())


def test_nlp_weights_are_the_flat_options() -> None:
    w = NlpWeights(regulation_gain=10.0, stage=(2.0, 3.0, 4.0), slack=(1.0, 1.0), vset_slack=(5.0, 6.0))
    o = MpcNlpOptions.from_mapping({"weights": w, "tol": 1e-6}, owner="mpc-nlp")
    assert (o.terminal_gain_reg, o.w_gap, o.w_v, o.w_a, o.slack_lin, o.vset_slack_quad) == (10.0, 2, 3, 4, 1, 6)
    assert o.weights == w and o.tol == 1e-6
    assert MpcNlpOptions().weights == NlpWeights()
    with pytest.raises(ParameterError, match="w_gap"):
        MpcNlpOptions.from_mapping({"weights": w, "w_gap": 1.0}, owner="mpc-nlp")


def test_w_u_weighs_the_jerk() -> None:
    """w_u = 2 changes the plan, and is the same as halving every other weight.

    The cost is w_u sum u^2 h + (the other terms, linear in their weights):
    doubling w_u and halving all the others scales the cost by 2 and leaves the
    optimum. A regulation plan (leader faster: T_rem = 0, every stage tracked),
    where jerk and tracking errors are traded; the paper's approach meets its
    terminal state whatever w_u is. Tolerance: IPOPT's tol (1e-8) on two
    differently scaled problems.
    """
    obs = Observation(0.0, 10.0, 0.0, 30.0, 15.0, 0.0)
    base = _ctrl("none").plan(obs)
    heavy = _ctrl("none", options={"w_u": 2.0}).plan(obs)
    half = {k: v / 2.0 for k, v in NlpWeights().as_options().items()}
    scaled = _ctrl("none", options=half).plan(obs)
    assert base.success and heavy.success and scaled.success and base.t_rem == 0.0
    assert np.max(np.abs(heavy.jerk - base.jerk)) > 1e-2 * np.max(np.abs(base.jerk))
    assert heavy.objective == pytest.approx(2.0 * scaled.objective, rel=1e-6)
    np.testing.assert_allclose(scaled.jerk, heavy.jerk, atol=1e-6)
    np.testing.assert_allclose(scaled.gap, heavy.gap, atol=1e-5)


def test_ipopt_options_reach_ipopt() -> None:
    # The table is applied over the controller's own settings (here its max_iter = 100).
    plan = _ctrl("none", options={"ipopt": {"max_iter": 1}}).plan(OBS0)
    assert not plan.success and plan.status == NlpStatus.MAX_ITER and plan.iterations == 1


def test_a_solve_out_of_the_budget_is_a_deadline_miss_not_a_failure():
    # IPOPT's max_cpu_time is half the step budget per call: with a budget of 1e-4 dt (5 us a
    # call) no solve finishes; every step is then a deadline miss, commands the fallback (no
    # NaN) and nothing counts as a solver failure. With the default budget the same run solves.
    from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
    from mpc_acc.closedloop.scenario import Scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller

    lim = PROFILES["jis-d0801"]
    runs = {}
    for budget in (1e-4, 2.0):
        cfg = ControllerConfig(dt=0.1, horizon=20, limits=lim, options={"step_budget": budget})
        ctrl = make_controller("mpc-nlp", cfg)
        sc = Scenario(name="b", v0=20.0, a0=0.0, gap0=40.0, leader=PiecewiseAccelLeader(15.0, (0.0,), (0.0,)),
                      duration=3.0, dt=0.1, limits=lim, controller="mpc-nlp", config=cfg)
        runs[budget] = (simulate(sc, ctrl), ctrl)
    r, ctrl = runs[1e-4]
    assert ctrl.inner.deadline_misses == len(r.t) and ctrl.inner.failures == 0
    assert r.solver["deadline_misses"] == len(r.t) and np.all(np.isfinite(r.jerk_cmd))
    assert all(str(s).startswith(NlpStatus.CPU_TIME.value) for s in r.solver["statuses"])
    r, ctrl = runs[2.0]
    assert ctrl.inner.deadline_misses == 0 and ctrl.inner.failures == 0
