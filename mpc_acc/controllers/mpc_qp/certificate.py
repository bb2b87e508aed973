"""The optimality certificate every exact path of mpc-qp shares, with its tolerances.

The QP is convex. A candidate ``(z, y)`` is its optimum when it satisfies the KKT
conditions: every row within its bounds (primal feasibility), stationarity, and
each multiplier of the sign of the bound it sits at (``y < 0`` at a lower bound,
``y > 0`` at an upper one, zero on inactive rows). The direct paths (closed form,
parametric, banded, cached KKT) solve the stationarity and the active rows
exactly, by construction; what they must check is the rest, here:

* :func:`row_violations` / :func:`feasible`: every row of the QP within
  :data:`ROW_TOL`;
* :func:`wrong_signs`: the multipliers of the active bounds of the optimal sign
  within :data:`DUAL_TOL`;
* :func:`active_from_dual`: reading an active set off an iterative solver's dual
  (:data:`ACTIVE_TOL`);
* :func:`first_violation` / :func:`certify`: the closed form's certificate, every
  inequality held with the margin :data:`CLOSED_FORM_TOL` (its multipliers are
  zero, so only feasibility is left to check).

A path accepts a candidate only when these hold; it is then the QP's optimum to
rounding, whichever path found it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["ACTIVE_TOL", "CLOSED_FORM_TOL", "DUAL_TOL", "LIMITS", "ROW_TOL", "active_from_dual", "certify",
           "feasible", "first_violation", "row_violations", "soft_inactive", "wrong_signs"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ArrayLike = npt.ArrayLike

ROW_TOL = 1e-7
"""A row may exceed its bound by this [row units: m, m/s, m/s^2, m/s^3]. The direct solves
are exact to ~1e-12 relative; this only absorbs the rounding of the bounds' ~100 m values."""

DUAL_TOL = 1e-9
"""A multiplier of an active bound may have the wrong sign by this (rounding of an exact solve)."""

ACTIVE_TOL = 1e-6
"""Reading an active set off a dual: ``|y| > ACTIVE_TOL`` counts as active. OSQP's dual is exact
when polished, else ``eps_retry`` (1e-6) accurate: polishing "fails" when the ADMM point is
already as accurate, e.g. at an exact equilibrium. A wrong guess is harmless: the path that
uses it rejects its candidate."""

CLOSED_FORM_TOL = 1e-9
"""Margin of the closed-form certificate (see :func:`first_violation`)."""

LIMITS: tuple[str, ...] = ("a_min", "a_max", "jerk", "v_min", "time_gap", "v_set")
"""Names :func:`first_violation` reports, in the order they are checked."""


def row_violations(Az: FloatArray, lb: FloatArray, ub: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(lb - Az, Az - ub)``: by how much each row lies below its lower / above its upper bound."""
    return lb - Az, Az - ub


def feasible(below: FloatArray, above: FloatArray, tol: float = ROW_TOL) -> bool:
    """Whether every row is within its bounds to ``tol`` (NaN is never feasible)."""
    return float(below.max()) <= tol and float(above.max()) <= tol


def wrong_signs(lam: FloatArray, lower: BoolArray, upper: BoolArray, tol: float = DUAL_TOL) -> BoolArray:
    """Active bounds whose multiplier has the wrong sign: ``> tol`` at a lower, ``< -tol`` at an upper bound."""
    wrong: BoolArray = (lower & (lam > tol)) | (upper & (lam < -tol))
    return wrong


def active_from_dual(y: FloatArray, tol: float = ACTIVE_TOL) -> tuple[BoolArray, BoolArray]:
    """The rows a dual holds at their lower (``y < -tol``) and upper (``y > tol``) bound."""
    return y < -tol, y > tol


def soft_inactive(y_soft: FloatArray, tol: float = ACTIVE_TOL) -> bool:
    """Whether no soft row (time gap, set speed) is active in a dual: the banded path can represent it."""
    return not (float(y_soft.max()) > tol or float(y_soft.min()) < -tol)


def first_violation(
    gap: ArrayLike,
    v: ArrayLike,
    a: ArrayLike,
    u: ArrayLike,
    a_lo: ArrayLike,
    a_hi: ArrayLike,
    jl: ArrayLike,
    tg: float,
    v_set: float,
    tol: float = CLOSED_FORM_TOL,
) -> str | None:
    """The first inequality of the QP a plan does not satisfy with margin ``tol``, or None.

    Checked at the stage ends ``k = 1..N`` (index 0, the initial state, is fixed),
    exactly the rows of the QP: ``a_lo <= a_k <= a_hi``, ``|u_k| <= jl_k``,
    ``v_k >= 0``, ``gap_k - tg v_k >= 0`` and ``v_k <= v_set``. The acceleration
    is piecewise linear in time, so its stage-end values are its exact extremes,
    and the jerk is constant per stage. (The QP constrains speed and gap only at
    the stage ends too; their values inside a stage are not checked.)

    Parameters
    ----------
    gap, v, a : array_like, shape (N+1,)
        Planned stage-end gap, speed and acceleration.
    u : array_like, shape (N,)
        Planned jerk per stage.
    a_lo, a_hi : array_like, shape (N,) or scalar
        Acceleration bounds at stage ends 1..N (mpc-qp relaxes them to what the
        jerk limit can reach when ``a0`` is outside ``[a_min, a_max]``).
    jl : array_like, shape (N,) or scalar
        Jerk limit per stage.
    tg : float
        Planned time gap of the soft time-gap row (mpc-qp: the profile's time gap
        plus ``time_gap_margin``, 0 for a profile without one) [s].
    v_set : float
        Set speed of the soft set-speed row [m/s].
    tol : float
        Margin in the safe direction: every inequality must hold by at least
        ``tol`` (e.g. ``a_k >= a_lo + tol``). Computed plans are exact to ~1e-13
        relative (~1e-11 m on a 100 m gap), so a plan accepted with
        ``tol = 1e-9`` satisfies the exact inequalities as well; a limit that is
        exactly reached is reported (the QP then decides). NaN is never accepted.

    Returns
    -------
    str or None
        One of :data:`LIMITS` (the first in that order that fails), or None when
        every inequality holds with margin ``tol``.
    """
    a1 = np.asarray(a, dtype=float)[1:]
    v1 = np.asarray(v, dtype=float)[1:]
    N = a1.shape[0]
    # Margins of every row, one per limit, then one reduction; written as "min >= tol"
    # so that NaN (which propagates through np.minimum) fails.
    mg = np.empty((6, N))
    np.subtract(a1, a_lo, out=mg[0])
    np.subtract(a_hi, a1, out=mg[1])
    np.subtract(jl, np.abs(u), out=mg[2])
    mg[3] = v1
    np.subtract(np.asarray(gap, dtype=float)[1:], tg * v1, out=mg[4])
    np.subtract(v_set, v1, out=mg[5])
    for name, low in zip(LIMITS, np.minimum.reduce(mg, axis=1).tolist(), strict=True):
        if not low >= tol:
            return name
    return None


def certify(
    gap: ArrayLike,
    v: ArrayLike,
    a: ArrayLike,
    u: ArrayLike,
    a_lo: ArrayLike,
    a_hi: ArrayLike,
    jl: ArrayLike,
    tg: float,
    v_set: float,
    tol: float = CLOSED_FORM_TOL,
) -> bool:
    """Whether a plan satisfies every inequality of the QP with margin ``tol``.

    ``first_violation(...) is None``; see :func:`first_violation` for the
    parameters. When True, the plan of
    :func:`~mpc_acc.controllers.mpc_qp.fastpath.terminal_regulator` is the QP's
    unique optimum (slacks zero, inequality multipliers zero).
    """
    return first_violation(gap, v, a, u, a_lo, a_hi, jl, tg, v_set, tol) is None
