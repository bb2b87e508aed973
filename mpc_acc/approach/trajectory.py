"""Sampled trajectories of an approach, shared by every solution method."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.limits import LimitProfile

__all__ = ["Trajectory", "limit_violations"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """Follower and leader motion sampled at times ``t``.

    Attributes
    ----------
    t : ndarray
        Times [s], increasing, starting at 0.
    x, v, a, jerk : ndarray
        Follower position [m], speed [m/s], acceleration [m/s^2], jerk [m/s^3].
    x_l, v_l, a_l : ndarray
        Leader position [m], speed [m/s], acceleration [m/s^2].
    """

    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    jerk: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray

    @property
    def gap(self) -> FloatArray:
        """Headway x_l - x [m]."""
        return self.x_l - self.x

    def summary(self) -> dict[str, float]:
        """Extremes and final relative state (the ``summary`` of ``solve --json``)."""
        i = int(np.argmin(self.a))
        return {
            "min_accel": float(self.a[i]),
            "t_min_accel": float(self.t[i]),
            "max_accel": float(np.max(self.a)),
            "max_abs_jerk": float(np.max(np.abs(self.jerk))),
            "min_speed": float(np.min(self.v)),
            "min_gap": float(np.min(self.gap)),
            "final_gap": float(self.gap[-1]),
            "final_rel_speed": float(self.v[-1] - self.v_l[-1]),
            "final_rel_accel": float(self.a[-1] - self.a_l[-1]),
        }

    def columns(self) -> dict[str, FloatArray]:
        """The trajectory as named columns (for CSV)."""
        return {
            "t_s": self.t,
            "x_m": self.x,
            "v_mps": self.v,
            "a_mps2": self.a,
            "jerk_mps3": self.jerk,
            "gap_m": self.gap,
            "x_leader_m": self.x_l,
            "v_leader_mps": self.v_l,
            "a_leader_mps2": self.a_l,
        }


def limit_violations(traj: Trajectory, limits: LimitProfile, tol: float = 1e-6) -> dict[str, Any]:
    """Largest excess of each limit over the samples of ``traj`` (0 when honoured).

    Returns a dict ``{name: excess}`` for ``accel_max``, ``accel_min``, ``jerk``,
    ``speed_min`` and ``time_gap`` (excess in m for the time gap: how far the gap
    falls short of ``time_gap * v``), plus ``ok``: every excess <= ``tol``.
    """
    jl = limits.jerk_limit(traj.v)
    ex = {
        "accel_max": float(np.max(traj.a - limits.a_max, initial=0.0)),
        "accel_min": float(np.max(limits.a_min - traj.a, initial=0.0)),
        "jerk": float(np.max(np.abs(traj.jerk) - jl, initial=0.0)),
        "speed_min": float(np.max(-traj.v, initial=0.0)),
        "time_gap": float(np.max(limits.time_gap * traj.v - traj.gap, initial=0.0)),
    }
    out: dict[str, Any] = dict(ex)
    out["ok"] = all(e <= tol for e in ex.values())
    return out
