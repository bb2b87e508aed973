"""common/horizon.py: reaching time, stage grid (both laws' end times), tracked stages, terminal stiffness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.controllers.common.horizon import (
    ARRIVAL_TOL,
    horizon_length,
    reaching_time,
    stage_lengths,
    stage_times,
    terminal_stiffness,
    tracked_stages,
    untracked_stages,
)


def test_reaching_time():
    assert reaching_time(10.0, 184.0, 2.367) == pytest.approx(43.5528)  # the paper's approach
    assert reaching_time(0.1, 100.0, 2.367, t_max=60.0) == 60.0
    assert reaching_time(0.1, 100.0, 2.367) == pytest.approx(2367.0)  # no cap (minjerk caps its horizon)
    assert reaching_time(0.0, 100.0, 2.367) == 0.0 and reaching_time(-1.0, 100.0, 2.0) == 0.0
    assert reaching_time(10.0, 0.0, 2.0) == 0.0 and reaching_time(10.0, -5.0, 2.0) == 0.0
    assert reaching_time(1e-10, 1.0, 2.0, dv_min=1e-9) == 0.0


def test_horizon_length_is_at_least_n_steps():
    assert horizon_length(0.0, 50, 0.1) == 50 * 0.1
    assert horizon_length(43.5, 50, 0.1) == 43.5


def test_stage_grid_and_both_laws_end_times():
    hs = stage_lengths(10.0, 5, 0.1)
    np.testing.assert_allclose(hs, [0.1, 2.475, 2.475, 2.475, 2.475])
    np.testing.assert_array_equal(stage_lengths(10.0, 5, 0.1, uniform=True), np.full(5, 2.0))
    tk = stage_times(hs)  # mpc-qp: the cumulative sum as it rounds
    np.testing.assert_array_equal(tk, np.concatenate(([0.0], np.cumsum(hs))))
    assert tk[0] == 0.0 and tk[-1] == pytest.approx(10.0)
    # mpc-nlp pins the last time to T_h; the others are the same sum.
    hs = stage_lengths(5.0, 50, 0.1)
    tq, tn = stage_times(hs), stage_times(hs, t_end=5.0)
    assert tq[-1] != 5.0 and tn[-1] == 5.0  # the sum of 0.1 fifty times rounds below 5
    np.testing.assert_array_equal(tq[:-1], tn[:-1])


def test_tracked_stages_complement_the_untracked_count():
    hs = stage_lengths(10.0, 5, 0.1)
    tk = stage_times(hs)
    for t_rem in (0.0, -1.0, 0.05, tk[2], tk[2] + 0.5 * ARRIVAL_TOL, tk[2] + 2 * ARRIVAL_TOL, 10.0, 20.0):
        mask = tracked_stages(tk, t_rem)
        assert mask.dtype == bool and mask.shape == (5,)
        assert 5 - int(mask.sum()) == untracked_stages(tk, t_rem)
    assert untracked_stages(tk, 0.0) == 0 and untracked_stages(tk, 10.0) == 4
    assert untracked_stages(tk, tk[2] + 0.5e-9) == 1  # within 1 ns of a stage end: tracked from it
    np.testing.assert_array_equal(tracked_stages(tk, 0.0), np.ones(5, bool))
    # Within 1 ns of a stage end the arrival counts as on it: that stage is tracked.
    np.testing.assert_array_equal(tracked_stages(tk, tk[2] + 0.5e-9), [False, True, True, True, True])
    np.testing.assert_array_equal(tracked_stages(tk, tk[2] + 2e-9), [False, False, True, True, True])


def test_terminal_stiffness_is_the_inverse_gramian_diagonal():
    T = 7.3
    kg, kv, ka = terminal_stiffness(T, 1e4)
    assert (kg, kv, ka) == (1e4 * 720.0 / T**5, 1e4 * 192.0 / T**3, 1e4 * 9.0 / T)  # gain first
    assert terminal_stiffness(T) == (720.0 / T**5, 192.0 / T**3, 9.0 / T)
    # Independently: the Gramian of the triple integrator x''' = u over [0, T], inverted.
    s = np.linspace(0.0, T, 20001)
    b = np.stack([(T - s) ** 2 / 2.0, T - s, np.ones_like(s)])  # e^{A (T - s)} B
    W = np.trapezoid(b[:, None, :] * b[None, :, :], s, axis=-1)
    np.testing.assert_allclose(np.diag(np.linalg.inv(W)), terminal_stiffness(T), rtol=1e-6)
    assert math.isclose(terminal_stiffness(2.0 * T)[0], terminal_stiffness(T)[0] / 32.0)


def _fastest_speeds(v0, a0, hs, jerk, a_top):
    # The oracle: the stage ends of the fastest recovery, stage by stage in Python floats (the
    # loop speed_floor ran before stage_end_speeds was split out of it).
    out, v, a = [], float(v0), float(a0)
    for k, h in enumerate(hs):
        jl = float(jerk if np.isscalar(jerk) else jerk[k])
        u = min(jl, (a_top - a) / float(h))
        v += a * float(h) + 0.5 * u * float(h) * float(h)
        a += u * float(h)
        out.append(v)
    return np.array(out)


def test_the_speed_floor_is_the_fastest_recovery_bit_for_bit():
    # speed_floor against the stage-by-stage oracle, with a constant and a per-stage jerk limit,
    # in Python and with mpc-qp's compiled loop (numba), bit for bit; None exactly when every
    # fastest stage-end speed is >= 0.
    from mpc_acc.controllers.common.horizon import speed_floor, stage_end_speeds
    from mpc_acc.controllers.mpc_qp import kernels

    compiled = kernels.kernels().stage_end_speeds if kernels.AVAILABLE else None
    rng = np.random.default_rng(3)
    floors = 0
    for _ in range(400):
        n = int(rng.integers(1, 60))
        hs = rng.uniform(0.02, 2.0, n)
        jerk = float(rng.uniform(0.5, 5.0)) if rng.random() < 0.5 else rng.uniform(0.5, 5.0, n)
        v0, a0, a_max = float(rng.uniform(0.0, 4.0)), float(rng.uniform(-9.0, -0.01)), float(rng.uniform(1.0, 3.0))
        ends = _fastest_speeds(v0, a0, hs, jerk, max(a_max, a0))
        want = np.minimum(0.0, ends) if ends.min() < 0.0 else None
        for f in (None, stage_end_speeds, compiled):
            got = speed_floor(v0, a0, hs, a_max, jerk, None, f)
            if want is None:
                assert got is None
            else:
                assert got is not None and np.array_equal(got, want)
        floors += want is not None
    assert 50 < floors < 350  # both outcomes drawn
