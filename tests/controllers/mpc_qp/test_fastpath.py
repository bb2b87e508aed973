"""Tests of the analytic approach-phase fast path against independent oracles.

(a) a dense KKT solve of the same equality-constrained QP; (b) mpc-qp's own plan
(banded exact solve and tight polished OSQP); (c) the certificate on binding and
non-binding approaches and, property-style, against a per-element oracle; (d)
convergence of the piecewise-constant jerk to the continuous quintic's jerk.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.approach.closed_form import approach_coefficients, evaluate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_qp.data import T_QUANTUM
from mpc_acc.controllers.mpc_qp.fastpath import LIMITS, certify, first_violation, terminal_regulator, terminal_weights
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.limits import PROFILES

TOL = 1e-9


# ----------------------------------------------------------------- helpers


def _grid(N: int, T: float, dt: float = 0.1) -> np.ndarray:
    """mpc-qp's grid: the first stage dt, the other N - 1 share T - dt."""
    hs = np.full(N, (T - dt) / (N - 1))
    hs[0] = dt
    return hs


def _dense_kkt(hs, gap0, v0, a0, dxl, target, weights, w_u, c):
    """The same QP by brute force: stacked ZOH dynamics, dense KKT, np.linalg.solve.

    Variables z = (x_0, ..., x_N, u_0, ..., u_{N-1}), x_k = (gap_k, v_k, a_k). Cost
    1/2 z^T H z + f^T z with sum w_u h_k u_k^2 + (x_N - r)^T W (x_N - r).
    """
    N = len(hs)
    nx = 3 * (N + 1)
    n = nx + N
    H = np.zeros((n, n))
    f = np.zeros(n)
    ws, wv, wa = weights
    M = np.array([[1.0, -c, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    W = M.T @ np.diag([ws, wv, wa]) @ M
    r = np.asarray(target, dtype=float)
    H[3 * N:3 * N + 3, 3 * N:3 * N + 3] = 2.0 * W
    f[3 * N:3 * N + 3] = -2.0 * W @ r
    for k, h in enumerate(hs):
        H[nx + k, nx + k] = 2.0 * w_u * h
    A = np.zeros((3 * (N + 1), n))
    b = np.zeros(3 * (N + 1))
    A[0:3, 0:3] = np.eye(3)
    b[0:3] = (gap0, v0, a0)
    for k, h in enumerate(hs):
        Ak = np.array([[1.0, -h, -h * h / 2.0], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
        Bk = np.array([-h**3 / 6.0, h * h / 2.0, h])
        rows = slice(3 + 3 * k, 6 + 3 * k)
        A[rows, 3 * k + 3:3 * k + 6] = np.eye(3)
        A[rows, 3 * k:3 * k + 3] = -Ak
        A[rows, nx + k] = -Bk
        b[3 + 3 * k] = dxl[k]
    m = A.shape[0]
    K = np.block([[H, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([-f, b]))
    z = sol[:n]
    x = z[:nx].reshape(N + 1, 3)
    return x[:, 0], x[:, 1], x[:, 2], z[nx:]


def _rel(x, ref):
    return float(np.max(np.abs(np.asarray(x) - np.asarray(ref))) / max(np.max(np.abs(ref)), 1e-300))


# mpc-qp may itself call this module (option fast_path); the oracle is its QP solvers.
DEFAULTS = MpcQpOptions().to_dict()
QP_ONLY = {"fast_path": 0}


def _cfg(limits="jis-d0801", v_set=30.0, solver="ipm", **options):
    return ControllerConfig(limits=PROFILES[limits], detection_range=250.0, horizon=50, v_set=v_set,
                            solver=solver, options={"shield": False, **QP_ONLY, **options})


def _qp_inputs(cfg, plan, obs):
    """The fast path's inputs for mpc-qp's approach-phase QP of ``plan`` (from the module's formulas)."""
    o = MpcQpOptions.from_mapping(cfg.options, owner="mpc-qp").to_dict()
    hs, tk = plan.h, plan.t
    T = float(np.sum(hs))
    xl, vl, al = leader_prediction(obs.v_l, obs.a_l, tk, o["leader_accel_time"])
    vlN = float(vl[-1])
    gref = cfg.P + cfg.tau_d * vlN + vlN * vlN * (0.5 / cfg.d - 0.5 / cfg.d_l)
    step = o["slope_speed_step"]
    vq = round(max(obs.v_l, 0.0) / step) * step if step > 0.0 else vlN  # only stage N is tracked
    c = cfg.tau_d + vq / cfg.d
    w = terminal_weights(float(hs[-1]), T, o["w_gap"], o["w_v"], o["w_a"], o["terminal_gain"])
    args = (hs, obs.gap, obs.v, obs.a, np.diff(xl), (gref, vlN, float(al[-1])), w, o["w_u"], c)
    # The QP's inequality data: acceleration bounds relaxed to the jerk's reach, constant
    # jerk limit, planned time gap with its margin.
    lim = cfg.limits
    jl = float(lim.jerk_values[0])
    reach = np.cumsum(jl * hs)
    a_lo = np.minimum(lim.a_min, obs.a + reach)
    a_hi = np.maximum(lim.a_max, obs.a - reach)
    tg = lim.time_gap + o["time_gap_margin"] if lim.time_gap > 0.0 else 0.0
    bounds = (a_lo, a_hi, np.full(len(hs), jl), tg, cfg.v_set)
    return args, bounds


def _reaching_time(cfg, obs):
    return cfg.p * (obs.gap - cfg.headway(obs.v_l, obs.v_l)) / (obs.v - obs.v_l)


# ------------------------------------------------------- (a) dense KKT oracle


@pytest.mark.parametrize("N", [5, 20, 50])
@pytest.mark.parametrize("seed", range(4))
def test_matches_dense_kkt(N, seed):
    rng = np.random.default_rng(1000 * N + seed)
    T = rng.uniform(N * 0.1, 60.0)
    hs = _grid(N, T)
    tk = np.concatenate(([0.0], np.cumsum(hs)))
    v_l, a_l = rng.uniform(0.0, 30.0), rng.uniform(-2.0, 1.0)
    xl, vl, al = leader_prediction(v_l, a_l, tk, rng.uniform(1.0, 10.0))
    gap0, v0, a0 = rng.uniform(10.0, 200.0), rng.uniform(0.0, 35.0), rng.uniform(-2.0, 1.5)
    c = 1.0 + vl[-1] / 6.0
    target = (6.0 + c * vl[-1], vl[-1], al[-1])
    # mpc-qp's weights, and random ones (any positive weights define the same algebra).
    for weights, w_u in ((terminal_weights(hs[-1], T), 1.0), (tuple(rng.uniform(0.01, 10.0, 3)), rng.uniform(0.1, 5))):
        args = (hs, gap0, v0, a0, np.diff(xl), target, weights, w_u, c)
        got = terminal_regulator(*args)
        ref = _dense_kkt(*args)
        errs = [_rel(g, r) for g, r in zip(got, ref, strict=True)]
        # Measured: <= 1.2e-12 relative (gap, v, a, u) over these cases.
        assert max(errs) < 1e-9, errs
        assert [len(x) for x in got] == [N + 1, N + 1, N + 1, N]
    # The oracle discriminates: a wrong slope c moves the plan by far more than the tolerance.
    wrong = _dense_kkt(hs, gap0, v0, a0, np.diff(xl), target, terminal_weights(hs[-1], T), 1.0, c + 0.5)
    got = terminal_regulator(hs, gap0, v0, a0, np.diff(xl), target, terminal_weights(hs[-1], T), 1.0, c)
    assert _rel(got[3], wrong[3]) > 1e-6


def test_random_nonuniform_grid_matches_dense_kkt():
    # Nothing in the derivation needs equal stages: arbitrary positive stage lengths.
    rng = np.random.default_rng(7)
    for _ in range(5):
        N = int(rng.integers(1, 40))
        hs = rng.uniform(0.05, 2.0, N)
        dxl = rng.uniform(0.0, 20.0, N)
        args = (hs, 120.0, 25.0, -0.5, dxl, (20.0, 12.0, 0.1), tuple(rng.uniform(0.1, 100.0, 3)), 0.7, 2.3)
        errs = [_rel(g, r) for g, r in zip(terminal_regulator(*args), _dense_kkt(*args), strict=True)]
        assert max(errs) < 1e-9, errs


def _compiled_regulator(hs, gap0, v0, a0, dxl, target, weights, w_u, c):
    """The compiled plan (kernels._regulator) on terminal_regulator's arguments."""
    from mpc_acc.controllers.mpc_qp import kernels

    hs = np.asarray(hs, dtype=float)
    N = hs.size
    tk = np.concatenate(([0.0], np.cumsum(hs)))
    xl = np.concatenate(([0.0], np.cumsum(dxl)))
    out = [np.empty(N + 1), np.empty(N + 1), np.empty(N + 1), np.empty(N)]
    kernels.kernels().regulator(hs, tk, gap0, v0, a0, xl, *target, *weights, w_u, c, *out)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_compiled_regulator_is_the_numpy_one(seed):
    # The closed-form path's compiled plan: the same algebra, its sums stage by stage. Oracles:
    # the dense KKT solve, and terminal_regulator to rounding, on mpc-qp's grids and on random
    # non-uniform ones.
    pytest.importorskip("numba")
    rng = np.random.default_rng(seed)
    for N in (1, 7, 50):
        T = rng.uniform(N * 0.1, 60.0)
        hs = _grid(N, T) if N > 1 and seed % 2 == 0 else rng.uniform(0.05, 2.0, N)
        dxl = rng.uniform(0.0, 20.0, N)
        c = rng.uniform(1.0, 4.0)
        args = (hs, rng.uniform(10.0, 200.0), rng.uniform(0.0, 35.0), rng.uniform(-2.0, 1.5), dxl,
                (rng.uniform(5.0, 60.0), rng.uniform(0.0, 30.0), rng.uniform(-1.0, 0.5)),
                tuple(rng.uniform(0.01, 10.0, 3)), rng.uniform(0.1, 5.0), c)
        got, ref, dense = _compiled_regulator(*args), terminal_regulator(*args), _dense_kkt(*args)
        err, err_numpy = (max(_rel(g, r) for g, r in zip(x, dense, strict=True)) for x in (got, ref))
        # As accurate as numpy's (measured: 3e-15 to 5.5e-11 against numpy's 3e-15 to 1.3e-10; the
        # moments cancel in Gamma, so the summation order shows at N = 50 on long horizons).
        assert err < 1e-9 and err <= 10.0 * err_numpy + 1e-13
        assert max(_rel(g, r) for g, r in zip(got, ref, strict=True)) < 1e-9


# ------------------------------------------------------------ (b) mpc-qp itself

APPROACHES = {
    # The paper's approach (problems/paper_approach.toml, closed_loop_approach.toml).
    "paper": Observation(0.0, 20.0, 0.0, 200.0, 10.0, 0.0),
    # A leader accelerating for leader_accel_time (3 s), then holding 16.5 m/s.
    "accelerating": Observation(0.0, 25.0, 0.2, 150.0, 15.0, 0.5),
    # A gently braking leader (would stop after 67 s, beyond the 45 s horizon).
    "braking": Observation(0.0, 24.0, -0.1, 220.0, 13.5, -0.2),
}
OPTIONS = {
    "default": {},  # banded exact solve of the empty active set
    # Polished OSQP only; one refinement pass is the most accurate on these approach QPs
    # (6.6e-9 m against 7.6e-5 m with the default 3, which suits degenerate regulation QPs).
    "osqp": {"solver": "osqp", "banded": 0, "kkt_cache": 0, "fast_path": 0, "eps": 1e-9, "eps_retry": 1e-10,
             "polish_refine_iter": 1},
    # The banded interior point alone (tolerance 1e-9 on the residuals).
    "ipm": {"banded": 0, "kkt_cache": 0, "fast_path": 0},
    "uniform": {"uniform_stages": 1},
    "slope-per-stage": {"slope_speed_step": 0},
    "weights": {"w_u": 2.5, "w_gap": 0.3, "w_v": 4.0, "w_a": 0.2, "terminal_gain": 300.0},
}


@pytest.mark.parametrize("name", sorted(APPROACHES))
@pytest.mark.parametrize("opt", sorted(OPTIONS))
def test_matches_mpc_qp_plan(name, opt):
    obs = APPROACHES[name]
    cfg = _cfg(**OPTIONS[opt])
    ctrl = make_controller("mpc-qp", cfg)
    T = _reaching_time(cfg, obs)
    assert T >= cfg.horizon * cfg.dt
    plan = ctrl.plan(obs, t_rem=T)
    # The arrival horizon is rounded to data.T_QUANTUM (1e-9 s): a cache key.
    assert plan.ok and abs(plan.t[-1] - T) <= 0.5 * T_QUANTUM + 1e-12 * T
    args, bounds = _qp_inputs(cfg, plan, obs)
    gap, v, a, u = terminal_regulator(*args)
    # No limit binds, so the regulator's plan is the QP's optimum ...
    assert first_violation(gap, v, a, u, *bounds) is None
    assert np.allclose(np.concatenate(([0.0], np.cumsum(plan.h))), plan.t, rtol=0, atol=1e-12)
    # ... and the QP's solution agrees. Measured: banded <= 1.4e-11 m, 1.2e-12 m/s,
    # 7e-14 m/s^2, 3.5e-14 m/s^3; polished OSQP (eps 1e-9) <= 6.6e-9 m, 5.3e-10 m/s,
    # 8.7e-11 m/s^2, 2.9e-11 m/s^3; interior point <= 8.9e-8 m, 7.8e-9 m/s, 1.2e-9 m/s^2, 5.8e-10 m/s^3.
    exact = opt not in ("osqp", "ipm")
    assert plan.status == {"osqp": "solved", "ipm": "solved (interior point)"}.get(opt, "solved (banded KKT)")
    tol = (1e-9, 1e-10, 1e-11, 1e-11) if exact else (1e-6, 1e-7, 1e-8, 1e-8)
    for x, y, t in zip((gap, v, a, u), (plan.gap, plan.v, plan.a, plan.jerk), tol, strict=True):
        assert np.max(np.abs(x - y)) < t, (np.max(np.abs(x - y)), t)


def test_matches_mpc_qp_along_closed_loop_approach():
    # problems/closed_loop_approach.toml for 3 s: shrinking horizon, a0 != 0 after the
    # first step, warm-started solves. Every step's plan equals the fast path's (and
    # passing the grid's tk changes nothing).
    cfg = _cfg()
    ctrl = make_controller("mpc-qp", cfg)
    x, v, a, xl, dt = 0.0, 20.0, 0.0, 200.0, cfg.dt
    ctrl.reset(Observation(0.0, v, a, xl - x, 10.0, 0.0))
    worst_u = worst_gap = 0.0
    for i in range(30):
        obs = Observation(i * dt, v, a, xl - x, 10.0, 0.0)
        cmd = ctrl.step(obs)
        plan = ctrl.last_plan
        assert cmd.solver_ok and plan is not None and plan.t0 == obs.t and plan.t_rem >= 5.0
        args, bounds = _qp_inputs(cfg, plan, obs)
        fast = terminal_regulator(*args)
        assert certify(*fast, *bounds)
        again = terminal_regulator(*args, tk=plan.t)
        assert all(np.allclose(f, g, rtol=0.0, atol=1e-12) for f, g in zip(fast, again, strict=True))
        worst_u = max(worst_u, float(np.max(np.abs(fast[3] - plan.jerk))))
        worst_gap = max(worst_gap, float(np.max(np.abs(fast[0] - plan.gap))))
        j = cmd.jerk
        assert j is not None
        x, v, a = x + v * dt + a * dt * dt / 2 + j * dt**3 / 6, v + a * dt + j * dt * dt / 2, a + j * dt
        xl += 10.0 * dt
    # Measured: 6e-14 m/s^3 (jerk), 1.4e-11 m (gap).
    assert worst_u < 1e-11 and worst_gap < 1e-9, (worst_u, worst_gap)


@pytest.mark.parametrize("name", sorted(APPROACHES))
def test_mpc_qp_fast_path_option_matches_its_qp(name):
    # With mpc-qp's own use of this module switched on, the plan comes from the closed
    # form and equals the QP solvers' plan (fast_path = 0).
    obs = APPROACHES[name]
    on, off = _cfg(fast_path=1), _cfg()
    T = _reaching_time(on, obs)
    fast = make_controller("mpc-qp", on).plan(obs, t_rem=T)
    ref = make_controller("mpc-qp", off).plan(obs, t_rem=T)
    assert fast.status == "solved (closed form)" and ref.status != fast.status
    for x, y, t in zip((fast.gap, fast.v, fast.a, fast.jerk), (ref.gap, ref.v, ref.a, ref.jerk),
                       (1e-9, 1e-10, 1e-11, 1e-11), strict=True):
        assert np.max(np.abs(x - y)) < t


def test_mpc_qp_oracle_can_fail():
    # The comparison above discriminates: wrong weights (stage weight omitted) or the
    # slope from the predicted instead of the rounded current leader speed (they differ
    # for the accelerating leader: 16.5 vs 15 m/s) are caught.
    obs = APPROACHES["accelerating"]
    cfg = _cfg()
    plan = make_controller("mpc-qp", cfg).plan(obs, t_rem=_reaching_time(cfg, obs))
    args, _ = _qp_inputs(cfg, plan, obs)
    hs, T = plan.h, float(plan.t[-1])
    bad_w = (*args[:6], (720e4 / T**5, 192e4 / T**3, 9e4 / T), *args[7:])
    bad_c = (*args[:8], cfg.tau_d + 16.5 / cfg.d)
    for bad in (bad_w, bad_c):  # measured: 1.4e-3 m and 3.6e-5 m off
        assert np.max(np.abs(terminal_regulator(*bad)[0] - plan.gap)) > 1e-6
    assert hs[-1] > 0.5


# -------------------------------------------------------------- (c) certificate


def test_certificate_rejects_binding_limits_and_qp_differs():
    # problems/hard_approach.toml: the unconstrained quintic needs -3.26 m/s^2 < a_min.
    obs = Observation(0.0, 30.0, 0.0, 70.0, 15.0, 0.0)
    cfg = _cfg()
    T = _reaching_time(cfg, obs)
    assert T >= 5.0
    plan = make_controller("mpc-qp", cfg).plan(obs, t_rem=T)
    args, bounds = _qp_inputs(cfg, plan, obs)
    gap, v, a, u = terminal_regulator(*args)
    assert first_violation(gap, v, a, u, *bounds) == "a_min"
    assert not certify(gap, v, a, u, *bounds)
    assert np.min(a) < -3.05
    # Correctly rejected: the QP's optimum is a different plan that keeps the limit.
    assert plan.ok
    assert np.min(plan.a) >= -3.0 - 1e-6
    assert np.max(np.abs(plan.a - a)) > 0.05


@pytest.mark.parametrize(("obs", "opts", "v_set", "want"), [
    (Observation(0.0, 20.0, 0.0, 200.0, 10.0, 0.0), {}, 30.0, None),  # the paper's: accepted
    (Observation(0.0, 20.0, 0.0, 200.0, 10.0, 0.0), {}, 19.0, "v_set"),  # already above v_set
    (Observation(0.0, 20.0, 0.0, 200.0, 10.0, 0.0), {"time_gap_margin": 0.7}, 30.0, "time_gap"),
])
def test_certificate_on_soft_rows(obs, opts, v_set, want):
    cfg = _cfg(v_set=v_set, **opts)
    plan = make_controller("mpc-qp", cfg).plan(obs, t_rem=_reaching_time(cfg, obs))
    args, bounds = _qp_inputs(cfg, plan, obs)
    fast = terminal_regulator(*args)
    assert first_violation(*fast, *bounds) == want
    diff = max(float(np.max(np.abs(x - y))) for x, y in zip(fast, (plan.gap, plan.v, plan.a, plan.jerk), strict=True))
    if want is None:
        assert diff < 1e-9
    else:  # the soft row is active in the QP: its optimum is another plan
        assert diff > 1e-4


def _oracle(gap, v, a, u, a_lo, a_hi, jl, tg, v_set, tol):
    """Per-element loop over the QP's rows, in LIMITS order."""
    N = len(u)
    a_lo = np.broadcast_to(a_lo, (N,))
    a_hi = np.broadcast_to(a_hi, (N,))
    jl = np.broadcast_to(jl, (N,))
    checks = {
        "a_min": [a[k + 1] - a_lo[k] for k in range(N)],
        "a_max": [a_hi[k] - a[k + 1] for k in range(N)],
        "jerk": [jl[k] - abs(u[k]) for k in range(N)],
        "v_min": [v[k + 1] for k in range(N)],
        "time_gap": [gap[k + 1] - tg * v[k + 1] for k in range(N)],
        "v_set": [v_set - v[k + 1] for k in range(N)],
    }
    for name in LIMITS:
        if not all(margin >= tol for margin in checks[name]):  # NaN fails
            return name
    return None


# Margins straddling the tolerance but never on it (where rounding of "x >= lo + tol"
# and "x - lo >= tol" could differ): violated, within tol (rejected), or clear.
MARGIN = st.sampled_from([-1.0, -1e-6, -1e-10, 0.0, 4e-10, 3e-9, 1e-6, 0.5, 2.0])


@st.composite
def plans(draw):
    N = draw(st.integers(1, 8))
    a_lo = draw(st.floats(-4.0, -1.0))
    a_hi = draw(st.floats(0.5, 3.0))
    jl = draw(st.floats(0.5, 5.0))
    tg = draw(st.sampled_from([0.0, 1.05, 2.0]))
    v_set = draw(st.floats(5.0, 40.0))
    a = [draw(st.floats(-1.0, 1.0))]
    v = [draw(st.floats(0.0, 30.0))]
    gap = [draw(st.floats(0.0, 200.0))]
    u = []
    for _ in range(N):
        kind = draw(st.sampled_from(["lo", "hi", "free"]))
        a.append(a_lo + draw(MARGIN) if kind == "lo" else a_hi - draw(MARGIN) if kind == "hi"
                 else draw(st.floats(a_lo, a_hi)))
        u.append(draw(st.sampled_from([1.0, -1.0])) * (jl - draw(MARGIN)))
        vk = draw(st.one_of(MARGIN, st.floats(0.0, v_set))) if draw(st.booleans()) else v_set - draw(MARGIN)
        v.append(vk)
        gap.append(tg * vk + draw(MARGIN) if draw(st.booleans()) else draw(st.floats(0.0, 300.0)))
    if draw(st.booleans()):  # per-stage bounds instead of scalars
        a_lo = np.full(N, a_lo)
        a_hi = np.full(N, a_hi)
        jl = np.full(N, jl)
    return np.array(gap), np.array(v), np.array(a), np.array(u), a_lo, a_hi, jl, tg, v_set


@settings(max_examples=400, deadline=None)
@given(plans())
def test_certificate_matches_per_element_oracle(p):
    want = _oracle(*p, TOL)
    assert first_violation(*p, TOL) == want
    assert certify(*p, TOL) == (want is None)
    if certify(*p, TOL):  # accepted only if every row holds (with margin tol)
        gap, v, a, u, a_lo, a_hi, jl, tg, v_set = p
        assert np.all(a[1:] >= a_lo) and np.all(a[1:] <= a_hi) and np.all(np.abs(u) <= jl)
        assert np.all(v[1:] >= 0.0) and np.all(gap[1:] - tg * v[1:] >= 0.0) and np.all(v[1:] <= v_set)


@settings(max_examples=400, deadline=None)
@given(plans())
def test_compiled_certificate_matches_per_element_oracle(p):
    # The closed-form path's compiled certificate (kernels._violation, per-stage bounds).
    pytest.importorskip("numba")
    from mpc_acc.controllers.mpc_qp import kernels

    gap, v, a, u, a_lo, a_hi, jl, tg, v_set = p
    N = u.size
    lo, hi, j = (np.broadcast_to(np.asarray(x, dtype=float), (N,)).copy() for x in (a_lo, a_hi, jl))
    code = kernels.kernels().violation(gap, v, a, u, lo, hi, j, tg, v_set, TOL)
    want = _oracle(*p, TOL)
    assert (None if code < 0 else LIMITS[code]) == want


def test_certificate_rejects_nan_and_ignores_initial_state():
    N = 4
    gap, v, a, u = np.full(N + 1, 50.0), np.full(N + 1, 10.0), np.zeros(N + 1), np.zeros(N)
    bounds = (-3.0, 2.0, 2.5, 1.05, 30.0)
    assert certify(gap, v, a, u, *bounds)
    # Index 0 is the fixed initial state, not a row of the QP (a0 may lie outside).
    a0 = a.copy()
    a0[0] = -5.0
    assert certify(gap, v, a0, u, *bounds)
    for i, name in ((2, "a_min"), (3, "jerk"), (1, "v_min"), (0, "time_gap")):
        args = [gap, v, a, u]
        args[i] = args[i].copy()
        args[i][-1] = math.nan
        assert first_violation(*args, *bounds) == name


# ------------------------------------------------ (d) continuum limit: the quintic


def test_converges_to_quintic_jerk():
    # Uniform grids N -> large, terminal weights 1e8 x the minimum-jerk stiffness (the
    # soft terminal error is then far below the discretisation error): the stage jerk
    # converges to the quintic's jerk at the stage midpoints at O(h^2). Measured
    # errors 4.9e-4, 1.3e-4, 3.3e-5, 8.4e-6, 2.1e-6 m/s^3 for N = 25..400 (ratios 3.8-4.0);
    # speed 6.0e-3 .. 2.4e-5 m/s.
    T, v0, a0, gap0, v_l, a_l = 43.5528, 20.0, 0.3, 200.0, 10.0, 0.05
    P, tau_d, d, d_l = 6.0, 1.0, 6.0, 5.0
    coeffs = approach_coefficients(v0, a0, gap0, v_l, a_l, P, tau_d, T, d, d_l)
    errs = []
    for N in (25, 50, 100, 200, 400):
        hs = np.full(N, T / N)
        tk = np.concatenate(([0.0], np.cumsum(hs)))
        xl, vl, al = leader_prediction(v_l, a_l, tk)
        vT = vl[-1]
        gref = P + tau_d * vT + vT * vT * (0.5 / d - 0.5 / d_l)
        K = 1e8
        w = (K * 720.0 / T**5, K * 192.0 / T**3, K * 9.0 / T)
        _, v, _, u = terminal_regulator(hs, gap0, v0, a0, np.diff(xl), (gref, vT, al[-1]), w, 1.0,
                                        tau_d + v_l / d)
        _, _, _, jerk = evaluate(coeffs, 0.5 * (tk[:-1] + tk[1:]))
        errs.append(float(np.max(np.abs(u - jerk))))
        # The stage-end states converge too (the terminal state is met).
        _, vq, _, _ = evaluate(coeffs, tk)
        assert np.max(np.abs(v - vq)) < 3e-3 * (50.0 / N) ** 2
    ratios = [errs[i] / errs[i + 1] for i in range(len(errs) - 1)]
    assert all(r >= 3.0 for r in ratios), (errs, ratios)
    assert errs[-1] < 1e-5
