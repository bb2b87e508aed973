"""Goodness of fit of a simulated trajectory against the recorded one (Punzo et al.'s measures on spacing).

- ``rmse_gap_m``: root mean square error of the gap (spacing) [m], the objective of the calibration;
- ``rmse_speed_mps``: the same for the follower's speed [m/s];
- ``nrmse``: ``rmse_gap / sqrt(mean(gap_obs^2))`` (normalised RMSE of spacing);
- ``theil_u``: Theil's inequality coefficient of spacing,
  ``rmse_gap / (sqrt(mean(gap_sim^2)) + sqrt(mean(gap_obs^2)))``, 0 for a perfect fit, 1 at worst.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_acc.calibration.records import FloatArray

__all__ = ["goodness_of_fit", "rmse"]


def rmse(sim: FloatArray, obs: FloatArray) -> float:
    """Root mean square of ``sim - obs``."""
    d = np.asarray(sim) - np.asarray(obs)
    return float(math.sqrt(float(np.mean(d * d))))


def goodness_of_fit(gap_sim: FloatArray, gap_obs: FloatArray, v_sim: FloatArray, v_obs: FloatArray) -> dict[str, float]:
    """``rmse_gap_m``, ``rmse_speed_mps``, ``nrmse`` and ``theil_u`` (see the module docstring)."""
    r = rmse(gap_sim, gap_obs)
    obs_rms = math.sqrt(float(np.mean(np.square(gap_obs))))
    sim_rms = math.sqrt(float(np.mean(np.square(gap_sim))))
    return {"rmse_gap_m": r, "rmse_speed_mps": rmse(v_sim, v_obs), "nrmse": r / obs_rms if obs_rms > 0 else 0.0,
            "theil_u": r / (sim_rms + obs_rms) if sim_rms + obs_rms > 0 else 0.0}
