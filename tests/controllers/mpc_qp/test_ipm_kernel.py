"""The compiled interior point (controllers/mpc_qp/ipm_kernel.py) against LAPACK and the numpy method.

Oracles: LAPACK's dgbtrf/dgbtrs and a dense solve for the band LU; the numpy
iterations of BandedIpm (the same method, one array operation at a time) for the
whole solve: the same iteration counts and the same primal to rounding, on
mpc-qp's own QPs where different constraints bind, cold and warm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg.lapack import dgbtrf, dgbtrs
from test_ipm import OBSERVATIONS, _qp

from mpc_acc.controllers.mpc_qp import ipm_kernel
from mpc_acc.controllers.mpc_qp.ipm import BandedIpm

pytestmark = pytest.mark.skipif(not ipm_kernel.AVAILABLE, reason="numba is not installed")


def _band(M, kl, ku, rng, diag):
    ld = 2 * kl + ku + 1
    ab = np.zeros((ld, M), order="F")
    ab[kl:, :] = rng.standard_normal((kl + ku + 1, M))
    ab[kl + ku, :] = diag  # a small diagonal forces row interchanges
    for j in range(M):  # entries outside the matrix stay zero (LAPACK ignores them; the dense check needs them 0)
        for i in range(kl + ku + 1):
            r = i - ku + j
            if r < 0 or r >= M:
                ab[kl + i, j] = 0.0
    return ab


def _dense(ab, M, kl, ku):
    K = np.zeros((M, M))
    for j in range(M):
        for r in range(max(0, j - ku), min(M, j + kl + 1)):
            K[r, j] = ab[kl + ku + r - j, j]
    return K


@pytest.mark.parametrize("M, kl, ku", [(1, 0, 0), (7, 2, 3), (60, 6, 6), (456, 6, 6)])
@pytest.mark.parametrize("diag", [5.0, 1e-3, 0.0])
def test_band_lu_solves_as_lapack_and_dense(M, kl, ku, diag):
    rng = np.random.default_rng(M + kl)
    ab = _band(M, kl, ku, rng, diag)
    K = _dense(ab, M, kl, ku)
    b = rng.standard_normal(M)
    ld = ab.shape[0]
    flat = ab.reshape(-1, order="F").copy()
    piv = np.empty(M, dtype=np.int64)
    ok = ipm_kernel.kernels().band_lu(flat, M, kl, ku, ld, piv)
    lu, lpiv, info = dgbtrf(ab.copy(order="F"), kl, ku)
    assert ok == (info == 0)
    if not ok:
        return
    x = b.copy()
    ipm_kernel.kernels().band_solve(flat, M, kl, ku, ld, piv, x)
    ref, _ = dgbtrs(lu, kl, ku, b, lpiv)
    assert np.array_equal(piv, lpiv)  # the same pivots: the same algorithm
    assert np.allclose(x, ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(K @ x, b, atol=1e-8 * (1.0 + np.abs(K).max() * np.abs(x).max()))


def test_singular_band_is_reported():
    M, kl, ku = 10, 2, 2
    ab = np.zeros((2 * kl + ku + 1, M), order="F")
    flat = ab.reshape(-1, order="F").copy()
    assert not ipm_kernel.kernels().band_lu(flat, M, kl, ku, ab.shape[0], np.empty(M, dtype=np.int64))


@pytest.mark.parametrize("name", sorted(OBSERVATIONS))
@pytest.mark.parametrize("N", [50, 5])
def test_compiled_iterations_are_the_numpy_ones(name, N):
    # N = 50: the same iterations and primal to rounding. N = 5 (0.5 s horizons, terminal weights
    # ~1e7 against jerk weights of 0.2: badly scaled QPs) amplifies the rounding of the other
    # summation order near the 1e-9 tolerance: within two iterations, primal to 1e-6.
    ctrl, step, _ = _qp(name, N)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    slow = BandedIpm(ctrl.layout, compiled=False)
    fast = BandedIpm(ctrl.layout)
    assert fast.compiled
    a, b = slow.solve(*args, max_iter=200), fast.solve(*args, max_iter=200)
    assert a.converged == b.converged
    if not a.converged:  # N = 5 below the acceleration limit: neither converges (ipm_backup: OSQP answers it)
        assert N == 5 and name == "accel_below_limit" and a.reason == b.reason
        return
    scale = 1.0 + np.abs(a.x).max()
    its, tol = (0, 1e-9) if N == 50 else (2, 1e-6)
    assert abs(a.iterations - b.iterations) <= its
    assert np.abs(a.x - b.x).max() <= tol * scale
    assert b.residual <= 1e-9 and np.isfinite(b.y).all()
    # Warm from the answer itself, perturbed: again the same iterations.
    warm = (a.x + 0.01, a.y)
    a2, b2 = slow.solve(*args, warm, max_iter=200), fast.solve(*args, warm, max_iter=200)
    assert a2.converged and b2.converged
    assert abs(a2.iterations - b2.iterations) <= its and np.abs(a2.x - b2.x).max() <= tol * scale


def test_compiled_cap_stall_and_deadline():
    ctrl, step, _ = _qp("outside_envelope")
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    fast = BandedIpm(ctrl.layout)
    r = fast.solve(*args, max_iter=3)
    assert r.reason == "iteration cap" and r.iterations == 3 and not r.converged and np.isfinite(r.x).all()
    far = (np.full(ctrl.layout.n, 1e3), np.zeros(ctrl.layout.m))
    slow = BandedIpm(ctrl.layout, compiled=False)
    rs, rf = slow.solve(*args, far, max_iter=100, stall=2), fast.solve(*args, far, max_iter=100, stall=2)
    assert rs.reason == rf.reason and rs.iterations == rf.iterations
    fast.calibrate(*args)
    import time

    r = fast.solve(*args, deadline=time.perf_counter() + 0.5 * fast.iter_cost_s)
    assert r.reason == "deadline" and r.iterations == 0
    r = fast.solve(*args, deadline=math.inf)
    assert r.converged
