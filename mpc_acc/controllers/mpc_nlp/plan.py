"""One open-loop solution of mpc-nlp's NLP, and exact evaluation of a constant-jerk plan."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["Plan", "eval_plan"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Plan:
    """One open-loop solution of the NLP.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Absolute stage-end times [s], ``t[0]`` is the observation time.
    gap, v, a : ndarray, shape (N + 1,)
        Predicted gap [m], follower speed [m/s] and acceleration [m/s^2].
    jerk : ndarray, shape (N,)
        Jerk held on each stage [m/s^3].
    x : ndarray, shape (N + 1,)
        Follower position relative to its position at ``t[0]`` [m].
    x_l, v_l, a_l : ndarray, shape (N + 1,)
        Leader prediction used (position relative to the follower at ``t[0]``).
    headway : ndarray, shape (N + 1,)
        The exact Eq. 12 headway ``S(v_k, v_l,k)`` along the plan [m].
    h : float
        Length of the stages after the first [s] (``T_h / N`` with uniform stages).
    hs : ndarray, shape (N,)
        Length of every stage [s]: ``dt`` first, then ``h`` (see
        :func:`~mpc_acc.controllers.common.horizon.stage_lengths`).
    t_rem : float
        Remaining time to the planned arrival [s] (0 when regulating).
    mode : str
        ``"follow"`` or ``"cruise"``.
    status : str
        IPOPT return status (or the exception's text; see
        :class:`~mpc_acc.controllers.mpc_nlp.status.NlpStatus`).
    success : bool
        Whether the solver succeeded with a finite solution.
    iterations : int
        IPOPT iterations (-1 when unknown).
    solve_time_s : float
        Wall time of the solver call only [s].
    objective : float
        Optimal cost.
    retried : bool
        Whether the warm-started solve failed and this is the cold retry's.
    multipliers : mapping of str to ndarray
        IPOPT's ``lam_x`` and ``lam_g`` (empty when the call raised): the next
        step's warm start.
    """

    t: FloatArray
    gap: FloatArray
    v: FloatArray
    a: FloatArray
    jerk: FloatArray
    x: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    headway: FloatArray
    h: float
    hs: FloatArray
    t_rem: float
    mode: str
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    objective: float
    retried: bool = False
    multipliers: Mapping[str, FloatArray] = field(default_factory=dict, repr=False)

    def state_at(self, t: float) -> tuple[float, float, float, float]:
        """Exact ``(x, v, a, jerk)`` of the plan at absolute time ``t``.

        The plan is piecewise-cubic in position; beyond its end it is
        continued with zero jerk.
        """
        return eval_plan(self.t, self.x, self.v, self.a, self.jerk, np.array([t]))[0][0]


def eval_plan(
    tk: FloatArray, x: FloatArray, v: FloatArray, a: FloatArray, u: FloatArray, t: FloatArray
) -> tuple[list[tuple[float, float, float, float]], FloatArray, FloatArray, FloatArray]:
    """Exact states of a piecewise-constant-jerk plan at times ``t`` (vectorised).

    ``tk`` are the absolute stage-end times (``tk[0]`` the plan start); times
    before the start are read at the start, times after the end continue the
    last state with zero jerk.

    Returns
    -------
    rows : list of (x, v, a, jerk)
        The states and the jerk held at each time, as floats.
    x, v, a : ndarray
        The same states as arrays.
    """
    n = u.size
    tt = np.maximum(np.asarray(t, dtype=float), tk[0])
    k = np.clip(np.searchsorted(tk, tt, side="right") - 1, 0, n)
    s = tt - tk[k]
    uk = np.where(k < n, u[np.minimum(k, n - 1)], 0.0)
    xs = x[k] + v[k] * s + 0.5 * a[k] * s * s + uk * s**3 / 6.0
    vs = v[k] + a[k] * s + 0.5 * uk * s * s
    as_ = a[k] + uk * s
    rows = [(float(p), float(q), float(r), float(j)) for p, q, r, j in zip(xs, vs, as_, uk, strict=True)]
    return rows, xs, vs, as_
