"""mpc-qp's compiled leader rows (kernels ``leader_rows``) against the numpy prediction they replace.

Oracle: :func:`~mpc_acc.controllers.common.prediction.leader_prediction` and the
numpy row updates of ``StepData._bounds`` (the same step data with the compiled
call switched off), compared bit for bit: the leader prediction, the reference's
speeds, accelerations and target headways, and the initial-state and
gap-dynamics rows of both bounds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.controllers.base import ControllerConfig
from mpc_acc.controllers.common.prediction import STOP_TOL, leader_prediction
from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.controllers.mpc_qp.stage import Stage
from mpc_acc.limits import PROFILES

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

_SPEED = st.one_of(st.floats(-5.0, 45.0), st.sampled_from([0.0, -0.0, 1e-300, 5e-324]))
_ACCEL = st.one_of(st.floats(-12.0, 6.0), st.sampled_from([0.0, -0.0, -5e-324, 5e-324, 1e-9, -1e-9]))


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    # Equal bit for bit (NaN where the other has NaN, and the sign of zero).
    return x.shape == y.shape and x.tobytes() == y.tobytes()


def _controllers(horizon: int, t_accel: float) -> tuple[MpcQpController, MpcQpController]:
    cfg = ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=1000.0, horizon=horizon,
                           options={"step_budget": 0.0, "leader_accel_time": t_accel})
    fast, slow = MpcQpController(cfg), MpcQpController(cfg)
    slow.data._leader_rows = None  # the numpy rows
    assert fast.data._leader_rows is not None
    return fast, slow


@settings(max_examples=400, deadline=None)
@given(v_l=_SPEED, a_l=_ACCEL, t_accel=st.one_of(st.floats(0.1, 20.0), st.just(math.inf)),
       t_end=st.floats(0.05, 80.0), n=st.integers(1, 60), uniform=st.booleans(), seed=st.integers(0, 2**16))
def test_the_compiled_prediction_is_leader_prediction_bit_for_bit(v_l, a_l, t_accel, t_end, n, uniform, seed):
    # The kernel's prediction on any non-decreasing grid of stage ends, also at the phase
    # changes (the stop, the end of the acceleration phase on a stage end).
    rng = np.random.default_rng(seed)
    hs = np.full(n, t_end / n) if uniform else rng.uniform(0.01, 1.0, n) * (t_end / n)
    tk = np.concatenate([[0.0], np.cumsum(hs)])
    if rng.random() < 0.3 and a_l < 0.0 and v_l > 0.0:
        tk = np.sort(np.append(tk[:-1], max(v_l, 0.0) / -a_l))  # a stage end on the stop
    if rng.random() < 0.3 and math.isfinite(t_accel):
        tk = np.sort(np.append(tk[:-1], t_accel))
    m = 3 * tk.size + 1
    zr, lb, ub = np.zeros(m + 3), np.zeros(m + 3), np.zeros(m + 3)
    got = kernels.kernels().leader_rows(v_l, a_l, tk, t_accel, STOP_TOL, 2.0, 1.2, 0.01, 7.0, 3.0, -1.0,
                                        zr, lb, ub, 3)
    want = leader_prediction(v_l, a_l, tk, t_accel)
    for g, w in zip(got, want, strict=True):
        assert _same(g, np.asarray(w, dtype=float))
    # The Python source of the kernel is the same function.
    py = kernels._leader_rows.py_func(v_l, a_l, tk, t_accel, STOP_TOL, 2.0, 1.2, 0.01, 7.0, 3.0, -1.0,
                                      zr.copy(), lb.copy(), ub.copy(), 3)
    for g, p in zip(got, py, strict=True):
        assert _same(g, p)


@settings(max_examples=200, deadline=None)
@given(v0=st.floats(0.0, 40.0), a0=st.floats(-3.0, 2.0), gap0=st.floats(0.5, 150.0), v_l=_SPEED, a_l=_ACCEL,
       t_rem=st.one_of(st.just(0.0), st.floats(0.1, 60.0)), horizon=st.sampled_from([5, 20, 50]),
       t_accel=st.sampled_from([3.0, 0.25, 100.0]))
def test_the_step_bounds_are_the_numpy_ones_bit_for_bit(v0, a0, gap0, v_l, a_l, t_rem, horizon, t_accel):
    # The same step data built with the compiled rows and with numpy's: every array the bounds
    # stage writes (the leader prediction, the reference, both row bounds), after a step whose
    # rows differ (the arrays are rewritten, not left over), and the no-leader step, which
    # keeps numpy's rows.
    fast, slow = _controllers(horizon, t_accel)
    for c in (fast, slow):
        d = c.data
        d.begin(0.0, 20.0, 0.5, 60.0, 15.0, -1.0, True, 0.0, 30.0, None)
        d.advance(Stage.BOUNDS)
        d.begin(0.1, v0, a0, gap0, v_l, a_l, True, t_rem, 30.0, None)
        d.advance(Stage.BOUNDS)
    f, s = fast.data, slow.data
    for name in ("xl", "vl", "al", "z_ref", "lower", "upper"):
        assert _same(getattr(f, name), getattr(s, name)), name
    for c in (fast, slow):
        c.data.begin(0.2, v0, a0, math.inf, 0.0, 0.0, False, 0.0, 30.0, None)
        c.data.advance(Stage.BOUNDS)
    for name in ("xl", "vl", "al", "z_ref", "lower", "upper"):
        assert _same(getattr(f, name), getattr(s, name)), name
