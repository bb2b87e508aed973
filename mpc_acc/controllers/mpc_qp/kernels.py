r"""mpc-qp's compiled kernels (numba, when installed): one call per solve, sharing one band LU.

Each runs, in one compiled function, a loop that the numpy code runs one array
operation at a time (tens of calls, whose overhead rather than their arithmetic
was most of their cost):

* :func:`solve_qp_kernel`: the whole of
  :meth:`~mpc_acc.controllers.mpc_qp.ipm.BandedIpm.solve`, from the QP's own data
  (its start, bounds and matrix values gathered inside) to the dual in OSQP's
  convention; its loop is Mehrotra's
  predictor-corrector with the same start, step rule, residual updates,
  tolerances, cap and stall rule. Its Newton system is factorised either by the
  band LU below or (the default) by a Riccati recursion over the stages
  (``_ric_factor``, ``_ric_solve``): the two slacks of each stage eliminated, then
  the backward recursion on 3 states and 1 input, about a fifth of the band LU's
  flops and better conditioned on badly scaled QPs;
* :func:`candidates`: the banded path's candidate loop in its fixing form
  (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded`);
* :func:`soft_search`: the soft banded path's search
  (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded_soft`);
* :func:`closed_form`: the closed-form path's plan and certificate
  (:func:`~mpc_acc.controllers.mpc_qp.fastpath.terminal_regulator` and
  :func:`~mpc_acc.controllers.mpc_qp.certificate.first_violation` in one call).

The band LU with partial pivoting is LAPACK's unblocked ``dgbtf2`` algorithm on
the same column-major band storage (the same pivots as ``dgbtrf``), with its two
triangular solves. The iterates and candidates differ from the numpy code's
only by rounding.

numba compiles them on first use and caches the machine code on disk
(``cache=True``), so only the first process on a machine pays the compilation
(10-20 s measured on 2 vCPUs); later processes load them, which with numba's own
start-up costs 0.5-1 s once per process, when the first mpc-qp controller is
built (it runs each kernel once then), never inside the loop.
:data:`AVAILABLE` is False when numba cannot be imported, and the numpy code
runs instead.
"""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace
from typing import Any

import numpy as np

from mpc_acc.controllers.common.horizon import stage_end_speeds  # noqa: F401 - compiled here too (kernels())
from mpc_acc.controllers.mpc_qp.certificate import LIMITS
from mpc_acc.controllers.mpc_qp.fastpath import _jerk_coefficients  # compiled here too (kernels())

__all__ = ["AVAILABLE", "REASONS", "candidates", "closed_form", "kernels", "soft_search", "solve_qp_kernel", "untangle",
           "updated_set"]

REASONS = ("converged", "iteration cap", "stalled", "numerical")
"""The kernel's reason codes 0-3, in :class:`~mpc_acc.controllers.mpc_qp.ipm.IpmResult`'s words."""

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether the compiled kernel can run (numba is imported, and the kernel compiled or loaded from
its cache, only when a compiled solve first runs: other commands do not pay for it)."""


def _coo_mul(rows: Any, indices: Any, data: Any, v: Any, out: Any) -> None:
    # M v for a CSR matrix, its entries visited in their CSR order with each one's row (rows =
    # the row of every entry): the same sums in the same order as the row-by-row loop
    # (0.0 + the row's first product + ...), without its inner loop of 0-3 entries per row,
    # whose exit branch the processor mispredicts (measured: G W with 700 rows and 1000
    # entries 4.5 -> 2.6 us, S x 2.8 -> 1.6 us).
    out[:] = 0.0
    for e in range(data.size):
        out[rows[e]] += data[e] * v[indices[e]]


def _band_lu(ab: Any, M: int, kl: int, ku: int, ld: int, piv: Any) -> bool:
    # K[r, c] is ab[kv + r - c + c * ld]; LAPACK's dgbtf2: partial pivoting, L's multipliers
    # below the diagonal, U in the kv = kl + ku superdiagonals (fill-in included).
    return _band_lu_steps(ab, M, kl, ku, ld, piv, 0, 0)


def _band_lu_from(ab: Any, M: int, kl: int, ku: int, ld: int, piv: Any, j0: int) -> bool:
    # The LU of a matrix that differs from the last one factorised in ab only in rows >= j0 + kl:
    # ab's columns < j0 hold that LU (piv[:j0] its pivots), its columns >= j0 the new matrix
    # (fill rows zero). The steps j < j0 of _band_lu read and write only rows j..j + kl < j0 + kl,
    # where the two matrices agree: their pivots, multipliers and the finished columns < j0 are
    # the new matrix's too. The steps before j0 that reached columns >= j0 (ju >= j0) are applied
    # to them again from those pivots and multipliers, and the elimination goes on from step j0:
    # bit for bit what _band_lu gives from the whole new matrix.
    kv = kl + ku
    ju = 0
    for j in range(j0):
        jp = piv[j] - j
        ju = max(ju, min(j + ku + jp, M - 1))
        if ju < j0:
            continue
        if jp != 0:
            _swap_rows(ab, j, jp, j0, ju, kv, ld)
        _eliminate(ab, j, min(kl, M - 1 - j), j0, ju, kv, ld)
    return _band_lu_steps(ab, M, kl, ku, ld, piv, j0, ju)


def _swap_rows(ab: Any, j: int, jp: int, c0: int, c1: int, kv: int, ld: int) -> None:
    # Step j's row interchange (rows j and j + jp) in columns c0..c1.
    for c in range(c0, c1 + 1):
        p = kv + j - c + c * ld
        q = kv + j + jp - c + c * ld
        tmp = ab[p]
        ab[p] = ab[q]
        ab[q] = tmp


def _eliminate(ab: Any, j: int, km: int, c0: int, c1: int, kv: int, ld: int) -> None:
    # Step j's elimination in columns c0..c1 with the km multipliers of column j. For the full
    # lower bandwidths of mpc-qp's systems (6: the soft and interior-point systems, 7: the banded
    # one) the multipliers are held in locals and each column's update written out: the same
    # operations on the same values (column j's entries are not among those updated), compiled
    # ~1.5x faster than the loop (a band LU of the soft system at N = 50: 73 -> 47 us).
    col = kv + j * ld
    if km == 6 or km == 7:
        m1, m2, m3 = ab[col + 1], ab[col + 2], ab[col + 3]
        m4, m5, m6 = ab[col + 4], ab[col + 5], ab[col + 6]
        m7 = ab[col + 7] if km == 7 else 0.0
        for c in range(c0, c1 + 1):
            base = kv + j - c + c * ld
            f = ab[base]
            if f != 0.0:
                ab[base + 1] -= m1 * f
                ab[base + 2] -= m2 * f
                ab[base + 3] -= m3 * f
                ab[base + 4] -= m4 * f
                ab[base + 5] -= m5 * f
                ab[base + 6] -= m6 * f
                if km == 7:
                    ab[base + 7] -= m7 * f
        return
    for c in range(c0, c1 + 1):
        f = ab[kv + j - c + c * ld]
        if f != 0.0:
            base = kv + j - c + c * ld
            for i in range(1, km + 1):
                ab[base + i] -= ab[i + col] * f


def _band_lu_steps(ab: Any, M: int, kl: int, ku: int, ld: int, piv: Any, j0: int, ju: int) -> bool:
    # _band_lu's elimination steps j0..M-1 (ju: the last column the steps before j0 reached).
    kv = kl + ku
    for j in range(j0, M):
        km = min(kl, M - 1 - j)
        col = j * ld
        jp = 0
        best = abs(ab[kv + col])
        for i in range(1, km + 1):
            v = abs(ab[kv + i + col])
            if v > best:
                best = v
                jp = i
        piv[j] = j + jp
        if best == 0.0:
            return False
        ju = max(ju, min(j + ku + jp, M - 1))
        if jp != 0:
            _swap_rows(ab, j, jp, j, ju, kv, ld)
        if km > 0:
            inv = 1.0 / ab[kv + col]
            for i in range(1, km + 1):
                ab[kv + i + col] *= inv
            _eliminate(ab, j, km, j + 1, ju, kv, ld)
    return True


def _band_solve(ab: Any, M: int, kl: int, ku: int, ld: int, piv: Any, b: Any) -> None:
    # The two triangular solves of _band_lu's factors. The loops over the full bandwidths of
    # mpc-qp's systems (kl = 6 or 7, kv = 12 or 14) run with constant trip counts, which the
    # compiler unrolls: the same operations in the same order (16.5 -> ~15 us at M = 556).
    kv = kl + ku
    for j in range(M - 1):
        p = piv[j]
        if p != j:
            tmp = b[j]
            b[j] = b[p]
            b[p] = tmp
        bj = b[j]
        if bj != 0.0:
            km = min(kl, M - 1 - j)
            c = kv + j * ld
            if km == 6:
                for i in range(1, 7):
                    b[j + i] -= ab[c + i] * bj
            elif km == 7:
                for i in range(1, 8):
                    b[j + i] -= ab[c + i] * bj
            else:
                for i in range(1, km + 1):
                    b[j + i] -= ab[c + i] * bj
    for j in range(M - 1, -1, -1):
        c = kv + j * ld
        b[j] /= ab[c]
        bj = b[j]
        if bj != 0.0:
            top = min(j, kv)
            if top == 12:
                for i in range(1, 13):
                    b[j - i] -= ab[c - i] * bj
            elif top == 14:
                for i in range(1, 15):
                    b[j - i] -= ab[c - i] * bj
            else:
                for i in range(1, top + 1):
                    b[j - i] -= ab[c - i] * bj


def _ric_factor(N: int, Hx: Any, Hu: Any, F: Any, G: Any, P: Any, Kv: Any, FtPG: Any, rt: Any) -> bool:
    # The Newton system's matrix as an LQ problem (see riccati_solve): the slacks eliminated
    # from each stage block (Q_k = H_xx - h_s h_s'/H_ss - h_sigma h_sigma'/H_sigmasigma), then
    # the backward recursion P_N = Q_N, P_k = Q_k + F'P'F - (F'P'G)(G'P'F)/r, r = R_k + G'P'G.
    for k in range(N + 1):
        ds = Hx[k, 3, 3]
        dv = Hx[k, 4, 4]
        if not (ds > 0.0 and dv > 0.0):
            return False
        for i in range(3):
            for j in range(3):
                P[k, i, j] = Hx[k, i, j] - Hx[k, i, 3] * Hx[k, 3, j] / ds - Hx[k, i, 4] * Hx[k, 4, j] / dv
    PF = np.empty((3, 3))
    PG = np.empty(3)
    for k in range(N - 1, -1, -1):
        r = Hu[k]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc += P[k + 1, i, j] * G[k, j]
            PG[i] = acc
            r += G[k, i] * acc
        if not (r > 0.0) or not np.isfinite(r):
            return False
        rt[k] = r
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc += F[k, j, i] * PG[j]
            FtPG[k, i] = acc
            Kv[k, i] = acc / r
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += P[k + 1, i, m] * F[k, m, j]
                PF[i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += F[k, m, i] * PF[m, j]
                P[k, i, j] += acc - FtPG[k, i] * Kv[k, j]
    return True


def _ric_solve(N: int, Hx: Any, F: Any, G: Any, P: Any, Kv: Any, FtPG: Any, rt: Any, vx: Any, vu: Any,
               var_pos: Any, eq_pos: Any, rhs: Any, pw: Any, kap: Any) -> None:
    # Solve [[H, E'], [E, 0]] [dx; dy] = [a; b] in place: a at rhs[var_pos], b at rhs[eq_pos] (the
    # band system's storage, so that the loop reads the solution where it reads the band solve's).
    # E: x_0 = b_init; x_{k+1} + F_k x_k + G_k u_k = b_k. Backward: the multiplier of the row
    # that defines x_k is p_k - P_k x_k; forward: u_k = kappa_k - K_k x_k and the dynamics.
    ax = np.empty(3)
    c = np.empty(3)
    x = np.empty(3)
    xn = np.empty(3)
    for k in range(N, -1, -1):
        for i in range(3):
            v = rhs[var_pos[vx[k, i]]]
            if vx[k, 3] >= 0:
                v -= Hx[k, i, 3] * rhs[var_pos[vx[k, 3]]] / Hx[k, 3, 3]
            if vx[k, 4] >= 0:
                v -= Hx[k, i, 4] * rhs[var_pos[vx[k, 4]]] / Hx[k, 4, 4]
            ax[i] = v
        if k == N:
            for i in range(3):
                pw[N, i] = ax[i]
            continue
        e0 = 3 + 3 * k
        for i in range(3):
            acc = pw[k + 1, i]
            for j in range(3):
                acc -= P[k + 1, i, j] * rhs[eq_pos[e0 + j]]
            c[i] = acc
        ku = rhs[var_pos[vu[k]]]
        for i in range(3):
            ku -= G[k, i] * c[i]
        ku /= rt[k]
        kap[k] = ku
        for i in range(3):
            acc = ax[i] - FtPG[k, i] * ku
            for j in range(3):
                acc -= F[k, j, i] * c[j]
            pw[k, i] = acc
    for i in range(3):
        x[i] = rhs[eq_pos[i]]
    for i in range(3):
        acc = pw[0, i]
        for j in range(3):
            acc -= P[0, i, j] * x[j]
        rhs[eq_pos[i]] = acc
        rhs[var_pos[vx[0, i]]] = x[i]
    for k in range(N):
        u = kap[k]
        for i in range(3):
            u -= Kv[k, i] * x[i]
        e0 = 3 + 3 * k
        for i in range(3):
            acc = rhs[eq_pos[e0 + i]] - G[k, i] * u
            for j in range(3):
                acc -= F[k, i, j] * x[j]
            xn[i] = acc
        for i in range(3):
            acc = pw[k + 1, i]
            for j in range(3):
                acc -= P[k + 1, i, j] * xn[j]
            rhs[eq_pos[e0 + i]] = acc
        rhs[var_pos[vu[k]]] = u
        for s in range(3, 5):
            col = vx[k + 1, s]
            if col >= 0:
                acc = rhs[var_pos[col]]
                for i in range(3):
                    acc -= Hx[k + 1, s, i] * xn[i]
                rhs[var_pos[col]] = acc / Hx[k + 1, s, s]
        for i in range(3):
            rhs[var_pos[vx[k + 1, i]]] = xn[i]
            x[i] = xn[i]


def _ratio(v: Any, dv: Any, cap: float) -> float:
    # The fraction-to-boundary step of positive v along dv: only a falling entry can bind, so
    # only those are divided (the same minimum: dv >= 0 gives a quotient >= 0 >= r).
    r = 0.0
    for i in range(v.size):
        if dv[i] < 0.0:
            q = dv[i] / v[i]
            if q < r:
                r = q
    if r >= 0.0:
        return cap
    return min(cap, -1.0 / r)


def _max_abs(v: Any) -> float:
    m = 0.0
    for i in range(v.size):
        a = abs(v[i])
        if a > m:
            m = a
    return m


def _residuals(P: Any, E: Any, Et: Any, S: Any, St: Any, q: Any, b: Any, h: Any, x: Any, y: Any, z: Any,
               t: Any, rd: Any, re: Any, ri: Any, work: Any) -> float:
    # The stationarity, equality and inequality residuals into rd, re, ri; returns the
    # stationarity's scale, 1 + its largest term (as BandedIpm.solve). P, E, Et, S, St are
    # (rows, indices, data) of the CSR matrices (_coo_mul); work holds three scratch vectors of size n.
    tp, te, tzv = work
    _coo_mul(P[0], P[1], P[2], x, tp)
    _coo_mul(Et[0], Et[1], Et[2], y, te)
    _coo_mul(St[0], St[1], St[2], z, tzv)
    scale = max(_max_abs(tp), _max_abs(te), _max_abs(tzv), _max_abs(q))
    for i in range(rd.size):
        rd[i] = tp[i] + q[i] + te[i] - tzv[i]
    _coo_mul(E[0], E[1], E[2], x, re)
    for i in range(re.size):
        re[i] -= b[i]
    _coo_mul(S[0], S[1], S[2], x, ri)
    for i in range(ri.size):
        ri[i] -= h[i] + t[i]
    return 1.0 + scale


def _solve(M: int, kl: int, ku: int, ld: int, ab0: Any, flat_h: Any, Hp: Any,
           G_row: Any, G_idx: Any, G_val: Any, S_row: Any, S_idx: Any, S_val: Any,
           St_row: Any, St_idx: Any, St_val: Any, P_row: Any, P_idx: Any, P_val: Any,
           E_row: Any, E_idx: Any, E_val: Any, Et_row: Any, Et_idx: Any, Et_val: Any,
           q: Any, b: Any, h: Any, var_pos: Any, eq_pos: Any, x: Any, y: Any, z0: Any,
           floor: float, centre: bool, max_iter: int, stall: int, eps_res: float, eps_mu: float, stall_mu: float,
           step_frac: float, ric: bool, N: int, slot: Any, hs0: Any, vx: Any, vu: Any, Fd: Any, Gd: Any) -> Any:
    n = x.size
    meq = y.size
    ns = h.size
    nh = Hp.size
    tz = np.empty(2 * ns)
    dtz = np.empty(2 * ns)
    t = tz[:ns]
    z = tz[ns:]
    dt = dtz[:ns]
    dz = dtz[ns:]
    z[:] = z0
    Sx = np.empty(ns)
    _coo_mul(S_row, S_idx, S_val, x, Sx)
    for i in range(ns):
        t[i] = max(Sx[i] - h[i], floor)
    if centre and ns > 0:
        # Every complementarity product at the start's mean (BandedIpm.solve's centre).
        mu0 = 0.0
        for i in range(ns):
            mu0 += t[i] * z[i]
        mu0 = mu0 / ns
        for i in range(ns):
            z[i] = mu0 / t[i]
    rd = np.empty(n)
    re = np.empty(meq)
    ri = np.empty(ns)
    work = (np.empty(n), np.empty(n), np.empty(n))
    mats = ((P_row, P_idx, P_val), (E_row, E_idx, E_val), (Et_row, Et_idx, Et_val), (S_row, S_idx, S_val),
            (St_row, St_idx, St_val))

    scale_d = _residuals(*mats, q, b, h, x, y, z, t, rd, re, ri, work)
    ab = np.empty(ab0.size)
    piv = np.empty(M, dtype=np.int64)
    rhs = np.zeros(M)
    W = np.empty(ns)
    GW = np.empty(nh)
    Wri = np.empty(ns)
    buf = np.empty(ns)
    sbuf = np.empty(n)
    dxv = np.empty(n)
    Sd = np.empty(ns)
    rct = np.empty(ns)
    nb = hs0.size
    hs = np.empty(nb)
    Hx = hs[:(N + 1) * 25].reshape((N + 1, 5, 5))
    Hu = hs[(N + 1) * 25:]
    Pr = np.empty((N + 1, 3, 3))
    Kv = np.empty((max(N, 1), 3))
    FtPG = np.empty((max(N, 1), 3))
    rt = np.empty(max(N, 1))
    pw = np.empty((N + 1, 3))
    kap = np.empty(max(N, 1))
    it = 0
    reason = 1
    res = np.inf
    exact = False
    while True:
        mu = 0.0
        for i in range(ns):
            mu += t[i] * z[i]
        mu = mu / ns if ns else 0.0
        if mu <= eps_mu or exact:
            scale_d = _residuals(*mats, q, b, h, x, y, z, t, rd, re, ri, work)
            res = max(_max_abs(rd) / scale_d, _max_abs(re), _max_abs(ri), mu * (eps_res / eps_mu))
            if res <= eps_res:
                reason = 0
                break
            exact = True
        if it >= max_iter:
            reason = 1
            break
        if stall > 0 and it >= stall and mu > stall_mu:
            reason = 2
            break
        it += 1
        for i in range(ns):
            W[i] = z[i] / t[i]
        _coo_mul(G_row, G_idx, G_val, W, GW)
        if ric:
            hs[:] = hs0
            for e in range(nh):
                hs[slot[e]] = Hp[e] + GW[e]
            if not _ric_factor(N, Hx, Hu, Fd, Gd, Pr, Kv, FtPG, rt):
                reason = 3
                break
        else:
            ab[:] = ab0
            for e in range(nh):
                ab[flat_h[e]] = Hp[e] + GW[e]
            if not _band_lu(ab, M, kl, ku, ld, piv):
                reason = 3
                break
        for i in range(meq):
            rhs[eq_pos[i]] = -re[i]
        for i in range(ns):
            Wri[i] = W[i] * ri[i]
            buf[i] = Wri[i] + z[i]
        _coo_mul(St_row, St_idx, St_val, buf, sbuf)
        for i in range(n):
            rhs[var_pos[i]] = -rd[i] - sbuf[i]
        if ric:
            _ric_solve(N, Hx, Fd, Gd, Pr, Kv, FtPG, rt, vx, vu, var_pos, eq_pos, rhs, pw, kap)
        else:
            _band_solve(ab, M, kl, ku, ld, piv, rhs)
        for i in range(n):
            dxv[i] = rhs[var_pos[i]]
        _coo_mul(S_row, S_idx, S_val, dxv, Sd)
        for i in range(ns):
            dt[i] = Sd[i] + ri[i]
            dz[i] = -z[i] - W[i] * dt[i]
        aa = _ratio(tz, dtz, 1.0)
        mu_aff = 0.0
        for i in range(ns):
            mu_aff += (t[i] + aa * dt[i]) * (z[i] + aa * dz[i])
        mu_aff /= ns
        sigma = (mu_aff / mu) ** 3 if mu > 0.0 else 0.0
        for i in range(ns):
            rct[i] = (sigma * mu - dt[i] * dz[i]) / t[i] - z[i]
            buf[i] = Wri[i] - rct[i]
        _coo_mul(St_row, St_idx, St_val, buf, sbuf)
        for i in range(meq):
            rhs[eq_pos[i]] = -re[i]
        for i in range(n):
            rhs[var_pos[i]] = -rd[i] - sbuf[i]
        if ric:
            _ric_solve(N, Hx, Fd, Gd, Pr, Kv, FtPG, rt, vx, vu, var_pos, eq_pos, rhs, pw, kap)
        else:
            _band_solve(ab, M, kl, ku, ld, piv, rhs)
        finite = True
        for i in range(n):
            dxv[i] = rhs[var_pos[i]]
            if not np.isfinite(dxv[i]):
                finite = False
        _coo_mul(S_row, S_idx, S_val, dxv, Sd)
        for i in range(ns):
            dt[i] = Sd[i] + ri[i]
            dz[i] = rct[i] - W[i] * dt[i]
        a = step_frac * _ratio(tz, dtz, 1.0 / step_frac)
        if not np.isfinite(a) or not finite:
            reason = 3
            break
        for i in range(n):
            x[i] += a * dxv[i]
        for i in range(meq):
            y[i] += a * rhs[eq_pos[i]]
        for i in range(2 * ns):
            tz[i] += a * dtz[i]
        keep = 1.0 - a
        for i in range(n):
            rd[i] *= keep
        for i in range(meq):
            re[i] *= keep
        for i in range(ns):
            ri[i] *= keep
    return it, reason, res, z.copy()


def _solve_qp(M: int, kl: int, ku: int, ld: int, ab0: Any, flat_h: Any, Hp: Any,
              G_row: Any, G_idx: Any, G_val: Any, S_row: Any, S_idx: Any, S_val: Any,
              St_row: Any, St_idx: Any, St_val: Any, P_row: Any, P_idx: Any, P_val: Any,
              E_row: Any, E_idx: Any, E_src: Any, Et_row: Any, Et_idx: Any, Et_src: Any, Ax: Any,
              q: Any, lb: Any, ub: Any, eq: Any, lower: Any, upper: Any, row: Any, sign: Any,
              var_pos: Any, eq_pos: Any, x_warm: Any, y_warm: Any, warm: bool,
              floor: float, centre: bool, max_iter: int, stall: int, eps_res: float, eps_mu: float, stall_mu: float,
              step_frac: float, ric: bool, N: int, slot: Any, hs0: Any, vx: Any, vu: Any,
              F_src: Any, G_src: Any) -> Any:
    # BandedIpm.solve's compiled call from the QP's own data: gathers E's, E''s and the
    # stages' dynamics values from A's, the one-sided bounds h, the rows' rhs b and the start
    # (warm: x_warm, the equality part and the sides' multipliers of the OSQP-convention
    # dual y_warm, at least floor, centred when centre; cold: zero, zero and floor), runs _solve, and returns
    # (iterations, reason, residual, x, w) with w the dual in OSQP's convention. The same
    # values as the numpy expressions it replaces (gathers, negations, np.maximum, and
    # np.bincount's summation in index order); the inputs are not modified.
    n = q.size
    meq = eq.size
    nl = lower.size
    ns = nl + upper.size
    Ev = np.empty(E_src.size)
    for i in range(E_src.size):
        Ev[i] = Ax[E_src[i]]
    Etv = np.empty(Et_src.size)
    for i in range(Et_src.size):
        Etv[i] = Ax[Et_src[i]]
    Fd = np.zeros(F_src.shape)
    Gd = np.zeros(G_src.shape)
    if ric:
        for k in range(F_src.shape[0]):
            for i in range(3):
                e = G_src[k, i]
                if e >= 0:
                    Gd[k, i] = Ax[e]
                for j in range(3):
                    e = F_src[k, i, j]
                    if e >= 0:
                        Fd[k, i, j] = Ax[e]
    h = np.empty(ns)
    for i in range(nl):
        h[i] = lb[lower[i]]
    for i in range(upper.size):
        h[nl + i] = -ub[upper[i]]
    b = np.empty(meq)
    for i in range(meq):
        b[i] = lb[eq[i]]
    z0 = np.empty(ns)
    if warm:
        x = x_warm.copy()
        y = np.empty(meq)
        for i in range(meq):
            y[i] = y_warm[eq[i]]
        for i in range(ns):
            v = -sign[i] * y_warm[row[i]]
            z0[i] = v if (v > floor or v != v) else floor
    else:
        x = np.zeros(n)
        y = np.zeros(meq)
        for i in range(ns):
            z0[i] = floor
    centred = centre and warm
    it, code, res, z = _solve(M, kl, ku, ld, ab0, flat_h, Hp, G_row, G_idx, G_val, S_row, S_idx, S_val,
                              St_row, St_idx, St_val, P_row, P_idx, P_val, E_row, E_idx, Ev, Et_row, Et_idx, Etv,
                              q, b, h, var_pos, eq_pos, x, y, z0, floor, centred, max_iter, stall, eps_res,
                              eps_mu, stall_mu, step_frac, ric, N, slot, hs0, vx, vu, Fd, Gd)
    w = np.zeros(lb.size)
    for i in range(ns):
        w[row[i]] += -sign[i] * z[i]
    for i in range(meq):
        w[eq[i]] = y[i]
    return it, code, res, x, w


def _rows(A_col: Any, A_idx: Any, A_val: Any, x: Any, lb: Any, ub: Any, ax: Any, below: Any, above: Any,
          row_tol: float) -> bool:
    # A x (CSC, its entries in their CSC order with each one's column A_col: the same sums in
    # the same order as scipy's csc_matvec column by column, without its inner loop of 2-6
    # entries, as _coo_mul) and each row's violation of its bounds; returns whether every row
    # is within row_tol (NaN is not).
    ax[:] = 0.0
    for e in range(A_val.size):
        ax[A_idx[e]] += A_val[e] * x[A_col[e]]
    ok = True
    for r in range(lb.size):
        below[r] = lb[r] - ax[r]
        above[r] = ax[r] - ub[r]
        if not (below[r] <= row_tol and above[r] <= row_tol):
            ok = False
    return ok


def _wrong_signs(lam: Any, lower: Any, upper: Any, dual_tol: float, wrong: Any) -> bool:
    # Active rows whose multiplier has the wrong sign (certificate.wrong_signs); returns whether any.
    found = False
    for i in range(lam.size):
        w = (lower[i] and lam[i] > dual_tol) or (upper[i] and lam[i] < -dual_tol)
        wrong[i] = w
        if w:
            found = True
    return found


def untangle(lower: Any, upper: Any, acc_pos: Any, jerk_pos: Any) -> bool:
    """Drop the jerk rows that an active set makes dependent (in place); returns whether it dropped one.

    ``a_{k+1} = a_k + h_k u_k``: a set that fixes ``a_k`` (``a_0`` always: the initial
    state; a later one by its acceleration row, or by ``a_{k-1}`` and ``u_{k-1}``), the
    jerk ``u_k`` and the acceleration row of ``a_{k+1}`` holds one equation too many. Its
    KKT system is singular, and the factorisation returns a point that violates the
    active rows themselves, which no update then changes: measured on us06 at
    dt = 0.05, 76 of the banded path's 226 give-ups. The jerk row goes (the acceleration
    row was the one violated, by a jerk held too long); the certificate still decides
    whether the next candidate is the optimum. The acceleration and jerk rows left are
    independent: between two fixed accelerations at least one jerk is free. (A set that
    the factorisation finds exactly singular still ends the step: untangling and trying
    again there measured more candidates and more interior-point steps behind leaders
    braking at 8-10 m/s^2, and no fewer elsewhere.)

    ``acc_pos[k]``, ``jerk_pos[k]``: the positions of ``a_{k+1}``'s and ``u_k``'s rows in
    ``lower``/``upper``.
    """
    dropped = False
    fixed = True  # a_k is fixed by the set (a_0: the initial state)
    for k in range(jerk_pos.size):
        a = acc_pos[k]
        j = jerk_pos[k]
        acc = lower[a] or upper[a]
        jk = lower[j] or upper[j]
        if acc and fixed and jk:
            lower[j] = False
            upper[j] = False
            jk = False
            dropped = True
        fixed = acc or (fixed and jk)
    return dropped


def updated_set(lower: Any, upper: Any, wrong: Any, rows: Any, below: Any, above: Any, row_tol: float,
                acc_pos: Any, jerk_pos: Any) -> tuple[Any, Any]:
    """The primal-dual active-set update in numpy (the compiled loops' ``_update``), as new arrays.

    Violated rows enter, wrong-signed ones leave, then :func:`untangle` drops the
    dependent jerk rows. ``rows``: the QP rows of the set's entries (``below`` and
    ``above`` are per QP row).
    """
    new_lower = (lower & ~wrong) | (below[rows] > row_tol)
    new_upper = (upper & ~wrong) | (above[rows] > row_tol)
    untangle(new_lower, new_upper, acc_pos, jerk_pos)
    return new_lower, new_upper


def _update(lower: Any, upper: Any, wrong: Any, rows: Any, below: Any, above: Any, row_tol: float,
            acc_pos: Any, jerk_pos: Any) -> bool:
    # The primal-dual active-set update: violated rows enter, wrong-signed ones leave, then the
    # dependent jerk rows go (untangle); returns whether the set changed.
    old_l = lower.copy()
    old_u = upper.copy()
    for i in range(lower.size):
        r = rows[i]
        lower[i] = (lower[i] and not wrong[i]) or below[r] > row_tol
        upper[i] = (upper[i] and not wrong[i]) or above[r] > row_tol
    untangle(lower, upper, acc_pos, jerk_pos)
    for i in range(lower.size):
        if lower[i] != old_l[i] or upper[i] != old_u[i]:
            return True
    return False


def _restart_at(lower: Any, upper: Any, done: Any, first_row: Any, M: int, kl: int, have: bool) -> int:
    # The step that the LU of the active set (lower | upper) starts from (_band_lu_from) when
    # the buffers hold that of the set ``done`` (have): the first row the change reaches
    # (first_row[i]: the first row candidate i's entries are in) less kl; M when the set is
    # ``done`` (its LU is there); 0 without an LU.
    if not have:
        return 0
    r0 = M
    for i in range(lower.size):
        if (lower[i] or upper[i]) != done[i] and first_row[i] < r0:
            r0 = first_row[i]
    return M if r0 == M else max(0, r0 - kl)


def _guess(guesses: Any, gi: int, lower: Any, upper: Any) -> None:
    for i in range(lower.size):
        lower[i] = guesses[gi, 0, i]
        upper[i] = guesses[gi, 1, i]


def _candidates(M: int, kl: int, ku: int, ld: int, base: Any, fx_flat: Any, fx_owner: Any, fx_col: Any,
                stat: Any, fx_diag: Any, fx_pos: Any, eq_pos: Any, eq_rows: Any, var_pos: Any, variables: Any,
                A_col: Any, A_idx: Any, A_val: Any, br: Any, soft_start: int, lb: Any, ub: Any,
                lower: Any, upper: Any, tries: int, row_tol: float, dual_tol: float,
                x: Any, lam: Any, sol: Any, below: Any, above: Any, wrong: Any, ab: Any, piv: Any,
                reuse: bool, factored: Any, acc_pos: Any, jerk_pos: Any) -> Any:
    # The banded path's candidate loop in the fixing form (BandedPath.try_solve): factorise the
    # system of the active set (lower | upper), solve it, check every row and the multipliers'
    # signs, update the set. Returns (code, tried, valid): code 0 accepted (x, lam, sol hold it),
    # 1 a soft or slack row violated (below, above, wrong hold that candidate), 2 given up,
    # 3 given up on a cycle;
    # valid: ab and piv hold the LU of the set in ``factored``. With ``reuse`` they hold that
    # of ``factored`` on this base already (the last call's): the first candidate's starts from
    # it. An update back to a set tried before is a cycle (the updates are deterministic): given
    # up at once.
    m = lb.size
    nb = br.size
    ax = np.empty(m)
    visited = np.empty((max(tries, 1), nb), dtype=np.int8)
    have = reuse
    tried = 0
    while tried < tries:
        for e in range(nb):
            visited[tried, e] = (1 if lower[e] else 0) + (2 if upper[e] else 0)
        tried += 1
        # A set's system differs from base in the rows of its fixed variables only: against the
        # factorised set, the LU starts again from the first row that changed (_band_lu_from).
        j0 = _restart_at(lower, upper, factored, fx_pos, M, kl, have)
        if j0 < M:
            start = j0 * ld
            ab[start:] = base[start:]
            for e in range(fx_flat.size):
                j = fx_owner[e]
                if (lower[j] or upper[j]) and fx_flat[e] >= start:
                    ab[fx_flat[e]] = 0.0
            for e in range(nb):
                on = lower[e] or upper[e]
                factored[e] = on
                if on and fx_diag[e] >= start:
                    ab[fx_diag[e]] = 1.0
            if not (_band_lu_from(ab, M, kl, ku, ld, piv, j0) if j0 > 0 else _band_lu(ab, M, kl, ku, ld, piv)):
                return 2, tried, False
            have = True
        sol[:] = 0.0
        for i in range(eq_pos.size):
            sol[eq_pos[i]] = lb[eq_rows[i]]
        for e in range(nb):
            if upper[e]:
                sol[fx_pos[e]] = ub[br[e]]
            elif lower[e]:
                sol[fx_pos[e]] = lb[br[e]]
        _band_solve(ab, M, kl, ku, ld, piv, sol)
        for i in range(M):
            if not np.isfinite(sol[i]):
                return 2, tried, True
        x[:] = 0.0
        for i in range(variables.size):
            x[variables[i]] = sol[var_pos[i]]
        ok = _rows(A_col, A_idx, A_val, x, lb, ub, ax, below, above, row_tol)
        lam[:] = 0.0
        for e in range(fx_flat.size):
            j = fx_owner[e]
            if lower[j] or upper[j]:
                lam[j] -= stat[e] * sol[fx_col[e]]
        any_wrong = _wrong_signs(lam, lower, upper, dual_tol, wrong)
        if ok and not any_wrong:
            return 0, tried, True
        for r in range(soft_start, m):
            if not (below[r] <= row_tol and above[r] <= row_tol):
                return 1, tried, True
        if not _update(lower, upper, wrong, br, below, above, row_tol, acc_pos, jerk_pos):
            return 2, tried, True
        for k in range(tried):
            same = True
            for e in range(nb):
                if visited[k, e] != (1 if lower[e] else 0) + (2 if upper[e] else 0):
                    same = False
                    break
            if same:
                return 3, tried, True
    return 2, tried, True


def _soft_search(M: int, kl: int, ku: int, ld: int, base: Any, cons_flat: Any, cons_mult: Any, cons_vals: Any,
                 mdiag_flat: Any, stat_flat: Any, stat_fix: Any, stat_scale: Any, stat_vals: Any, stat_col: Any,
                 fix_diag: Any, coef: Any, mi: Any, fi: Any, bound_pos: Any, fix_pos: Any, var_pos: Any,
                 eq_pos: Any, eq_rows: Any, q: Any, q_fix: Any, A_col: Any, A_idx: Any, A_val: Any, cand: Any,
                 lb: Any, ub: Any, lb_c: Any, ub_c: Any, soft_idx: Any, slack_of_soft: Any, guesses: Any,
                 budget: int, reg: float, conflict: float, row_tol: float, dual_tol: float,
                 lower: Any, upper: Any, x: Any, lam: Any, sol: Any, ab: Any, piv: Any, fset: Any,
                 reuse: bool, minrow: Any, acc_pos: Any, jerk_pos: Any) -> Any:
    # The soft banded path's search (BandedSoftPath._search): the guesses in order, then
    # primal-dual updates, within ``budget`` candidates, each one factorisation of the
    # regularised system of its active set. Returns (code, factorisations, valid): code 0
    # accepted (lower, upper, x, lam, sol hold it), 2 given up; valid: ab and piv hold the LU
    # of the set in fset. With ``reuse`` they hold it on this base already (the last call's).
    # minrow: the first row of the system each candidate row's entries reach (a set's LU starts
    # again from the first row that changed since the last one factorised, _band_lu_from; not
    # at all for that same set).
    n = x.size
    m = lb.size
    nc = cand.size
    ng = guesses.shape[0]
    ax = np.empty(m)
    below = np.empty(m)
    above = np.empty(m)
    bound = np.empty(nc)
    g = np.empty(fi.size)
    wrong = np.empty(nc, dtype=np.bool_)
    gi = 1
    _guess(guesses, 0, lower, upper)
    made = 0
    have = reuse  # whether ab holds the LU of the set in fset
    for _ in range(budget):
        j0 = _restart_at(lower, upper, fset, minrow, M, kl, have)
        if j0 < M:
            start = j0 * ld
            ab[start:] = base[start:]
            for e in range(cons_flat.size):
                j = mi[cons_mult[e]]
                if (lower[j] or upper[j]) and cons_flat[e] >= start:
                    ab[cons_flat[e]] = cons_vals[e]
            for k in range(mi.size):
                if (lower[mi[k]] or upper[mi[k]]) and mdiag_flat[k] >= start:
                    ab[mdiag_flat[k]] = -reg
            for e in range(stat_flat.size):
                j = fi[stat_fix[e]]
                if (lower[j] or upper[j]) and stat_flat[e] >= start:
                    ab[stat_flat[e]] *= stat_scale[e]
            for k in range(fi.size):
                if (lower[fi[k]] or upper[fi[k]]) and fix_diag[k] >= start:
                    ab[fix_diag[k]] += coef[k]
            made += 1
            if not (_band_lu_from(ab, M, kl, ku, ld, piv, j0) if j0 > 0 else _band_lu(ab, M, kl, ku, ld, piv)):
                have = False
                if gi >= ng:
                    break
                _guess(guesses, gi, lower, upper)
                gi += 1
                continue
            for i in range(nc):
                fset[i] = lower[i] or upper[i]
            have = True
        for i in range(nc):
            bound[i] = ub_c[i] if upper[i] else (lb_c[i] if lower[i] else 0.0)
        sol[:] = 0.0
        for i in range(n):
            sol[var_pos[i]] = -q[i]
        for i in range(eq_pos.size):
            sol[eq_pos[i]] = lb[eq_rows[i]]
        for k in range(mi.size):
            sol[bound_pos[k]] = bound[mi[k]]
        for k in range(fi.size):
            j = fi[k]
            if lower[j] or upper[j]:
                sol[fix_pos[k]] = bound[j] + reg * sol[fix_pos[k]] / coef[k]
        _band_solve(ab, M, kl, ku, ld, piv, sol)
        finite = True
        for i in range(M):
            if not np.isfinite(sol[i]):
                finite = False
        if not finite:
            break
        for i in range(n):
            x[i] = sol[var_pos[i]]
        g[:] = 0.0
        for e in range(stat_fix.size):
            g[stat_fix[e]] += stat_vals[e] * sol[stat_col[e]]
        lam[:] = 0.0
        for k in range(mi.size):
            lam[mi[k]] = sol[bound_pos[k]]
        for k in range(fi.size):
            j = fi[k]
            lam[j] = (-q_fix[k] - g[k]) / coef[k] if (lower[j] or upper[j]) else 0.0
        clash = False
        for i in range(nc):
            if not (abs(lam[i]) <= conflict):  # NaN too
                clash = True
        if clash:
            # A soft row held hard (its slack at zero) that the other rows contradict: free
            # its slack; any other conflict: the next guess, or the end.
            freed = False
            for k in range(soft_idx.size):
                si = soft_idx[k]
                if lower[si] or upper[si]:
                    sl = slack_of_soft[k]
                    if lower[sl] and abs(lam[sl]) > conflict:
                        lower[sl] = False
                        freed = True
            if freed:
                continue
            if gi < ng:
                _guess(guesses, gi, lower, upper)
                gi += 1
                continue
            break
        ok = _rows(A_col, A_idx, A_val, x, lb, ub, ax, below, above, row_tol)
        any_wrong = _wrong_signs(lam, lower, upper, dual_tol, wrong)
        if ok and not any_wrong:
            return 0, made, have
        if gi < ng:
            _guess(guesses, gi, lower, upper)
            gi += 1
            continue
        if not _update(lower, upper, wrong, cand, below, above, row_tol, acc_pos, jerk_pos):
            break
    return 2, made, have


_KERNELS: SimpleNamespace | None = None


def _closed_form(h: Any, tk: Any, gap0: float, v0: float, a0: float, xl: Any, gref: float, vlN: float, alN: float,
                 ws: float, wv: float, wa: float, w_u: float, c: float, a_lo: Any, a_hi: Any, jl: Any, tg: float,
                 v_set: float, tol: float, gap: Any, v: Any, a: Any, u: Any) -> int:
    # fastpath.terminal_regulator into gap, v, a, u, then certificate.first_violation: the index
    # in LIMITS of the first limit the plan does not meet with margin tol, -1 if none.
    _regulator(h, tk, gap0, v0, a0, xl, gref, vlN, alN, ws, wv, wa, w_u, c, gap, v, a, u)
    return _violation(gap, v, a, u, a_lo, a_hi, jl, tg, v_set, tol)


def _regulator(h: Any, tk: Any, gap0: float, v0: float, a0: float, xl: Any, gref: float, vlN: float, alN: float,
               ws: float, wv: float, wa: float, w_u: float, c: float, gap: Any, v: Any, a: Any, u: Any) -> None:
    # fastpath.terminal_regulator (leader positions xl instead of their differences) into gap,
    # v, a, u: the same algebra, its moments and the jerk's polynomial summed stage by stage
    # where numpy's dot products sum in BLAS's order.
    N = h.size
    T = tk[N]
    Sm2 = 0.0
    Sm = 0.0
    S3 = 0.0
    sdx = 0.0
    S5 = 0.0
    for k in range(N):
        hh = 0.5 * h[k]
        m = (T + hh) - tk[k + 1]
        x3 = hh * hh / 3.0
        y0 = x3 * h[k]
        Sm2 += m * m * y0
        Sm += m * y0
        S3 += y0
        sdx += xl[k + 1] - xl[k]
        S5 += x3 * y0
    qa, qb, qc = _jerk_coefficients(T, Sm2, Sm, S3, sdx, S5, gap0, v0, a0, gref, vlN, alN, ws, wv, wa, w_u, c)
    gap[0] = gap0
    v[0] = v0
    a[0] = a0
    for k in range(N):
        hk = h[k]
        hh = 0.5 * hk
        m = (T + hh) - tk[k + 1]
        x3 = hh * hh / 3.0
        uk = qa * (m * m) + qb * m + qc + qa * x3
        u[k] = uk
        a[k + 1] = a[k] + uk * hk
        v[k + 1] = v[k] + (a[k] + a[k + 1]) * hh
        gap[k + 1] = gap[k] + ((xl[k + 1] - xl[k]) - (v[k] + v[k + 1]) * hh + uk * (x3 * hk))


def _violation(gap: Any, v: Any, a: Any, u: Any, a_lo: Any, a_hi: Any, jl: Any, tg: float, v_set: float,
               tol: float) -> int:
    # certificate.first_violation on per-stage bounds: the index in LIMITS of the first limit
    # the plan does not meet with margin tol at a stage end 1..N, -1 if none (NaN meets none).
    N = u.size
    for k in range(N):
        if not (a[k + 1] - a_lo[k] >= tol):
            return 0
    for k in range(N):
        if not (a_hi[k] - a[k + 1] >= tol):
            return 1
    for k in range(N):
        if not (jl[k] - abs(u[k]) >= tol):
            return 2
    for k in range(N):
        if not (v[k + 1] >= tol):
            return 3
    for k in range(N):
        if not (gap[k + 1] - tg * v[k + 1] >= tol):
            return 4
    for k in range(N):
        if not (v_set - v[k + 1] >= tol):
            return 5
    return -1


def _leader_rows(v_l: float, a_l: float, t: Any, t_accel: float, stop_tol: float, P: float, tau_d: float,
                 quad: float, gap0: float, v0: float, a0: float, zr: Any, lb: Any, ub: Any, r_dyn: int) -> Any:
    # StepData._bounds' leader part in one call: leader_prediction(v_l, a_l, t, t_accel, stop_tol)
    # (x0 None) with the same branches and the same operations in the same order, so the same
    # values bit for bit (IEEE + - * / round alike; t, the grid's stage ends, is finite); then
    # z_ref's speeds, accelerations, the targets' headway Headway.equilibrium(vl[1:]) and its
    # gap0, and the initial-state and gap-dynamics rows of lb and ub. Returns (xl, vl, al).
    n = t.size
    xl = np.empty(n)
    vl = np.empty(n)
    al = np.empty(n)
    vs = v_l
    if 0.0 > v_l:  # max(v_l, 0.0)
        vs = 0.0
    if a_l == 0.0:
        for i in range(n):
            xl[i] = vs * t[i]
            vl[i] = vs
            al[i] = 0.0
    else:
        t_end = 0.0
        if n > 0:
            t_end = t[0]
            for i in range(1, n):
                if t[i] > t_end:
                    t_end = t[i]
        if (a_l > 0.0 and t_end < t_accel) or (a_l < 0.0 and t_end < vs / -a_l - stop_tol):
            c = 0.5 * a_l
            for i in range(n):
                ti = t[i]
                xl[i] = vs * ti + c * ti * ti
                vl[i] = vs + a_l * ti
                al[i] = a_l
        elif a_l > 0.0:
            for i in range(n):
                ti = t[i]
                ta = ti if ti < t_accel else t_accel  # np.minimum (neither is NaN)
                xl[i] = vs * ti + a_l * ta * (ti - 0.5 * ta)
                vl[i] = vs + a_l * ta
                al[i] = a_l if ti < t_accel else 0.0
        else:
            t_stop = vs / -a_l
            c = 0.5 * a_l
            for i in range(n):
                ti = t[i]
                ts = ti if ti < t_stop else t_stop  # np.minimum (t_stop may be NaN: so is ts)
                moving = ti < t_stop - stop_tol
                xl[i] = vs * ts + c * ts * ts
                vl[i] = vs + a_l * ts if moving else 0.0
                al[i] = a_l if moving else 0.0
    for k in range(n):
        zr[1 + 3 * k] = vl[k]
        zr[2 + 3 * k] = al[k]
    for k in range(1, n):
        w = vl[k]
        zr[3 * k] = P + w * (tau_d + w * quad)
    zr[0] = gap0
    lb[0] = ub[0] = gap0
    lb[1] = ub[1] = v0
    lb[2] = ub[2] = a0
    for k in range(n - 1):
        d = xl[k + 1] - xl[k]
        lb[r_dyn + 3 * k] = d
        ub[r_dyn + 3 * k] = d
    return xl, vl, al


def _nonpositive(x: Any, n: int) -> bool:
    # Whether x[:n] <= 0 everywhere, False at a NaN: float(np.maximum.reduce(x[:n])) <= 0 (n > 0), the
    # parametric maps' certificate, without numpy's dispatch (~1 us of a ~16 us step).
    for i in range(n):
        if not x[i] <= 0.0:
            return False
    return True


def kernels() -> SimpleNamespace:
    """The compiled functions, compiled or loaded on first call.

    The callers' (``solve_qp``, ``candidates``, ``soft_search``, ``closed_form``,
    ``stage_end_speeds``: the speed floor's loop, ``nonpositive``: the parametric
    maps' certificate, ``leader_rows``: the step's leader prediction and the rows it sets) and parts the tests check
    (``band_lu``, ``band_lu_from``, ``band_solve``, ``ric_factor``, ``ric_solve``,
    ``regulator``, ``violation``).
    """
    global _KERNELS
    if _KERNELS is None:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        # Each function calls the others through this module's globals: rebind them compiled.
        g = globals()
        for name in ("_coo_mul", "_swap_rows", "_eliminate", "_band_lu_steps", "_band_lu_from", "_band_lu",
                     "_band_solve", "_ric_factor", "_ric_solve", "_ratio", "_max_abs", "_residuals", "_solve",
                     "_solve_qp", "_rows", "_wrong_signs", "untangle", "_update", "_restart_at", "_guess",
                     "_candidates", "_soft_search", "_jerk_coefficients", "_regulator", "_violation", "_closed_form",
                     "stage_end_speeds", "_nonpositive", "_leader_rows"):
            g[name] = jit(g[name])
        _KERNELS = SimpleNamespace(solve_qp=g["_solve_qp"], candidates=g["_candidates"],
                                   soft_search=g["_soft_search"], closed_form=g["_closed_form"],
                                   band_lu=g["_band_lu"], band_lu_from=g["_band_lu_from"], band_solve=g["_band_solve"],
                                   ric_factor=g["_ric_factor"], ric_solve=g["_ric_solve"],
                                   regulator=g["_regulator"], violation=g["_violation"],
                                   stage_end_speeds=g["stage_end_speeds"], nonpositive=g["_nonpositive"],
                                   leader_rows=g["_leader_rows"])
    return _KERNELS


def solve_qp_kernel(*args: Any) -> tuple[int, str, float, np.ndarray, np.ndarray]:
    """Run the compiled loop on a QP's own data (its inputs are not modified).

    Returns ``(iterations, reason, residual, x, w)``, ``w`` the dual in OSQP's
    convention; the arguments are those of the private ``_solve_qp``, assembled by
    :meth:`~mpc_acc.controllers.mpc_qp.ipm.BandedIpm.solve`.
    """
    it, code, res, x, w = kernels().solve_qp(*args)
    return int(it), REASONS[int(code)], float(res), x, w


def closed_form(*args: Any) -> str | None:
    """The compiled closed-form plan and its certificate (the plan arrays in the arguments are filled).

    Returns the first limit of :data:`~mpc_acc.controllers.mpc_qp.certificate.LIMITS`
    the plan does not meet with the margin, or None; the arguments are those of the
    private ``_closed_form``, assembled by
    :class:`~mpc_acc.controllers.mpc_qp.paths.closed_form.ClosedFormPath`.
    """
    code = int(kernels().closed_form(*args))
    return None if code < 0 else LIMITS[code]


def candidates(*args: Any) -> tuple[int, int, bool]:
    """Run the banded path's compiled candidate loop (its output arrays are filled in place).

    Returns ``(code, tried, valid)``: code 0 a candidate was accepted, 1 a soft or slack
    row was violated, 2 given up, 3 given up because an update returned to a set tried
    before (a cycle); valid: the LU buffers hold the factors of the set in
    ``factored``. The arguments are those of the private ``_candidates``, assembled by
    :class:`~mpc_acc.controllers.mpc_qp.paths.banded.BandedPath`.
    """
    code, tried, valid = kernels().candidates(*args)
    return int(code), int(tried), bool(valid)


def soft_search(*args: Any) -> tuple[int, int, bool]:
    """Run the soft banded path's compiled search (its output arrays are filled in place).

    Returns ``(code, factorisations, valid)``: code 0 a candidate was accepted, 2 given
    up; valid: the LU buffers hold the factors of the set in ``fset``. The arguments are
    those of the private ``_soft_search``, assembled by
    :class:`~mpc_acc.controllers.mpc_qp.paths.banded_soft.BandedSoftPath`.
    """
    code, made, valid = kernels().soft_search(*args)
    return int(code), int(made), bool(valid)
