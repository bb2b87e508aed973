"""Closed-form fits of approach episodes: p, tau_d, P (and d) of Eq. 14 by least squares, many at once.

Each episode starts from its recorded state (the follower's smoothed speed and
acceleration, the gap, the leader's speed and acceleration) and the model is
the paper's quintic (:func:`~mpc_acc.approach.closed_form.approach_coefficients`)
against a leader predicted at constant acceleration (Eq. 13); after ``tf`` the
model follower keeps the speed it reached. The residuals, over the episode's
samples, are the follower's position error (equal to its gap error, the leader
being the recorded one) [m] and its speed error times :data:`SPEED_WEIGHT_S` [m].

What one episode determines
---------------------------
The quintic depends on the parameters only through the reaching time ``tf``
and the target headway ``H = P + tau_d v_T + v_T^2 (1/(2d) - 1/(2d_l))`` at
``v_T = v_l0 + a_l0 tf``: ``x(tf) = gap0 + v_l0 tf + a_l0 tf^2 / 2 - H`` and
``v(tf), a(tf)`` follow from ``tf`` alone. So one episode fixes ``(tf, H)``
and nothing more: ``P``, ``tau_d`` (and ``d``) are split across the episodes of
one follower, by a bounded linear regression of ``H`` on ``(1, v_T)`` (and
``v_T^2`` when ``d`` is free), and then ``p = tf dv / L`` with the paper's
``L = gap0 - P - tau_d v_l0`` (which for the episode's own ``H`` is
``gap0 - H + tau_d a_l0 tf``).

The fit of ``(tf, H)``, every episode at once: the residual is affine in ``H``
(the quintic is linear in its end state), so for each ``tf`` the best ``H``
inside its bounds is a closed-form projection; ``tf`` is searched on a
logarithmic grid of :data:`GRID` values, a finer one of :data:`FINE` values
over two coarse steps either side of the best, then refined by golden section
(:data:`GOLDEN` steps) around the two best local minima of the fine grid. A global search on one
variable, vectorised over (episodes, samples): no starting value to choose.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import lsq_linear

from mpc_acc.approach.closed_form import P_MONOTONE, P_STAR, approach_coefficients
from mpc_acc.calibration.episodes import Episode
from mpc_acc.calibration.records import FloatArray, PairRecord

__all__ = [
    "BOUNDS",
    "D_L",
    "PAPER",
    "SPEED_WEIGHT_S",
    "EpisodeData",
    "EpisodeFit",
    "HeadwaySplit",
    "episode_data",
    "fit_episodes",
    "model_episode",
    "p_class",
    "split_headway",
]

BOUNDS: dict[str, tuple[float, float]] = {
    "tf": (0.5, 120.0),  # [s] reaching time: from a snap reaction to twice the longest approach of the paper
    "tau_d": (0.0, 3.0),  # [s] reaction times of drivers: 0.5-1.5 s typical, 3 s extreme
    "P": (0.0, 40.0),  # [m] standstill headway
    "d": (1.0, 15.0),  # [m/s^2] follower's maximum deceleration (only when fitted)
}
"""Bounds of the fitted quantities (the headway ``H`` of an episode: [0, gap0 - 0.5 m])."""

PAPER: dict[str, float] = {"p": 2.367, "P": 6.0, "tau_d": 0.249}
"""The paper's values fitted to its simulator drivers (Figs. 6-8)."""

D_L = 6.0  # [m/s^2]
"""The leader's maximum deceleration when ``d`` is fitted (the project's default for d and d_l)."""

SPEED_WEIGHT_S = 1.0  # [s]
"""Weight of the speed residual: 1 m/s of speed error counts as 1 m of gap error."""

GRID = 32
"""Values of ``tf`` on the logarithmic grid over its bounds."""

FINE = 24
"""Values of the finer grid over two coarse steps either side of the best coarse value."""

GOLDEN = 16
"""Golden-section steps on ``log tf`` between the fine neighbours of the best fine value (ratio 0.618^16 ~ 5e-4)."""

MIN_SPREAD = 2.0  # [m/s]
"""Least spread of the episodes' target speeds for splitting H into P and tau_d; below it tau_d is the paper's."""

CHUNK = 256
"""Episodes fitted together (sorted by length, each chunk padded to its longest)."""

_H_MARGIN, _L_MIN = 0.5, 0.1  # [m] the headway stays this far inside gap0; the least L of a defined p


@dataclass(frozen=True, eq=False)
class EpisodeData:
    """A batch of episodes padded to one length (arrays of shape (E,) and (E, M)).

    Attributes
    ----------
    v_f0, a_f0, gap0, v_l0, a_l0 : ndarray
        The initial states.
    tau : ndarray
        Time since the episode's start [s] (padded with the last value).
    x_obs, v_obs : ndarray
        Follower's position since the start [m] and recorded speed [m/s].
    mask : ndarray of bool
        True on real samples.
    """

    v_f0: FloatArray
    a_f0: FloatArray
    gap0: FloatArray
    v_l0: FloatArray
    a_l0: FloatArray
    tau: FloatArray
    x_obs: FloatArray
    v_obs: FloatArray
    mask: np.ndarray

    @property
    def size(self) -> int:
        """Number of episodes."""
        return int(self.v_f0.size)

    def take(self, idx: np.ndarray) -> EpisodeData:
        """The episodes ``idx`` (rows repeated as given)."""
        return EpisodeData(*(getattr(self, f)[idx] for f in (
            "v_f0", "a_f0", "gap0", "v_l0", "a_l0", "tau", "x_obs", "v_obs", "mask")))


def episode_data(items: Sequence[tuple[PairRecord, Episode]]) -> EpisodeData:
    """Pad the episodes of one or several records into one batch."""
    m = max((e.i1 - e.i0 + 1 for _, e in items), default=1)
    n = len(items)
    tau, x_obs, v_obs = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    mask = np.zeros((n, m), dtype=bool)
    init = np.zeros((5, n))
    for j, (r, e) in enumerate(items):
        sl = slice(e.i0, e.i1 + 1)
        k = e.i1 - e.i0 + 1
        tau[j, :k] = r.t[sl] - r.t[e.i0]
        x_obs[j, :k] = r.x[sl] - r.x[e.i0]
        v_obs[j, :k] = r.v[sl]
        tau[j, k:], x_obs[j, k:], v_obs[j, k:] = tau[j, k - 1], x_obs[j, k - 1], v_obs[j, k - 1]
        mask[j, :k] = True
        init[:, j] = (r.v_smooth[e.i0], r.a[e.i0], r.gap[e.i0], r.v_l[e.i0], r.a_l[e.i0])
    return EpisodeData(init[0], init[1], init[2], init[3], init[4], tau, x_obs, v_obs, mask)



def model_episode(data: EpisodeData, tf: Any, H: Any) -> tuple[FloatArray, FloatArray]:
    """The model follower's position [m] and speed [m/s] over each episode (shape (E, M)).

    ``tf`` [s] and the target headway ``H`` [m] broadcast against the episodes (shape (E,)).
    """
    tf = np.broadcast_to(np.asarray(tf, dtype=float), data.v_f0.shape)
    # P = H, tau_d = 0, d = d_l: the headway of Eq. 12 is H itself
    c = approach_coefficients(data.v_f0, data.a_f0, data.gap0, data.v_l0, data.a_l0, H, 0.0, tf)
    c0, c1, c2, c3, c4 = (c[:, i, None] for i in range(5))
    tau = np.minimum(data.tau, tf[:, None])
    # evaluate()'s position and speed only (c5 = 0): the acceleration and jerk are not needed here
    x = ((((c0 * tau + c1) * tau + c2) * tau + c3) * tau + c4) * tau
    v = (((5.0 * c0 * tau + 4.0 * c1) * tau + 3.0 * c2) * tau + 2.0 * c3) * tau + c4
    x += v * (data.tau - tau)  # after tf: the speed reached
    return x, v


def _residual(data: EpisodeData, x: FloatArray, v: FloatArray) -> FloatArray:
    r = np.concatenate([x - data.x_obs, SPEED_WEIGHT_S * (v - data.v_obs)], axis=1)
    return np.where(np.concatenate([data.mask, data.mask], axis=1), r, 0.0)


def _best_headway(data: EpisodeData, tf: FloatArray) -> tuple[FloatArray, FloatArray]:
    """For each episode at reaching time ``tf``: the best headway in its bounds and the cost (sum of squares)."""
    xa, va = model_episode(data, tf, 0.0)
    ra = _residual(data, xa, va)
    # The quintic is linear in its end position: H adds -H (10 s^3 - 15 s^4 + 6 s^5), s = tau / tf, to the
    # position (-H after tf) and its derivative to the speed, so the residual is ra + H u exactly.
    s = np.minimum(data.tau / tf[:, None], 1.0)
    ux = -(s * s * s * (10.0 + s * (-15.0 + 6.0 * s)))
    uv = -(30.0 * s * s * (1.0 - s) ** 2) / tf[:, None]
    u = np.where(np.concatenate([data.mask, data.mask], axis=1), np.concatenate([ux, SPEED_WEIGHT_S * uv], axis=1),
                 0.0)
    uu = np.einsum("ij,ij->i", u, u)
    H = np.clip(-np.einsum("ij,ij->i", ra, u) / np.maximum(uu, 1e-300), 0.0, data.gap0 - _H_MARGIN)
    r = ra + H[:, None] * u
    return H, np.einsum("ij,ij->i", r, r)


def _fit_batch(data: EpisodeData) -> tuple[FloatArray, FloatArray]:
    """``tf`` and ``H`` of every episode of ``data``: grid, then golden section on ``log tf``."""
    lo, hi = BOUNDS["tf"]
    grid = np.geomspace(lo, hi, GRID)
    costs = np.empty((data.size, GRID))
    for g, tf in enumerate(grid):
        costs[:, g] = _best_headway(data, np.full(data.size, tf))[1]
    best = np.argmin(np.where(np.isfinite(costs), costs, np.inf), axis=1)
    # A finer grid over two coarse steps either side of the best value: an episode cut short before tf can
    # leave two minima about 12 % apart in tf, closer than the coarse grid resolves.
    a = np.log(grid[np.maximum(best - 2, 0)])
    b = np.log(grid[np.minimum(best + 2, GRID - 1)])
    fine = a[:, None] + (b - a)[:, None] * np.linspace(0.0, 1.0, FINE)[None, :]
    fcost = np.empty((data.size, FINE))
    for g in range(FINE):
        fcost[:, g] = _best_headway(data, np.exp(fine[:, g]))[1]
    fcost = np.where(np.isfinite(fcost), fcost, np.inf)
    # The two lowest local minima of the fine grid are both refined: a sharp basin with the true minimum can
    # sit beside a flat one whose grid values are lower.
    pad = np.pad(fcost, ((0, 0), (1, 1)), constant_values=np.inf)
    local = (fcost <= pad[:, :-2]) & (fcost <= pad[:, 2:])
    ranked = np.argsort(np.where(local, fcost, np.inf), axis=1, kind="stable")[:, :2]
    rows = np.repeat(np.arange(data.size), 2)
    picks = ranked.reshape(-1)
    two = data.take(rows)
    lo_i, hi_i = np.maximum(picks - 1, 0), np.minimum(picks + 1, FINE - 1)
    tf2, f2 = _golden(two, fine[rows, lo_i], fine[rows, hi_i], np.exp(fine[rows, picks]), fcost[rows, picks])
    k = np.argmin(f2.reshape(-1, 2), axis=1)
    tf = tf2.reshape(-1, 2)[np.arange(data.size), k]
    return tf, _best_headway(data, tf)[0]


def _golden(data: EpisodeData, a: FloatArray, b: FloatArray, t0: FloatArray,
            f0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Golden section on ``log tf`` in ``[a, b]``; the start ``t0`` (cost ``f0``) when nothing better is found."""
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - phi * (b - a), a + phi * (b - a)
    fc, fd = _best_headway(data, np.exp(c))[1], _best_headway(data, np.exp(d))[1]
    for _ in range(GOLDEN):
        left = fc <= fd  # the minimum is in [a, d]: d <- c, new c
        a, b = np.where(left, a, c), np.where(left, d, b)
        keep = np.where(left, c, d)
        fkeep = np.where(left, fc, fd)
        new = np.where(left, b - phi * (b - a), a + phi * (b - a))
        fnew = _best_headway(data, np.exp(new))[1]
        c, d = np.where(left, new, keep), np.where(left, keep, new)
        fc, fd = np.where(left, fnew, fkeep), np.where(left, fkeep, fnew)
    t_best = np.exp(np.where(fc <= fd, c, d))
    f_best = np.minimum(fc, fd)
    return np.where(f_best <= f0, t_best, t0), np.minimum(f_best, f0)


@dataclass(frozen=True)
class HeadwaySplit:
    """``P``, ``tau_d`` (and ``d``) of one follower, from the target headways of its episodes.

    Attributes
    ----------
    P, tau_d : float
        Standstill headway [m] and reaction time [s].
    d : float
        Maximum deceleration [m/s^2] (``D_L`` unless fitted).
    method : str
        ``"regression"`` (bounded least squares of H on the target speeds) or
        ``"paper tau_d"`` (too few episodes or too narrow a speed spread: tau_d is
        the paper's 0.249 s and P the best fit with it).
    episodes : int
        Episodes used.
    """

    P: float
    tau_d: float
    d: float
    method: str
    episodes: int

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"P": self.P, "tau_d": self.tau_d, "d": self.d, "method": self.method, "episodes": self.episodes}


def split_headway(H: FloatArray, vT: FloatArray, *, d_free: bool = False) -> HeadwaySplit:
    """Split the target headways ``H`` [m] at target speeds ``vT`` [m/s] into ``P + tau_d vT`` (+ the d term).

    Bounded linear least squares (:data:`BOUNDS`); with fewer than 3 episodes or a
    speed spread below :data:`MIN_SPREAD`, ``tau_d`` is the paper's and only ``P`` is fitted.
    """
    n = int(H.size)
    (p_lo, p_hi), (t_lo, t_hi), (d_lo, d_hi) = BOUNDS["P"], BOUNDS["tau_d"], BOUNDS["d"]
    if n >= 3 + int(d_free) and float(np.ptp(vT)) >= MIN_SPREAD:
        cols = [np.ones(n), vT] + [vT * vT] * int(d_free)
        k_lo, k_hi = 0.5 / d_hi - 0.5 / D_L, 0.5 / d_lo - 0.5 / D_L
        lb = [p_lo, t_lo] + [k_lo] * int(d_free)
        ub = [p_hi, t_hi] + [k_hi] * int(d_free)
        sol = lsq_linear(np.column_stack(cols), H, bounds=(lb, ub)).x
        d = 1.0 / (2.0 * sol[2] + 1.0 / D_L) if d_free else D_L
        return HeadwaySplit(float(sol[0]), float(sol[1]), float(d), "regression", n)
    tau_d = PAPER["tau_d"]
    P = float(np.clip(np.mean(H - tau_d * vT), p_lo, p_hi)) if n else PAPER["P"]
    return HeadwaySplit(P, tau_d, D_L, "paper tau_d", n)


@dataclass(frozen=True)
class EpisodeFit:
    """The fit of one episode.

    Attributes
    ----------
    episode : Episode
        Where it is.
    params : dict
        ``p``, ``tau_d`` [s] and ``P`` [m] (and ``d`` [m/s^2] when fitted) that reproduce
        this episode's fitted quintic with the follower's ``tau_d`` (and ``d``): ``P`` is
        this episode's (``H - tau_d v_T``, not bounded), ``p = tf dv / L``; ``p`` is None
        when ``L <= 0.1 m`` (no approach in the paper's sense).
    tf : float
        Reaching time [s].
    headway_m : float
        Target headway ``H`` [m].
    rmse_gap_m, rmse_speed_mps : float
        Errors of the fitted quintic over the episode.
    p_class : str
        ``"below"`` 5/3, ``"monotone"`` (in [5/3, 5/2], Eq. 17), ``"above"`` 5/2, or ``"undefined"``.
    """

    episode: Episode
    params: dict[str, float | None]
    tf: float
    headway_m: float
    rmse_gap_m: float
    rmse_speed_mps: float
    p_class: str

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``mpc-acc fit --episodes``: ``t0, t1, dv0, gap0, params, rmse_gap_m`` and the rest."""
        e = self.episode
        p = self.params["p"]
        return {"t0": e.t0, "t1": e.t1, "dv0": e.dv0, "gap0": e.gap0, "params": dict(self.params),
                "rmse_gap_m": self.rmse_gap_m, "rmse_speed_mps": self.rmse_speed_mps, "tf": self.tf,
                "headway_m": self.headway_m, "p_class": self.p_class,
                "p_minus_p_star": None if p is None else p - P_STAR}


def p_class(p: float | None) -> str:
    """Where ``p`` falls against the monotone range [5/3, 5/2] of Eq. 17."""
    if p is None:
        return "undefined"
    lo, hi = P_MONOTONE
    return "below" if p < lo else ("above" if p > hi else "monotone")


def fit_episodes(items: Sequence[tuple[PairRecord, Episode]], *,
                 d_free: bool = False) -> tuple[list[EpisodeFit], dict[str, HeadwaySplit]]:
    """Fit the closed form to every episode at once.

    Parameters
    ----------
    items : sequence of (PairRecord, Episode)
        The episodes with their records (from :func:`~mpc_acc.calibration.episodes.find_episodes`).
    d_free : bool, optional
        Fit ``d`` as well (``d_l`` = :data:`D_L`); by default ``d = d_l`` and the
        ``v^2`` terms of Eq. 12 cancel, as in the paper's Eq. 14.

    Returns
    -------
    fits : list of EpisodeFit
        In the order of ``items``.
    splits : dict
        Record name -> its :class:`HeadwaySplit`.
    """
    if not items:
        return [], {}
    # Similar lengths together: each chunk is padded to its own longest episode only.
    order = np.argsort([e.i1 - e.i0 for _, e in items], kind="stable")
    n = len(items)
    tf, H = np.empty(n), np.empty(n)
    for c in range(0, n, CHUNK):
        sel = order[c:c + CHUNK]
        tf[sel], H[sel] = _fit_batch(episode_data([items[i] for i in sel]))
    data = episode_data(items)
    x, v = model_episode(data, tf, H)
    cnt = data.mask.sum(axis=1)
    rg = np.sqrt(np.sum(np.where(data.mask, (x - data.x_obs) ** 2, 0.0), axis=1) / cnt)
    rv = np.sqrt(np.sum(np.where(data.mask, (v - data.v_obs) ** 2, 0.0), axis=1) / cnt)
    vT = data.v_l0 + data.a_l0 * tf
    names = [r.name for r, _ in items]
    splits = {}
    for name in dict.fromkeys(names):
        sel = np.array([m == name for m in names])
        splits[name] = split_headway(H[sel], vT[sel], d_free=d_free)
    out = []
    for j, (r, e) in enumerate(items):
        sp = splits[r.name]
        k = 0.5 / sp.d - 0.5 / D_L
        P_e = float(H[j] - sp.tau_d * vT[j] - k * vT[j] ** 2)
        L = float(data.gap0[j] - P_e - sp.tau_d * data.v_l0[j])  # = gap0 - H + tau_d a_l0 tf (+ d term)
        p = float(tf[j] * (data.v_f0[j] - data.v_l0[j]) / L) if L > _L_MIN else None
        params: dict[str, float | None] = {"p": p, "tau_d": sp.tau_d, "P": P_e}
        if d_free:
            params["d"] = sp.d
        out.append(EpisodeFit(e, params, float(tf[j]), float(H[j]), float(rg[j]), float(rv[j]), p_class(p)))
    return out, splits
