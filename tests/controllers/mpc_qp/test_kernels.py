"""The compiled interior point (controllers/mpc_qp/kernels.py) against LAPACK and the numpy method.

Oracles: LAPACK's dgbtrf/dgbtrs and a dense solve for the band LU; the numpy
iterations of BandedIpm (the same method, one array operation at a time) for the
whole solve: the same iteration counts and the same primal to rounding, on
mpc-qp's own QPs where different constraints bind, cold and warm.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.linalg.lapack import dgbtrf, dgbtrs
from test_ipm import OBSERVATIONS, _qp

from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.ipm import BandedIpm

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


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


@pytest.mark.parametrize("M, kl, ku", [(1, 0, 0), (7, 2, 3), (60, 6, 6), (456, 6, 6), (506, 7, 7), (40, 7, 3)])
@pytest.mark.parametrize("diag", [5.0, 1e-3, 0.0])
def test_band_lu_solves_as_lapack_and_dense(M, kl, ku, diag):
    rng = np.random.default_rng(M + kl)
    ab = _band(M, kl, ku, rng, diag)
    K = _dense(ab, M, kl, ku)
    b = rng.standard_normal(M)
    ld = ab.shape[0]
    flat = ab.reshape(-1, order="F").copy()
    piv = np.empty(M, dtype=np.int64)
    ok = kernels.kernels().band_lu(flat, M, kl, ku, ld, piv)
    lu, lpiv, info = dgbtrf(ab.copy(order="F"), kl, ku)
    assert ok == (info == 0)
    if not ok:
        return
    x = b.copy()
    kernels.kernels().band_solve(flat, M, kl, ku, ld, piv, x)
    ref, _ = dgbtrs(lu, kl, ku, b, lpiv)
    assert np.array_equal(piv, lpiv)  # the same pivots: the same algorithm
    assert np.allclose(x, ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(K @ x, b, atol=1e-8 * (1.0 + np.abs(K).max() * np.abs(x).max()))


def _plain_lu_solve(flat, M, kl, ku, ld, b):
    """dgbtf2 and its two solves as plain loops over the band (the kernels' code before their
    written-out bandwidths), in Python: pivots, factors and solution."""
    ab, b, piv, kv, ju = flat.copy(), b.copy(), np.zeros(M, dtype=np.int64), kl + ku, 0
    for j in range(M):
        km, col = min(kl, M - 1 - j), j * ld
        jp = int(np.argmax(np.abs(ab[kv + col:kv + col + km + 1])))  # the first of equal maxima, as the loop
        piv[j] = j + jp
        if ab[kv + jp + col] == 0.0:
            return None
        ju = max(ju, min(j + ku + jp, M - 1))
        for c in range(j, ju + 1):
            p, q = kv + j - c + c * ld, kv + j + jp - c + c * ld
            ab[p], ab[q] = ab[q], ab[p]
        inv = 1.0 / ab[kv + col]
        for i in range(1, km + 1):
            ab[kv + i + col] *= inv
        for c in range(j + 1, ju + 1):
            f = ab[kv + j - c + c * ld]
            if f != 0.0:
                for i in range(1, km + 1):
                    ab[kv + j - c + c * ld + i] -= ab[kv + i + col] * f
    for j in range(M - 1):
        b[j], b[piv[j]] = b[piv[j]], b[j]
        for i in range(1, min(kl, M - 1 - j) + 1):
            if b[j] != 0.0:
                b[j + i] -= ab[kv + i + j * ld] * b[j]
    for j in range(M - 1, -1, -1):
        b[j] /= ab[kv + j * ld]
        if b[j] != 0.0:
            for i in range(1, min(j, kv) + 1):
                b[j - i] -= ab[kv - i + j * ld] * b[j]
    return piv, ab, b


@pytest.mark.parametrize("M, kl, ku", [(60, 6, 6), (556, 6, 6), (506, 7, 7), (40, 7, 3), (30, 2, 5)])
def test_band_lu_is_the_plain_loop_bit_for_bit(M, kl, ku):
    # The compiled LU and solves write the loops over mpc-qp's bandwidths (kl = 6 and 7) out:
    # the same operations on the same values, so the same pivots, factors and solution bit for bit.
    rng = np.random.default_rng(M * 10 + kl)
    ab = _band(M, kl, ku, rng, 1e-3)
    b = rng.standard_normal(M)
    ld = ab.shape[0]
    flat = ab.reshape(-1, order="F").copy()
    ref = _plain_lu_solve(flat, M, kl, ku, ld, b)
    assert ref is not None
    piv = np.empty(M, dtype=np.int64)
    assert kernels.kernels().band_lu(flat, M, kl, ku, ld, piv)
    x = b.copy()
    kernels.kernels().band_solve(flat, M, kl, ku, ld, piv, x)
    assert np.array_equal(piv, ref[0]) and np.array_equal(flat, ref[1]) and np.array_equal(x, ref[2])


@pytest.mark.parametrize("shape, density", [((700, 450), 0.003), ((503, 303), 0.008), ((40, 30), 0.2), ((5, 9), 0.0)])
def test_entry_order_products_are_the_row_and_column_loops_bit_for_bit(shape, density):
    # The compiled products read a sparse matrix entry by entry in its storage order, with each
    # entry's row (CSR: kernels._coo_mul) or column (CSC: kernels._rows), instead of row by row
    # or column by column. Oracle: the plain loops in Python (the sums of scipy's csr_matvec and
    # csc_matvec, in the same order), bit for bit; rows and columns with no entry, signed zeros
    # and cancelling products included.
    rng = np.random.default_rng(shape[0])
    mat = sp.random(*shape, density=density, random_state=rng, format="csr")
    mat.data[::7] = -0.0
    mat.data[1::5] *= -1e8
    mat.sort_indices()
    v = rng.standard_normal(shape[1])
    v[::3] *= 1e8
    ref = np.zeros(shape[0])
    for i in range(shape[0]):
        acc = 0.0
        for e in range(mat.indptr[i], mat.indptr[i + 1]):
            acc += mat.data[e] * v[mat.indices[e]]
        ref[i] = acc
    kernels.kernels()  # binds the module's functions to their compiled forms
    rows = np.repeat(np.arange(shape[0], dtype=mat.indices.dtype), np.diff(mat.indptr))
    out = np.full(shape[0], np.nan)
    kernels._coo_mul(rows, mat.indices, mat.data, v, out)
    assert out.tobytes() == ref.tobytes()
    csc = mat.tocsc()
    csc.sort_indices()
    ref_c = np.zeros(shape[0])
    for c in range(shape[1]):
        for e in range(csc.indptr[c], csc.indptr[c + 1]):
            ref_c[csc.indices[e]] += csc.data[e] * v[c]
    cols = np.repeat(np.arange(shape[1], dtype=csc.indices.dtype), np.diff(csc.indptr))
    lb, ub = ref_c - 1.0, ref_c + 1.0
    ax, below, above = np.empty(shape[0]), np.empty(shape[0]), np.empty(shape[0])
    assert kernels._rows(cols, csc.indices, csc.data, v, lb, ub, ax, below, above, 0.0)
    assert ax.tobytes() == ref_c.tobytes()
    if shape[0] > 1:
        ub[1] = ref_c[1] - 2.0  # a row above its upper bound
        assert not kernels._rows(cols, csc.indices, csc.data, v, lb, ub, ax, below, above, 0.5)
        assert above[1] == ax[1] - ub[1]


def _row_entries(flat, M, kl, ku, r):
    """Positions of row ``r``'s band entries in column-major band storage."""
    c = np.arange(max(0, r - kl), min(M, r + ku + 1))
    return kl + ku + r - c + c * (2 * kl + ku + 1)


@pytest.mark.parametrize("M, kl, ku", [(12, 1, 2), (60, 4, 4), (120, 6, 6), (200, 7, 3)])
@pytest.mark.parametrize("diag", [5.0, 1e-3])
def test_a_restarted_lu_is_the_whole_one_bit_for_bit(M, kl, ku, diag):
    # The banded paths refactorise a candidate's system from the first row in which it differs
    # from the last one factorised (kernels._band_lu_from). Oracle: the whole LU of the new
    # matrix, the same bits and pivots, with row interchanges (a small diagonal), zero entries,
    # changes in one row or several anywhere from the first row to the last, and new matrices
    # that are singular (a zero row).
    rng = np.random.default_rng(7 * M + kl)
    ks = kernels.kernels()
    ld = 2 * kl + ku + 1
    checked = 0
    for trial in range(60):
        old = _band(M, kl, ku, rng, diag).reshape(-1, order="F")
        old[rng.random(old.size) < 0.2] = 0.0
        new = old.copy()
        r0 = int(rng.integers(0, M))
        rows = rng.choice(np.arange(r0, M), size=min(M - r0, 1 + trial % 4), replace=False)
        for r in rows:
            pos = _row_entries(new, M, kl, ku, r)
            new[pos] = rng.standard_normal(pos.size) * (rng.random(pos.size) < 0.8)
        if trial % 10 == 9:
            new[_row_entries(new, M, kl, ku, r0)] = 0.0
        changed = [r for r in range(M) if not np.array_equal(new[_row_entries(new, M, kl, ku, r)],
                                                             old[_row_entries(old, M, kl, ku, r)])]
        fac, piv = old.copy(), np.zeros(M, dtype=np.int64)
        if not changed or not ks.band_lu(fac, M, kl, ku, ld, piv):
            continue
        ref, ref_piv = new.copy(), np.zeros(M, dtype=np.int64)
        ok = ks.band_lu(ref, M, kl, ku, ld, ref_piv)
        j0 = max(0, changed[0] - kl)
        fac[j0 * ld:] = new[j0 * ld:]  # the columns from j0 on from the new matrix, the finished ones kept
        assert ks.band_lu_from(fac, M, kl, ku, ld, piv, j0) == ok
        if ok:
            assert fac.tobytes() == ref.tobytes() and np.array_equal(piv, ref_piv)
        checked += 1
    assert checked >= 30


def test_singular_band_is_reported():
    M, kl, ku = 10, 2, 2
    ab = np.zeros((2 * kl + ku + 1, M), order="F")
    flat = ab.reshape(-1, order="F").copy()
    assert not kernels.kernels().band_lu(flat, M, kl, ku, ab.shape[0], np.empty(M, dtype=np.int64))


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
        # Which way each gives up is rounding: the cap on one CPU, a lost pivot (numerical) on
        # another (seen on an AMD EPYC, the numpy loop's LAPACK band LU).
        assert N == 5 and name == "accel_below_limit"
        assert {a.reason, b.reason} <= {"iteration cap", "numerical"}
        return
    scale = 1.0 + np.abs(a.x).max()
    its, tol = (0, 1e-9) if N == 50 else (2, 1e-6)
    assert abs(a.iterations - b.iterations) <= its
    assert np.abs(a.x - b.x).max() <= tol * scale
    assert b.residual <= 1e-9 and np.isfinite(b.y).all()
    # Warm from the answer itself, perturbed: again the same iterations.
    warm = (a.x + 0.01, a.y)
    for centre in (False, True):  # (the multipliers floored; centred: ipm_warm_centre)
        a2, b2 = (slow.solve(*args, warm, max_iter=200, centre=centre),
                  fast.solve(*args, warm, max_iter=200, centre=centre))
        assert a2.converged and b2.converged
        assert abs(a2.iterations - b2.iterations) <= its and np.abs(a2.x - b2.x).max() <= tol * scale
        assert np.abs(a2.x - a.x).max() <= 1e-6 * scale  # the same optimum as the cold start's


@pytest.mark.parametrize("name", sorted(OBSERVATIONS))
def test_compiled_solve_keeps_its_inputs_and_returns_an_osqp_dual(name):
    # The kernel gathers the start, the bounds and the matrix values itself and returns the dual
    # in OSQP's convention: its inputs (the warm start among them, which a Riccati fallback
    # starts from again) are not modified, the primal is the numpy method's to rounding, and
    # the dual meets stationarity and has the signs of OSQP's convention.
    ctrl, step, _ = _qp(name, 50)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    kept = [np.array(a, copy=True) for a in args]
    slow, fast = BandedIpm(ctrl.layout, compiled=False), BandedIpm(ctrl.layout)
    a = slow.solve(*args, max_iter=200)
    warm = (a.x + 0.01, a.y.copy())
    warm_kept = (warm[0].copy(), warm[1].copy())
    for w in (None, warm):
        r = fast.solve(*args, w, max_iter=200)
        ref = slow.solve(*args, w, max_iter=200)
        assert r.converged and ref.converged and r.iterations == ref.iterations
        assert np.abs(r.x - ref.x).max() <= 1e-9 * (1.0 + np.abs(ref.x).max())
        # Stationarity in OSQP's convention, P x + q + A'y = 0, to the method's tolerance (the
        # multipliers are not unique where bounds, the jerk limit and the dynamics bind together).
        terms = (step.P @ r.x, step.q, step.A.T @ r.y)
        assert np.abs(sum(terms)).max() <= 1e-8 * (1.0 + max(np.abs(t).max() for t in terms))
        # OSQP's signs: a row with only a lower bound has y < 0, one with only an upper bound
        # y > 0 (its side's multiplier, > 0 in the interior point), one with none y = 0.
        lo, up = np.isfinite(step.lbd) & (step.lbd > -1e20), np.isfinite(step.ubd) & (step.ubd < 1e20)
        ineq = np.zeros(lo.size, dtype=bool)
        ineq[fast.ineq] = True
        assert (r.y[ineq & lo & ~up] < 0.0).all() and (r.y[ineq & up & ~lo] > 0.0).all()
        assert (r.y[ineq & ~lo & ~up] == 0.0).all()
    assert all(np.array_equal(a, b) for a, b in zip(args, kept, strict=True))
    assert np.array_equal(warm[0], warm_kept[0]) and np.array_equal(warm[1], warm_kept[1])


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
    # The band LU's iterations are timed too (the cap of a solve the recursion hands to it):
    # dearer than the recursion's, and the measurement leaves the recursion on.
    assert fast.riccati and fast.iter_cost_band_s >= fast.iter_cost_s > 0.0

    r = fast.solve(*args, deadline=time.perf_counter() + 0.5 * fast.iter_cost_s)
    assert r.reason == "deadline" and r.iterations == 0
    r = fast.solve(*args, deadline=math.inf)
    assert r.converged


def _lq_system(N, rng):
    # A random Newton system of the stage form: per stage a PSD 5 x 5 block over
    # (gap, v, a, s, sigma) without a slack-slack entry (stage 0: no slacks), a positive jerk
    # weight, and the dynamics x_{k+1} + F_k x_k + G_k u_k = b_k below x_0 = b_0.
    nx = 3 * (N + 1)
    iu, isg, isv = nx, nx + N, nx + 2 * N
    n, meq = nx + 3 * N, 3 * (N + 1)
    H = np.zeros((n, n))
    Hx = np.zeros((N + 1, 5, 5))
    vx = np.full((N + 1, 5), -1, dtype=np.intp)
    for k in range(N + 1):
        vx[k, :3] = 3 * k + np.arange(3)
        if k > 0:
            vx[k, 3:] = (isg + k - 1, isv + k - 1)
        B = rng.standard_normal((5, 5))
        blk = B @ B.T * (0.0 if k == 0 else 1.0)
        blk[3, 4] = blk[4, 3] = 0.0
        blk[3, 3] += 1.0
        blk[4, 4] += 1.0
        blk[:3, :3] += np.diag(rng.uniform(0.0, 1e6, 3)) * (k > 0)  # barrier-like weights
        Hx[k] = blk
        cols = vx[k][vx[k] >= 0]
        H[np.ix_(cols, cols)] = blk[:cols.size, :cols.size]
    Hx[0, 3, 3] = Hx[0, 4, 4] = 1.0
    Hu = rng.uniform(0.1, 2.0, N)
    vu = iu + np.arange(N, dtype=np.intp)
    H[vu, vu] = Hu
    F = rng.standard_normal((N, 3, 3))
    G = rng.standard_normal((N, 3))
    E = np.zeros((meq, n))
    E[:3, :3] = np.eye(3)
    for k in range(N):
        r = 3 + 3 * k
        E[r:r + 3, vx[k + 1, :3]] = np.eye(3)
        E[r:r + 3, vx[k, :3]] = F[k]
        E[r:r + 3, vu[k]] = G[k]
    return H, E, Hx, Hu, F, G, vx, vu


@pytest.mark.parametrize("N", [1, 2, 5, 50])
def test_riccati_solves_the_stage_system_as_a_dense_solve(N):
    rng = np.random.default_rng(N)
    H, E, Hx, Hu, F, G, vx, vu = _lq_system(N, rng)
    n, meq = H.shape[0], E.shape[0]
    K = np.block([[H, E.T], [E, np.zeros((meq, meq))]])
    rhs = rng.standard_normal(n + meq)
    ref = np.linalg.solve(K, rhs)
    k = kernels.kernels()
    P, Kv, FtPG, rt = np.empty((N + 1, 3, 3)), np.empty((N, 3)), np.empty((N, 3)), np.empty(N)
    assert k.ric_factor(N, Hx, Hu, F, G, P, Kv, FtPG, rt)
    sol = rhs.copy()
    var_pos, eq_pos = np.arange(n, dtype=np.intp), n + np.arange(meq, dtype=np.intp)
    k.ric_solve(N, Hx, F, G, P, Kv, FtPG, rt, vx, vu, var_pos, eq_pos, sol, np.empty((N + 1, 3)), np.empty(N))
    assert np.allclose(sol, ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())
    assert np.abs(K @ sol - rhs).max() <= 1e-8 * (1.0 + np.abs(K).max() * np.abs(sol).max())


def test_riccati_reports_a_non_positive_pivot():
    N = 3
    _, _, Hx, Hu, F, G, _, _ = _lq_system(N, np.random.default_rng(0))
    Hu[1] = -1e9  # r_1 = R_1 + G'P G < 0: the system is not that of a convex QP
    P, Kv, FtPG, rt = np.empty((N + 1, 3, 3)), np.empty((N, 3)), np.empty((N, 3)), np.empty(N)
    assert not kernels.kernels().ric_factor(N, Hx, Hu, F, G, P, Kv, FtPG, rt)


@pytest.mark.parametrize("name", sorted(OBSERVATIONS))
@pytest.mark.parametrize("N", [5, 50, 100])
def test_riccati_iterations_are_the_band_lu_ones(name, N):
    # The two factorisations of the same Newton system: the same iterations, the same primal to
    # rounding (measured: at most 2e-9 relative, N = 100 near a stop; 1e-12 elsewhere), each
    # converged to the method's own tolerance (the stationarity residual covers the dual; the
    # multipliers themselves are not unique where a bound, the jerk limit and the dynamics bind
    # together, and the two differ there by up to 3e-3 relative).
    ctrl, step, _ = _qp(name, N)
    args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
    band, ric = BandedIpm(ctrl.layout, riccati=False), BandedIpm(ctrl.layout)
    assert ric.riccati and not band.riccati
    a, b = band.solve(*args, max_iter=200), ric.solve(*args, max_iter=200)
    if not a.converged:  # N = 5 below the acceleration limit: the band LU's iterates are lost
        assert N == 5 and name == "accel_below_limit"
        return
    assert b.converged and a.iterations == b.iterations
    assert np.abs(a.x - b.x).max() <= 1e-8 * (1.0 + np.abs(a.x).max())
    assert b.residual <= 1e-9 and np.isfinite(b.y).all()
