"""The shield's cheap path: the closed-form bound never passes a step the exact certificate refuses."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jerk_sources import FixedJerk

from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller, safety
from mpc_acc.controllers.safety import SafetyShield, ShieldConfig, braking_margin, braking_margin_bound
from mpc_acc.limits import PROFILES, LimitProfile

Bound = Callable[[float, float, float, float, LimitProfile, float], float]
PROFILE_NAMES = ("jis-d0801", "iso-15622-2018")
TOL = 1e-9  # [m]


def bound_violation(bound: Bound, gap: float, v: float, a: float, v_l: float, lim: LimitProfile,
                    D_l: float) -> float:
    """How far ``bound`` lies above the exact certificate [m] (<= TOL for a valid bound)."""
    return bound(gap, v, a, v_l, lim, D_l) - braking_margin(gap, v, a, v_l, lim, D_l)


def _end_gap(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_lead: float) -> float:
    """The gap when the follower stops, the leader braking at ``D_lead`` (written anew, not imported)."""
    D, J = -lim.a_min, lim.jerk_limit_at(v)
    v, v_l, a = max(v, 0.0), max(v_l, 0.0), max(a, -D)
    t_r = (a + D) / J
    t_s = (a + math.sqrt(a * a + 2.0 * J * v)) / J  # the ramp's own stop
    if t_s <= t_r:
        x_f, t_stop = v * t_s + a * t_s**2 / 2 - J * t_s**3 / 6, t_s
    else:
        v_r = v + a * t_r - J * t_r**2 / 2
        x_f, t_stop = v * t_r + a * t_r**2 / 2 - J * t_r**3 / 6 + v_r**2 / (2 * D), t_r + v_r / D
    t_l = min(t_stop, v_l / D_lead)
    return gap + v_l * t_l - D_lead * t_l**2 / 2 - x_f


def _right_ends(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float) -> float:
    # The bound of docs/safety.md without its rounding slack: ends only, leader at max(D_l, D).
    return min(gap, _end_gap(gap, v, a, v_l, lim, max(D_l, -lim.a_min))) - 1e-10 * (1.0 + abs(gap))


def _wrong_leader_decel(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float) -> float:
    # Plausible but wrong: the ends against the envelope's own D_l, also when D_l < D.
    return min(gap, _end_gap(gap, v, a, v_l, lim, D_l))


def _wrong_end_only(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float) -> float:
    # The textbook "gap + leader's stopping distance - follower's": misses the minimum at t = 0.
    return _end_gap(gap, v, a, v_l, lim, max(D_l, -lim.a_min))


speed = st.one_of(st.just(0.0), st.just(40.0), st.floats(0.0, 40.0), st.floats(0.0, 0.05))
gap_st = st.one_of(st.floats(-5.0, 5.0), st.floats(0.0, 400.0), st.just(0.0))
accel = st.one_of(st.just(-3.0), st.just(2.0), st.just(0.0), st.floats(-3.5, 2.5))
decel = st.one_of(st.just(3.0), st.floats(0.5, 12.0))


@settings(max_examples=3000, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(gap=gap_st, v=speed, a=accel, v_l=speed, D_l=decel, prof=st.sampled_from(PROFILE_NAMES))
def test_bound_never_exceeds_exact_certificate(gap, v, a, v_l, D_l, prof):
    lim = PROFILES[prof]
    assert bound_violation(braking_margin_bound, gap, v, a, v_l, lim, D_l) <= TOL
    assert bound_violation(_right_ends, gap, v, a, v_l, lim, D_l) <= TOL


def test_bound_is_tight_in_steady_following():
    # At equal speeds behind a leader braking at D the minimum is at the follower's stop:
    # the bound is the exact margin up to its 1e-9 relative slack.
    lim = PROFILES["jis-d0801"]
    for v in (0.0, 5.0, 20.0, 35.0):
        exact = braking_margin(1.0 + 1.5 * v, v, 0.0, v, lim, 3.0)
        assert exact - 1e-6 <= braking_margin_bound(1.0 + 1.5 * v, v, 0.0, v, lim, 3.0) <= exact


def _counterexample(bound: Bound) -> float:
    """The largest violation of ``bound`` over a random sample of states [m]."""
    rng = np.random.default_rng(1)
    worst = -math.inf
    for _ in range(2000):
        lim = PROFILES[PROFILE_NAMES[int(rng.integers(2))]]
        args = (rng.uniform(0, 100), rng.uniform(0, 40), rng.uniform(-3, 2), rng.uniform(0, 40), lim,
                rng.uniform(0.5, 12))
        worst = max(worst, bound_violation(bound, *args))
    return worst


def test_the_check_catches_wrong_bounds():
    assert _counterexample(braking_margin_bound) <= TOL
    assert _counterexample(_wrong_leader_decel) > 0.1  # interior minimum when D_l < D
    assert _counterexample(_wrong_end_only) > 0.1
    assert _counterexample(lambda g, v, a, vl, lim, dl: braking_margin_bound(g, v, a, vl, lim, dl) + 1e-6) > TOL


def _exact_accepts(obs: Observation, jerk: float, cfg: ControllerConfig, s_min: float, D_l: float) -> bool:
    """The shield's acceptance test computed with the exact certificate only (the old code path)."""
    lim, dt = cfg.limits, cfg.dt
    J = lim.jerk_limit_at(obs.v)
    lo, hi = max(-J, (lim.a_min - obs.a) / dt), min(J, (lim.a_max - obs.a) / dt)
    if lo <= hi:
        jerk = min(max(jerk, lo), hi)
    v1 = obs.v + obs.a * dt + 0.5 * jerk * dt * dt
    a1 = obs.a + jerk * dt
    if v1 < 0.0:
        v1, a1 = 0.0, 0.0
    dx_f = max(obs.v * dt + 0.5 * obs.a * dt**2 + jerk * dt**3 / 6.0, 0.0)
    t_l = min(dt, max(obs.v_l, 0.0) / D_l)
    dx_l = max(obs.v_l, 0.0) * t_l - 0.5 * D_l * t_l**2
    v_l1 = max(obs.v_l - D_l * dt, 0.0)
    return braking_margin(obs.gap + dx_l - dx_f, v1, a1, v_l1, lim, D_l) - J * dt**3 >= s_min


@settings(max_examples=1500, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(gap=st.one_of(st.floats(0.0, 10.0), st.floats(0.0, 149.0)), v=speed, a=accel, v_l=speed,
       jerk=st.one_of(st.just(-5.0), st.just(5.0), st.floats(-6.0, 6.0)), dt=st.floats(0.05, 0.2),
       D_l=st.one_of(st.none(), st.floats(1.0, 6.0)), prof=st.sampled_from(PROFILE_NAMES))
def test_shield_decisions_equal_the_exact_certificate(gap, v, a, v_l, jerk, dt, D_l, prof):
    cfg = ControllerConfig(dt=dt, limits=PROFILES[prof])
    shield_cfg = ShieldConfig(leader_decel=D_l)
    shield = SafetyShield(FixedJerk(cfg, jerk, mode="inner"), shield_cfg)
    obs = Observation(0.0, v, a, gap, v_l, 0.0)
    shield.reset(obs)
    cmd = shield.step(obs)
    want = _exact_accepts(obs, jerk, cfg, shield_cfg.s_min, shield.D_l)
    assert (cmd.mode == "inner") == want
    assert shield.cheap_hits + shield.exact_checks >= 1


def test_cheap_path_is_taken_on_most_steps_of_steady_following():
    lim = PROFILES["jis-d0801"]
    cfg = ControllerConfig(dt=0.1, limits=lim, horizon=20)
    ctrl = make_controller("mpc-qp", cfg)
    assert isinstance(ctrl, SafetyShield)
    leader = PiecewiseAccelLeader(20.0, (0.0, 10.0, 20.0), (0.0, 0.3, -0.3))
    sc = Scenario(name="follow", v0=20.0, a0=0.0, gap0=40.0, leader=leader, duration=30.0, dt=0.1,
                  limits=lim, controller="mpc-qp", config=cfg)
    r = simulate(sc, ctrl)
    steps = len(r.jerk_cmd) - 1
    assert ctrl.cheap_hits >= 0.95 * steps
    assert ctrl.exact_checks <= 0.05 * steps


def _next_bound_oracle(gap: float, v: float, a: float, v_l: float, jerk: float, D_l: float, dt: float,
                       lim: LimitProfile) -> float:
    """The cheap test's value written with the public bound and the builtins (the code before it compiled)."""
    J = lim.jerk_limit_at(v)
    v1 = v + a * dt + 0.5 * jerk * dt * dt
    a1 = a + jerk * dt
    if v1 < 0.0:
        v1, a1 = 0.0, 0.0
    dx_f = max(v * dt + 0.5 * a * dt**2 + jerk * dt**3 / 6.0, 0.0)
    t_l = min(dt, max(v_l, 0.0) / D_l)
    dx_l = max(v_l, 0.0) * t_l - 0.5 * D_l * t_l**2
    v_l1 = max(v_l - D_l * dt, 0.0)
    return braking_margin_bound(gap + dx_l - dx_f, v1, a1, v_l1, lim, D_l, J) - J * dt**3


edge = st.one_of(st.just(-0.0), st.just(1e-300), st.just(-1e-300), st.just(math.nan), st.just(math.inf),
                 st.just(-math.inf))


@settings(max_examples=3000, deadline=None, derandomize=True)
@given(gap=st.one_of(st.floats(-5.0, 200.0), edge), v=st.one_of(speed, st.floats(-1.0, 0.0), edge),
       a=st.one_of(accel, edge), v_l=st.one_of(speed, st.floats(-1.0, 0.0), edge),
       jerk=st.one_of(st.floats(-40.0, 40.0), edge), D_l=st.floats(0.5, 12.0), dt=st.floats(0.01, 0.2))
def test_the_compiled_cheap_test_is_the_python_one_bit_for_bit(gap, v, a, v_l, jerk, D_l, dt):
    # The shield runs the cheap test compiled; a compiled bound that differed from the proved one
    # by one rounding could pass a step the proof does not cover. Both are compared with the test
    # written with the public bound (the shield's code before the cheap test was compiled).
    lim = PROFILES["jis-d0801"]
    D, J = -lim.a_min, lim.jerk_limit_at(0.0)
    args = (gap, v, a, v_l, jerk, D_l, dt, dt**2, dt**3, D, J, J * dt**3)
    py = safety._next_margin_bound(*args)
    want = _next_bound_oracle(gap, v, a, v_l, jerk, D_l, dt, lim)
    assert py == want or (math.isnan(py) and math.isnan(want))
    compiled = safety._compiled_bound()
    if compiled is not None:
        got = compiled(*args)
        assert got == py or (math.isnan(got) and math.isnan(py))
        assert math.isnan(py) or math.copysign(1.0, got) == math.copysign(1.0, py)  # -0.0 too


def test_the_shield_runs_the_cheap_test_compiled_where_it_can():
    # Compiled with a constant jerk limit in the plant's coordinates; the Python test otherwise
    # (a speed-dependent jerk limit, the lag model's coordinates), with the same decisions.
    jis, iso = PROFILES["jis-d0801"], PROFILES["iso-15622-2018"]
    compiled = safety._compiled_bound()
    shield = SafetyShield(FixedJerk(ControllerConfig(limits=jis), 0.0, mode="inner"))
    assert shield._bound is compiled
    assert SafetyShield(FixedJerk(ControllerConfig(limits=iso), 0.0, mode="inner"))._bound is None
    lagged = ControllerConfig(limits=jis, actuator_lag=0.3)
    assert SafetyShield(FixedJerk(lagged, 0.0, mode="inner"))._bound is None


def _margin_oracle(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float) -> float:
    """braking_margin as it was written before its compiled form: closures, lists and the builtins."""
    D = -lim.a_min
    J = lim.jerk_limit_at(v)
    if not (math.isfinite(D) and math.isfinite(J)):
        return gap
    v = max(v, 0.0)
    v_l = max(v_l, 0.0)
    a = max(a, -D)
    t_r = (a + D) / J
    disc = a * a + 2.0 * J * v
    t_stop_ramp = max(0.0, (a + math.sqrt(disc)) / J) if disc >= 0.0 else math.inf
    if t_stop_ramp <= t_r:
        t_r = t_fs = t_stop_ramp
        v_r = x_r = 0.0
    else:
        v_r = v + a * t_r - 0.5 * J * t_r * t_r
        x_r = v * t_r + 0.5 * a * t_r * t_r - J * t_r**3 / 6.0
        t_fs = t_r + v_r / D
    t_l = v_l / D_l

    def g(t: float) -> float:
        if t <= t_r:
            x_f = v * t + 0.5 * a * t * t - J * t**3 / 6.0
        else:
            tau = min(t, t_fs) - t_r
            x_f = x_r + v_r * tau - 0.5 * D * tau * tau
        tl = min(t, t_l)
        return gap + v_l * tl - 0.5 * D_l * tl * tl - x_f

    def roots(c2: float, c1: float, c0: float) -> list[float]:
        if abs(c2) < 1e-15:
            return [-c0 / c1] if abs(c1) > 1e-15 else []
        d = c1 * c1 - 4.0 * c2 * c0
        if d < 0.0:
            return []
        sq = math.sqrt(d)
        q = -0.5 * (c1 + (sq if c1 >= 0.0 else -sq))
        return [q / c2, c0 / q] if q != 0.0 else [q / c2]

    cand = [0.0, t_fs, *roots(-0.5 * J, a + D_l, v - v_l), *roots(-0.5 * J, a, v)]
    cand += [t_r + r for r in roots(0.0, D_l - D, v_r - v_l + D_l * t_r)]
    cand += [t_r, t_l]
    vals = [g(t) for t in cand if 0.0 <= t <= t_fs]
    return min(vals) if vals else math.nan  # (the builtin min raised on none: NaN inputs)


def _same_float(x: float, y: float) -> bool:
    """Equal bit for bit as floats: the same value and sign (-0.0 too), or both NaN."""
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    return x == y and math.copysign(1.0, x) == math.copysign(1.0, y)


@settings(max_examples=3000, deadline=None, derandomize=True)
@given(gap=st.one_of(st.floats(-5.0, 200.0), edge), v=st.one_of(speed, st.floats(-1.0, 0.0), edge),
       a=st.one_of(accel, st.floats(-12.0, -3.0), edge), v_l=st.one_of(speed, st.floats(-1.0, 0.0), edge),
       D_l=st.one_of(st.floats(0.5, 12.0), st.just(3.0)), name=st.sampled_from(PROFILE_NAMES))
def test_the_exact_certificate_is_the_one_before_bit_for_bit_also_compiled(gap, v, a, v_l, D_l, name):
    # The shield's exact test now runs written out (_margin_exact) and compiled; a value that
    # moved by one rounding could turn a refusal into a pass. Both are compared with the code
    # before (closures, lists, the builtins' max, min and **), the compiled one where the shield
    # uses it (a constant finite jerk limit: jis-d0801).
    lim = PROFILES[name]
    want = _margin_oracle(gap, v, a, v_l, lim, D_l)
    assert _same_float(braking_margin(gap, v, a, v_l, lim, D_l), want)
    compiled = safety._compiled_exact()
    if compiled is not None and lim.jerk_is_constant:
        got = compiled(gap, v, a, v_l, -lim.a_min, float(lim.jerk_values[0]), D_l)
        assert _same_float(got, want)


def test_the_shield_runs_the_exact_certificate_compiled_where_it_can():
    # Compiled with a constant finite jerk limit, in the plant's and in the lag model's
    # coordinates; braking_margin in Python with a speed-dependent one. The exact checks of a
    # braking leader outside the envelope then give the same commands either way.
    jis, iso = PROFILES["jis-d0801"], PROFILES["iso-15622-2018"]
    compiled = safety._compiled_exact()
    assert SafetyShield(FixedJerk(ControllerConfig(limits=jis), 0.0, mode="inner"))._exact is compiled
    assert SafetyShield(FixedJerk(ControllerConfig(limits=jis, actuator_lag=0.3), 0.0, mode="inner"))._exact \
        is compiled
    assert SafetyShield(FixedJerk(ControllerConfig(limits=iso), 0.0, mode="inner"))._exact is None
    if compiled is None:
        return
    cfg = ControllerConfig(limits=jis, dt=0.1)
    leader = PiecewiseAccelLeader(20.0, (0.0, 3.0, 5.0), (0.0, -8.0, 0.0))  # 8 m/s^2: outside the envelope
    runs = []
    for use in (True, False):
        ctrl = make_controller("mpc-qp", cfg)
        assert isinstance(ctrl, SafetyShield)
        if not use:
            ctrl._exact = None
        sc = Scenario(name="brake6", v0=20.0, a0=0.0, gap0=30.0, leader=leader, duration=12.0, dt=0.1,
                      limits=jis, controller="mpc-qp", config=cfg)
        runs.append((simulate(sc, ctrl), ctrl.exact_checks))
    (fast, n_fast), (slow, n_slow) = runs
    assert n_fast == n_slow >= 10  # the exact test decided steps
    assert np.array_equal(fast.jerk_cmd, slow.jerk_cmd)
