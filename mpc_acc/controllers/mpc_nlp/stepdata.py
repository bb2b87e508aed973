"""The per-step numbers of mpc-nlp's NLP: parameters, variable bounds and the initial guess.

Each step fills the NLP's parameter vector (initial state, stage lengths,
leader prediction, per-stage weights and targets, ``v_set``, follow/cruise),
the bounds of the decision vector (acceleration and jerk limits, ``v >= 0``,
slacks ``>= 0``) and a primal guess: the previous plan re-sampled on the new
stage grid, or coasting at the current speed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.controllers.common.horizon import (
    horizon_length,
    speed_floor,
    stage_lengths,
    stage_times,
    terminal_stiffness,
    tracked_stages,
)
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_nlp.options import MpcNlpOptions
from mpc_acc.controllers.mpc_nlp.plan import Plan, eval_plan
from mpc_acc.controllers.mpc_nlp.transcription import NlpTranscription

__all__ = ["StepData", "StepParams", "terminal_gain"]

FloatArray = npt.NDArray[np.float64]


def terminal_gain(gain_approach: float, gain_regulation: float, t_rem: float, t_h: float) -> float:
    """Gain of the terminal weights: the approach gain when the arrival is the horizon end.

    The geometric blend ``gain_regulation * (gain_approach / gain_regulation)
    ** (T_rem / T_h)`` goes from the regulation gain (``T_rem = 0``) to the
    approach gain (``T_rem >= T_h``), continuous as the arrival moves into
    the horizon (mpc-qp switches instead, on whether any stage is untracked).
    """
    frac = min(t_rem / t_h, 1.0)
    return gain_regulation * (gain_approach / gain_regulation) ** frac


class StepParams(NamedTuple):
    """The parameter vector of one step and the grid and leader prediction it encodes."""

    par: FloatArray
    """The NLP's parameter vector."""
    hs: FloatArray
    """Stage lengths [s], shape (N,)."""
    tk: FloatArray
    """Stage-end times from the observation [s], shape (N + 1,)."""
    x_l: FloatArray
    """Predicted leader position from the follower's [m] (zeros in cruise)."""
    v_l: FloatArray
    """Predicted leader speed [m/s] (zeros in cruise)."""
    a_l: FloatArray
    """Predicted leader acceleration [m/s^2] (zeros in cruise)."""


class StepData:
    """Builds the per-step data of one :class:`NlpTranscription`.

    Parameters
    ----------
    nlp : NlpTranscription
        The NLP whose layout the data follow.
    config : ControllerConfig
        Horizon, ``dt`` and limits.
    options : MpcNlpOptions
        The stage grid and the weights.
    """

    def __init__(self, nlp: NlpTranscription, config: ControllerConfig, options: MpcNlpOptions) -> None:
        self.nlp = nlp
        self.config = config
        self.options = options

    def params(self, obs: Observation, mode: str, t_rem: float, v_set: float) -> StepParams:
        """Parameter vector, stage lengths, stage-end times and the leader prediction."""
        cfg, o, sl = self.config, self.options, self.nlp.slices
        n = cfg.horizon
        t_h = horizon_length(t_rem, n, cfg.dt) if mode == "follow" else n * cfg.dt
        hs = stage_lengths(t_h, n, cfg.dt, o.uniform_stages)
        tk = stage_times(hs, t_end=t_h)  # the last time exactly T_h (mpc-qp keeps the sum)
        par = np.zeros(self.nlp.n_par)
        par[sl["init"]] = [max(obs.v, 0.0), obs.a]
        par[sl["hs"]] = hs
        par[sl["vset"]] = v_set
        if mode == "follow":
            # No cap on the leader's acceleration phase (mpc-qp: 3 s); positions from the follower's.
            xl, vl, al = leader_prediction(obs.v_l, obs.a_l, tk, x0=obs.gap)
            post = tracked_stages(tk, t_rem).astype(float)  # the stages after the planned arrival
            par[sl["xl"]] = xl
            par[sl["vl"]] = vl
            par[sl["rv"]] = vl[1:]
            par[sl["ra"]] = al[1:]
            ws = post * o.w_gap * hs
            wv = post * o.w_v * hs
            wa = post * o.w_a * hs
            ks, kv, ka = terminal_stiffness(t_h, terminal_gain(o.terminal_gain, o.terminal_gain_reg, t_rem, t_h))
            ws[-1] += ks
            wv[-1] += kv
            wa[-1] += ka
            par[sl["ws"]] = ws
            par[sl["wv"]] = wv
            par[sl["wa"]] = wa
            par[sl["follow"]] = 1.0
        else:
            xl = np.zeros(n + 1)
            vl = np.zeros(n + 1)
            al = np.zeros(n + 1)
            par[sl["rv"]] = np.full(n, v_set)
            par[sl["ra"]] = 0.0
            par[sl["ws"]] = 0.0
            par[sl["wv"]] = o.w_cruise_v * hs
            par[sl["wa"]] = o.w_cruise_a * hs
            par[sl["follow"]] = 0.0
        return StepParams(par, hs, tk, xl, vl, al)

    def bounds(self, obs: Observation, tk: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds of the decision vector."""
        lim = self.config.limits
        n, nx = self.nlp.n, self.nlp.nx
        lbx = np.full(self.nlp.nw, -np.inf)
        ubx = np.full(self.nlp.nw, np.inf)
        jmax = lim.jerk_max
        a0 = obs.a
        # Acceleration limits, widened only as far as an initial acceleration
        # outside them cannot be brought back at the jerk limit (keeps the NLP feasible).
        lo = np.full(n + 1, lim.a_min)
        hi = np.full(n + 1, lim.a_max)
        if math.isfinite(jmax):
            lo = np.minimum(lo, a0 + jmax * tk)
            hi = np.maximum(hi, a0 - jmax * tk)
        else:
            lo[0], hi[0] = min(lo[0], a0), max(hi[0], a0)
        lbx[2:nx:3] = lo
        ubx[2:nx:3] = hi
        lbx[1:nx:3] = 0.0  # v >= 0
        # ... relaxed to the fastest speed reachable at each stage end when even that is negative
        # (braking hard near a stop: the NLP had no solution, "Infeasible_Problem_Detected").
        floor = speed_floor(float(obs.v), float(a0), np.diff(tk), lim.a_max, float(jmax)) \
            if math.isfinite(jmax) else None
        if floor is not None:
            lbx[4:nx:3] = floor
        if self.nlp.jerk_is_bound and math.isfinite(jmax):
            lbx[nx : nx + n] = -jmax
            ubx[nx : nx + n] = jmax
        lbx[nx + n : nx + 3 * n] = 0.0  # slacks
        return lbx, ubx

    def initial_guess(self, obs: Observation, tk: FloatArray, prev: Plan | None) -> FloatArray:
        """The primal guess: ``prev`` re-sampled on the grid ``tk``, else coasting at the current speed."""
        n, nx = self.nlp.n, self.nlp.nx
        w0 = np.zeros(self.nlp.nw)
        if prev is not None:
            # Previous plan re-sampled on the new stage grid (the stage lengths
            # change every step with the shrinking horizon, so a plain shift by
            # one stage would put every node at the wrong time).
            tt = np.asarray(obs.t + tk, dtype=float)
            _, xs, vs, as_ = eval_plan(prev.t, prev.x, prev.v, prev.a, prev.jerk, tt)
            xs = xs - xs[0]
            mid = np.asarray(obs.t + 0.5 * (tk[:-1] + tk[1:]), dtype=float)
            us = eval_plan(prev.t, prev.x, prev.v, prev.a, prev.jerk, mid)[0]
            X = np.vstack([xs, vs, as_])
            X[1, 0], X[2, 0] = max(obs.v, 0.0), obs.a
            w0[:nx] = X.T.ravel()
            w0[nx : nx + n] = [r[3] for r in us]
        else:
            v0 = max(obs.v, 0.0)
            w0[:nx] = np.vstack([v0 * tk, np.full(n + 1, v0), np.zeros(n + 1)]).T.ravel()
        if self.nlp.transcription == "radau":
            # Interior collocation values: interpolate the stage ends linearly.
            X = w0[:nx].reshape(n + 1, 3)
            z = np.concatenate([(1 - s) * X[:-1] + s * X[1:] for s in self.nlp.radau_tau], axis=1)  # (n, 6)
            w0[nx + 3 * n :] = z.ravel()
        return w0
