r"""Analytic fast path for the approach phase of the mpc-qp receding-horizon QP.

During an approach (leader present, ``T_rem >= N dt``) the QP of
:mod:`mpc_acc.controllers.mpc_qp.controller` tracks only the last stage, so apart from its
inequalities it is a terminal regulator: minimise

.. math::

    \sum_k w_u h_k u_k^2 + w_s (e_g - c\, e_v)^2 + w_v e_v^2 + w_a e_a^2

over the jerks ``u_k`` held over stages of length ``h_k`` of the exact
zero-order-hold triple integrator, where ``e = (gap_N - gref_N, v_N - vl_N,
a_N - al_N)`` is the terminal deviation from the target following state and
``c`` the headway slope. This module solves that equality-constrained problem
in closed form and certifies whether the result also satisfies the QP's
inequalities; if it does, it *is* the QP's solution (see below).

Derivation
----------
The jerk ``u_k`` moves the terminal state ``(gap_N, v_N, a_N)`` by
``G_k u_k`` with

.. math::

    G_k = \int_{t_k}^{t_{k+1}} \bigl(-(T - s)^2/2,\; T - s,\; 1\bigr)\, ds
        = h_k\,\bigl(-(m_k^2 + h_k^2/12)/2,\; m_k,\; 1\bigr),

``m_k = T - (t_k + t_{k+1})/2`` the time from the stage's midpoint to the horizon end
``T = \sum h_k``. With ``e_0`` the deviation left by coasting (``u = 0``) and
``W = M^T \mathrm{diag}(w_s, w_v, w_a) M``, ``M = [[1, -c, 0], [0, 1, 0], [0, 0, 1]]``,
the stationarity conditions read ``u_k = -G_k^T W e / (w_u h_k)`` and

.. math::

    (I + \Gamma W / w_u)\, e = e_0, \qquad \Gamma = \sum_k G_k G_k^T / h_k .

Hence ``u_k`` is the stage mean of a quadratic polynomial in time: the discrete
(piecewise-constant jerk) counterpart of the minimum-jerk quintic's quadratic jerk
(Hiraoka et al. 2005, Eq. 14). ``\Gamma`` is evaluated in closed form: the exact
continuous moments ``T^5/20, -T^4/8, T^3/6, T^3/3, T^2/2, T`` minus the
``O(h^2)`` corrections of the piecewise-constant jerk.

The states follow from the exact dynamics: the acceleration is linear within a
stage, so the speed increment is its trapezoid ``h (a_k + a_k+1) / 2``, and the
displacement over a stage is ``h (v_k + v_k+1) / 2 - u_k h^3 / 12``.

Why the certificate makes it exact
----------------------------------
The QP is convex, strictly in the jerks (``w_u h_k > 0``); the states are affine in
the jerks and the slacks cost ``slack_lin s + slack_quad s^2``. If the regulator's
plan satisfies every inequality of the QP (acceleration, jerk and ``v >= 0`` bounds;
the soft time-gap and set-speed rows with zero slack), it is a KKT point with zero
multipliers on all those rows and the multiplier ``slack_lin >= 0`` on the slack
bounds ``s >= 0``: it is the QP's optimum (unique in states and jerks), and the fast
path returns the QP's solution exactly, to rounding.

Use from mpc-qp
---------------
Everything here is a pure function of arrays (no dependency on the controller),
vectorised over the stages. The closed-form path
(:mod:`~mpc_acc.controllers.mpc_qp.paths.closed_form`) applies when the step has a
leader and ``n_track == N - 1`` (``T_rem >= N dt``: only the last stage is tracked,
with ``terminal_gain``). Its inputs there, from
:class:`~mpc_acc.controllers.mpc_qp.data.StepData`: ``hs``, ``tk``; ``dxl =
np.diff(xl)`` (the dynamics rows' bounds); ``target = (z_ref gap at stage N, vl[N],
al[N])``; ``weights`` the last stage's ``(ws, wv, wa)`` of the P values
(:func:`terminal_weights`); ``c = tau_d + v_q / d`` (``v_q`` the current leader speed
rounded to ``slope_speed_step``; with ``slope_speed_step = 0`` the last stage's
``tau_d + vl[N] / d``). The certificate (:func:`certify`, in
:mod:`~mpc_acc.controllers.mpc_qp.certificate` with the other paths' checks) takes
the acceleration rows' bounds (relaxed when ``a0`` is outside the limits), the jerk
rows' bound, the planned time gap (time gap plus ``time_gap_margin``) and ``v_set``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.common.horizon import terminal_stiffness
from mpc_acc.controllers.mpc_qp.certificate import CLOSED_FORM_TOL as CERT_TOL
from mpc_acc.controllers.mpc_qp.certificate import LIMITS, certify, first_violation

__all__ = ["CERT_TOL", "LIMITS", "certify", "first_violation", "terminal_regulator", "terminal_weights"]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


def terminal_weights(
    h_last: float, T: float, w_gap: float = 1.0, w_v: float = 1.0, w_a: float = 1.0, K: float = 1e4
) -> tuple[float, float, float]:
    """Weights of the tracked last stage of an approach, as mpc-qp's P values hold them.

    Parameters
    ----------
    h_last : float
        Length of the last stage [s].
    T : float
        Horizon ``T_h`` [s].
    w_gap, w_v, w_a : float
        Stage weights (``options`` ``w_gap``, ``w_v``, ``w_a``).
    K : float
        ``options["terminal_gain"]`` (the approach phase; ``terminal_gain_reg`` is
        used only once the arrival lies inside the horizon).

    Returns
    -------
    ws, wv, wa : float
        ``w_gap h_last + K 720 / T^5``, ``w_v h_last + K 192 / T^3``,
        ``w_a h_last + K 9 / T``.
    """
    kg, kv, ka = terminal_stiffness(T, K)
    return (w_gap * h_last + kg, w_v * h_last + kv, w_a * h_last + ka)


def _jerk_coefficients(T: float, Sm2: float, Sm: float, S3: float, sdx: float, S5: float, gap0: float, v0: float,
                       a0: float, gref: float, vlN: float, alN: float, ws: float, wv: float, wa: float, w_u: float,
                       c: float) -> tuple[float, float, float]:
    """``(qa, qb, qc)`` of the optimal jerk ``qa (m^2 + h^2/12) + qb m + qc`` from the grid's moments.

    Python floats only (mpc-qp's compiled closed form compiles this very function,
    :func:`~mpc_acc.controllers.mpc_qp.kernels.closed_form`). The 3x3 system ``(I +
    Gamma W / w_u) e = e0`` is solved by Cramer's rule: ``np.linalg.solve`` costs ~6
    us of dispatch for it, this ~1 us. Its eigenvalues are 1 plus those of ``Gamma W
    / w_u`` (positive: ``Gamma``, ``W`` positive semi-definite), and it is well
    conditioned once its rows and columns are scaled by powers of ``T``, a scaling
    Cramer's rule is insensitive to (measured on the paper's approach with mpc-qp's
    weights: eigenvalues 5e3..1e7, scaled condition number 3e4).
    """
    # Gamma = sum_k G_k G_k^T / h_k in closed form: the continuous moments minus the
    # piecewise-constant corrections (from int over a stage of (T - s)^n ds).
    T2 = T * T
    T3 = T2 * T
    g00 = T3 * T2 / 20.0 - Sm2 - 0.2 * S5
    g01 = -T2 * T2 / 8.0 + Sm
    g02 = -T3 / 6.0
    g11 = T3 / 3.0 - S3
    g12 = 0.5 * T2
    # W = M^T diag(ws, wv, wa) M = [[w00, w01, 0], [w01, w11, 0], [0, 0, w22]].
    w00, w01, w11, w22 = ws, -c * ws, c * c * ws + wv, wa
    # Terminal deviation of coasting (u = 0).
    b0, b1, b2 = gap0 + sdx - (v0 * T + 0.5 * a0 * T2) - gref, v0 + a0 * T - vlN, a0 - alN
    iw = 1.0 / w_u
    # (I + Gamma W / w_u) e = e0, by Cramer's rule.
    a00, a01, a02 = 1.0 + (g00 * w00 + g01 * w01) * iw, (g00 * w01 + g01 * w11) * iw, g02 * w22 * iw
    a10, a11, a12 = (g01 * w00 + g11 * w01) * iw, 1.0 + (g01 * w01 + g11 * w11) * iw, g12 * w22 * iw
    a20, a21, a22 = (g02 * w00 + g12 * w01) * iw, (g02 * w01 + g12 * w11) * iw, 1.0 + T * w22 * iw
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    idet = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    e_g = (b0 * c00 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) * idet
    e_v = (b0 * c01 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) * idet
    e_a = (b0 * c02 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) * idet
    # u_k = -G_k^T W e / (w_u h_k) = qa (m^2 + h^2/12) + qb m + qc.
    qa = 0.5 * (w00 * e_g + w01 * e_v) * iw
    qb = -(w01 * e_g + w11 * e_v) * iw
    qc = -w22 * e_a * iw
    return qa, qb, qc


def terminal_regulator(
    hs: ArrayLike,
    gap0: float,
    v0: float,
    a0: float,
    dxl: ArrayLike,
    target: tuple[float, float, float],
    weights: tuple[float, float, float],
    w_u: float,
    c: float,
    tk: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Unconstrained optimum of the approach-phase QP (terminal tracking only).

    Parameters
    ----------
    hs : array_like, shape (N,)
        Stage lengths ``h_k`` [s], positive.
    gap0, v0, a0 : float
        Initial gap [m], follower speed [m/s] and acceleration [m/s^2].
    dxl : array_like, shape (N,)
        Predicted leader displacement over each stage, ``np.diff(xl)`` [m].
    target : (float, float, float)
        Target at stage ``N``: ``(gref_N, vl_N, al_N)`` (headway at the leader's
        speed, leader speed and acceleration).
    weights : (float, float, float)
        ``(ws, wv, wa)`` of the last stage (see :func:`terminal_weights`).
    w_u : float
        Jerk weight, positive.
    c : float
        Headway slope ``tau_d + v_q / d`` of the tangent penalty ``e_g - c e_v``.
    tk : array_like, shape (N+1,), optional
        Stage-end times ``[0, cumsum(hs)]`` when the caller has them (mpc-qp's
        grid); computed from ``hs`` otherwise.

    Returns
    -------
    gap, v, a : ndarray, shape (N+1,)
        Planned stage-end gap [m], speed [m/s] and acceleration [m/s^2]
        (index 0 is the initial state).
    u : ndarray, shape (N,)
        Jerk per stage [m/s^3].

    Notes
    -----
    Cost: one 3x3 solve in Python floats (:func:`_jerk_coefficients`), two small matrix products and ~25
    vectorised numpy operations on arrays of length N (no loop over the stages).
    """
    h = np.asarray(hs, dtype=float)
    N = h.shape[0]
    acc = np.add.accumulate  # a quarter of np.cumsum's dispatch cost
    if tk is None:
        tk = np.empty(N + 1)
        tk[0] = 0.0
        acc(h, out=tk[1:])
    else:
        tk = np.asarray(tk, dtype=float)
    T = float(tk[N])
    hh = 0.5 * h
    # Per-stage basis X = (m^2, m, 1, h^2/12), m the time from the stage midpoint to
    # the horizon end: the jerk is X^T (qa, qb, qc, qa), and X @ h^3/12 gives the
    # moments of Gamma. Y = (h^3/12, dxl). One matmul for all the sums.
    X = np.empty((4, N))
    m = np.subtract(T + hh, tk[1:], out=X[1])
    np.multiply(m, m, out=X[0])
    X[2] = 1.0
    h2_12 = np.multiply(hh, hh, out=X[3])
    h2_12 /= 3.0
    Y = np.empty((2, N))
    h3_12 = np.multiply(h2_12, h, out=Y[0])
    Y[1] = dxl
    dx = Y[1]
    (Sm2, _), (Sm, _), (S3, sdx), (S5, _) = X.dot(Y.T).tolist()  # moments of h^3/12 (S5: of h^5/144)
    ws, wv, wa = weights
    gref, vlN, alN = target
    qa, qb, qc = _jerk_coefficients(T, Sm2, Sm, S3, sdx, S5, gap0, v0, a0, gref, vlN, alN, ws, wv, wa, w_u, c)
    u = np.array((qa, qb, qc, qa)).dot(X)
    # States by the exact ZOH dynamics, the initial value accumulated in front: the
    # acceleration is linear within a stage, so the speed increment is its trapezoid;
    # the displacement over a stage is h (v_k + v_k+1) / 2 - u h^3 / 12.
    gap, v, a = S = np.empty((3, N + 1))
    S[:, 0] = (gap0, v0, a0)
    np.multiply(u, h, out=a[1:])
    acc(a, out=a)
    v1 = np.add(a[:-1], a[1:], out=v[1:])
    v1 *= hh
    acc(v, out=v)
    g1 = np.add(v[:-1], v[1:], out=gap[1:])
    g1 *= hh
    np.subtract(dx, g1, out=g1)
    g1 += np.multiply(u, h3_12, out=h3_12)
    acc(gap, out=gap)
    return gap, v, a, u
