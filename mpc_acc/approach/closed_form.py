"""The closed-form minimum-jerk approach (Hiraoka et al. 2005, Eqs. 11-20).

Minimising ``J = int_0^tf jerk^2 dt`` for the triple integrator with fixed
initial and terminal states gives a quadratic jerk and a quintic position
(Eq. 11). The terminal state is the paper's target following state: zero
relative speed and acceleration and the proper headway of Eq. 12.

Every function broadcasts over numpy arrays, so a batch of many approaches is
evaluated at once.

Checked against the paper
-------------------------
* Eq. 14 (coefficients) follows from the six boundary conditions; for
  ``d = d_l`` our general expression reduces to it exactly (tested).
* Eq. 17 (monotone speed iff 5/3 <= p <= 5/2) is right: with s = t/tf the
  acceleration is ``dv/tf * s (s - 1) (A s - C)``, ``A = 60 (2 - p) / p``,
  ``C = 12 (5 - 3 p) / p``, and ``A s - C >= 0`` on [0, 1] iff both ends are.
* Eq. 18 (time of peak deceleration) is right on [5/3, 5/2] but is 0/0 at
  p = 2, where the jerk is linear and the peak is at tf / 2. We evaluate the
  equivalent root ``(3p - 5) / (8p - 15 + sqrt(19p^2 - 75p + 75))`` near p = 2.
* Eq. 19 (p* = 2 (6 - sqrt 6) / 3 ~= 2.367) minimises the peak deceleration
  over the monotone range; it is the point where the derivative of
  ``s_m |q(s_m)| / p`` vanishes (tested numerically).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from mpc_acc.approach.trajectory import Trajectory

if TYPE_CHECKING:
    from mpc_acc.approach.problem import Approach

__all__ = [
    "P_MONOTONE",
    "P_STAR",
    "ClosedForm",
    "approach_coefficients",
    "evaluate",
    "extrema",
    "is_monotone",
    "jerk_cost",
    "peak_decel_factor",
    "peak_decel_time",
    "quintic_coefficients",
    "quintic_leading",
    "reaching_time",
    "solve_closed_form",
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

P_MONOTONE: tuple[float, float] = (5.0 / 3.0, 5.0 / 2.0)
"""Range of p for which the follower's speed falls monotonically (Eq. 17)."""

P_STAR: float = 2.0 * (6.0 - math.sqrt(6.0)) / 3.0
"""The p that minimises the peak deceleration (Eq. 19), ~= 2.367."""


def quintic_leading(v0: Any, a0: Any, xT: Any, vT: Any, aT: Any, h: Any) -> tuple[Any, Any, Any]:
    """``c0, c1, c2`` of :func:`quintic_coefficients`, for floats or arrays alike.

    Only arithmetic operators, so Python floats stay floats (the per-step scalar case
    of the minjerk controller, without numpy's per-call cost) and arrays broadcast.
    """
    # Residuals of the terminal state against coasting at the initial jerk-free motion.
    dx = xT - (v0 * h + 0.5 * a0 * h * h)
    dvv = vT - (v0 + a0 * h)
    daa = aT - a0
    c0 = (6.0 * dx - 3.0 * dvv * h + 0.5 * daa * h * h) / h**5
    c1 = (-15.0 * dx + 7.0 * dvv * h - daa * h * h) / h**4
    c2 = (10.0 * dx - 4.0 * dvv * h + 0.5 * daa * h * h) / h**3
    return c0, c1, c2


def quintic_coefficients(
    v0: ArrayLike, a0: ArrayLike, xT: ArrayLike, vT: ArrayLike, aT: ArrayLike, tf: ArrayLike
) -> FloatArray:
    """Coefficients of the minimum-jerk quintic between two states.

    The follower starts at ``x = 0`` with speed ``v0`` and acceleration ``a0``
    and must be at ``(xT, vT, aT)`` at ``tf``.

    Returns
    -------
    ndarray, shape (..., 6)
        ``c0..c5`` of ``x(t) = c0 t^5 + c1 t^4 + c2 t^3 + c3 t^2 + c4 t + c5``
        (the paper's ordering, Eq. 11).
    """
    v0, a0, xT, vT, aT, h = (np.asarray(z, dtype=float) for z in (v0, a0, xT, vT, aT, tf))
    c0, c1, c2 = quintic_leading(v0, a0, xT, vT, aT, h)
    c3 = 0.5 * a0
    c4 = v0
    c5 = np.zeros_like(c4)
    return np.stack(np.broadcast_arrays(c0, c1, c2, c3, c4, c5), axis=-1)


def approach_coefficients(
    v_f0: ArrayLike,
    a_f0: ArrayLike,
    gap0: ArrayLike,
    v_l0: ArrayLike,
    a_l0: ArrayLike,
    P: ArrayLike,
    tau_d: ArrayLike,
    tf: ArrayLike,
    d: ArrayLike = 1.0,
    d_l: ArrayLike = 1.0,
) -> FloatArray:
    """Coefficients of Eq. 14 for approaches to a constant-acceleration leader.

    The target at ``tf`` is the leader's speed and acceleration and the proper
    headway ``S = P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)`` (Eq. 12) at
    ``v = v_l = v_l0 + a_l0 tf``. With ``d = d_l`` (the defaults) this is
    exactly the paper's Eq. 14.

    Returns
    -------
    ndarray, shape (..., 6)
        ``c0..c5``.
    """
    gap0, v_l0, a_l0, P, tau_d, h, d, d_l = (
        np.asarray(z, dtype=float) for z in (gap0, v_l0, a_l0, P, tau_d, tf, d, d_l)
    )
    vT = v_l0 + a_l0 * h
    headway = P + tau_d * vT + vT * vT * (0.5 / d - 0.5 / d_l)
    xT = gap0 + v_l0 * h + 0.5 * a_l0 * h * h - headway
    return quintic_coefficients(v_f0, a_f0, xT, vT, a_l0, h)


def evaluate(coeffs: ArrayLike, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Position, speed, acceleration and jerk of quintics at times ``t``.

    Parameters
    ----------
    coeffs : array_like, shape (..., 6)
        ``c0..c5`` as returned by :func:`quintic_coefficients`.
    t : array_like
        Times [s], broadcast against ``coeffs[..., 0]``.

    Returns
    -------
    x, v, a, jerk : ndarray
    """
    c = np.asarray(coeffs, dtype=float)
    t = np.asarray(t, dtype=float)
    c0, c1, c2, c3, c4, c5 = (c[..., i] for i in range(6))
    x = ((((c0 * t + c1) * t + c2) * t + c3) * t + c4) * t + c5
    v = (((5.0 * c0 * t + 4.0 * c1) * t + 3.0 * c2) * t + 2.0 * c3) * t + c4
    a = ((20.0 * c0 * t + 12.0 * c1) * t + 6.0 * c2) * t + 2.0 * c3
    j = (60.0 * c0 * t + 24.0 * c1) * t + 6.0 * c2
    return x, v, a, j


def jerk_cost(coeffs: ArrayLike, tf: ArrayLike) -> FloatArray:
    """The cost ``J = int_0^tf jerk(t)^2 dt`` of quintics, in closed form."""
    c = np.asarray(coeffs, dtype=float)
    h = np.asarray(tf, dtype=float)
    qa, qb, qc = 60.0 * c[..., 0], 24.0 * c[..., 1], 6.0 * c[..., 2]
    return (
        qa * qa * h**5 / 5.0
        + qa * qb * h**4 / 2.0
        + (qb * qb + 2.0 * qa * qc) * h**3 / 3.0
        + qb * qc * h**2
        + qc * qc * h
    )


def reaching_time(p: ArrayLike, L: ArrayLike, dv: ArrayLike) -> FloatArray:
    """The reaching-time law ``tf = p L / dv`` (Eq. 17's definition of p)."""
    return np.asarray(p, dtype=float) * np.asarray(L, dtype=float) / np.asarray(dv, dtype=float)


def is_monotone(p: ArrayLike) -> npt.NDArray[np.bool_]:
    """Whether the speed falls monotonically for reaching-time factor ``p`` (Eq. 17)."""
    p = np.asarray(p, dtype=float)
    return (p >= P_MONOTONE[0]) & (p <= P_MONOTONE[1])


def peak_decel_time(p: ArrayLike, tf: ArrayLike = 1.0) -> FloatArray:
    """Time of the peak deceleration (Eq. 18), for zero initial accelerations.

    The root of the jerk in ``(0, tf)``. The paper's form is 0/0 at p = 2, so
    near p = 2 the algebraically equal form
    ``(3p - 5) / (8p - 15 + sqrt(19p^2 - 75p + 75))`` is used (it is itself 0/0
    at p = 5/3, where the paper's form is regular).

    Returns ``nan`` where the discriminant is negative (no real root).
    """
    p = np.asarray(p, dtype=float)
    disc = 19.0 * p * p - 75.0 * p + 75.0
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        paper = (8.0 * p - 15.0 - root) / (15.0 * (p - 2.0))
        stable = (3.0 * p - 5.0) / (8.0 * p - 15.0 + root)
    s = np.where(np.abs(p - 2.0) < 0.1, stable, paper)
    return s * np.asarray(tf, dtype=float)


def peak_decel_factor(p: ArrayLike) -> FloatArray:
    """Peak deceleration in units of ``dv^2 / L`` (positive), for zero initial accelerations.

    ``max |a| = peak_decel_factor(p) * dv^2 / L``; minimised at :data:`P_STAR`
    over the monotone range.
    """
    p = np.asarray(p, dtype=float)
    s = peak_decel_time(p)
    A = 60.0 * (2.0 - p) / p
    C = 12.0 * (5.0 - 3.0 * p) / p
    # a(t) = dv / tf * s (s - 1)(A s - C) and tf = p L / dv.
    return -(s * (s - 1.0) * (A * s - C)) / p


def extrema(coeffs: ArrayLike, tf: ArrayLike) -> dict[str, FloatArray]:
    """Exact extremes of the acceleration and jerk of quintics on ``[0, tf]``.

    The acceleration is a cubic, so its extremes lie at the ends or at the real
    roots of the (quadratic) jerk; the jerk's extremes lie at the ends or at its
    vertex. Vectorised over the leading axes of ``coeffs``.

    Returns
    -------
    dict
        ``min_accel``, ``t_min_accel``, ``max_accel``, ``t_max_accel``,
        ``max_abs_jerk`` (arrays of the batch shape).
    """
    c = np.asarray(coeffs, dtype=float)
    h = np.broadcast_to(np.asarray(tf, dtype=float), c.shape[:-1])
    qa, qb, qc = 60.0 * c[..., 0], 24.0 * c[..., 1], 6.0 * c[..., 2]
    disc = qb * qb - 4.0 * qa * qc
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Stable roots of qa t^2 + qb t + qc = 0; a linear jerk when qa = 0.
        qq = -0.5 * (qb + np.where(qb >= 0.0, sq, -sq))
        r1 = np.where(qa != 0.0, qq / qa, np.where(qb != 0.0, -qc / qb, 0.0))
        r2 = np.where(qq != 0.0, qc / qq, 0.0)
        vertex = np.where(qa != 0.0, -qb / (2.0 * qa), 0.0)
    real = disc >= 0.0
    cand = np.stack([np.zeros_like(h), h, r1, r2], axis=-1)
    ok = np.stack([np.ones_like(real), np.ones_like(real), real, real], axis=-1)
    ok &= (cand >= 0.0) & (cand <= h[..., None])
    cand = np.where(ok, cand, 0.0)
    _, _, acc, _ = evaluate(c[..., None, :], cand)
    amin = np.where(ok, acc, np.inf)
    amax = np.where(ok, acc, -np.inf)
    i_min = np.argmin(amin, axis=-1)[..., None]
    i_max = np.argmax(amax, axis=-1)[..., None]
    jc = np.stack([np.zeros_like(h), h, np.clip(vertex, 0.0, h)], axis=-1)
    _, _, _, jj = evaluate(c[..., None, :], jc)
    return {
        "min_accel": np.take_along_axis(amin, i_min, -1)[..., 0],
        "t_min_accel": np.take_along_axis(cand, i_min, -1)[..., 0],
        "max_accel": np.take_along_axis(amax, i_max, -1)[..., 0],
        "t_max_accel": np.take_along_axis(cand, i_max, -1)[..., 0],
        "max_abs_jerk": np.max(np.abs(jj), axis=-1),
    }


@dataclass(frozen=True)
class ClosedForm:
    """The closed-form solution of one approach.

    Attributes
    ----------
    coeffs : ndarray, shape (6,)
        ``c0..c5`` of Eq. 11.
    tf : float
        Reaching time [s].
    cost : float
        ``J = int jerk^2 dt`` [m^2/s^5].
    trajectory : Trajectory
        Samples on the requested grid.
    """

    coeffs: FloatArray
    tf: float
    cost: float
    trajectory: Trajectory

    def summary(self) -> dict[str, float]:
        """The trajectory summary with exact (not sampled) extremes of a and jerk."""
        out = self.trajectory.summary()
        ex = extrema(self.coeffs, self.tf)
        for key in ("min_accel", "t_min_accel", "max_accel", "max_abs_jerk"):
            out[key] = float(ex[key])
        return out

    def to_dict(self) -> dict[str, Any]:
        """The result as plain JSON-ready values: ``tf`` [s], ``cost`` [m^2/s^5], ``coefficients``, ``summary``."""
        return {"method": "closed-form", "tf": float(self.tf), "cost": float(self.cost),
                "coefficients": [float(c) for c in self.coeffs], "summary": self.summary()}


def solve_closed_form(
    approach: Approach, t: ArrayLike | None = None, samples: int = 601
) -> ClosedForm:
    """The minimum-jerk approach of Eq. 14 for an :class:`~mpc_acc.approach.problem.Approach`.

    Parameters
    ----------
    approach : Approach
        The problem.
    t : array_like, optional
        Sample times [s]; by default ``samples`` points evenly on ``[0, tf]``.
    samples : int
        Number of samples when ``t`` is not given.
    """
    tf = approach.tf
    c = approach_coefficients(
        approach.v_f0, approach.a_f0, approach.gap0, approach.v_l0, approach.a_l0,
        approach.P, approach.tau_d, tf, approach.d, approach.d_l,
    )
    tt = np.linspace(0.0, tf, samples) if t is None else np.asarray(t, dtype=float)
    x, v, a, j = evaluate(c, tt)
    xl = approach.gap0 + approach.v_l0 * tt + 0.5 * approach.a_l0 * tt * tt
    vl = approach.v_l0 + approach.a_l0 * tt
    al = np.full_like(tt, approach.a_l0)
    traj = Trajectory(tt, x, v, a, j, xl, vl, al)
    return ClosedForm(coeffs=c, tf=float(tf), cost=float(jerk_cost(c, tf)), trajectory=traj)
