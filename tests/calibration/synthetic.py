"""Synthetic records for the calibration tests: a leader of known motion, a follower of a known model."""

from __future__ import annotations

import numpy as np

from mpc_acc.calibration.loop import run_model
from mpc_acc.calibration.models import model_spec
from mpc_acc.calibration.records import PairRecord


def record(t: np.ndarray, v_l: np.ndarray, a_l: np.ndarray, x_l: np.ndarray, v: np.ndarray, a: np.ndarray,
           x: np.ndarray, name: str = "synthetic:2") -> PairRecord:
    """A record whose follower is (x, v, a) and whose leader is (x_l, v_l, a_l), exactly."""
    return PairRecord(name=name, source="synthetic", follower=2, t=t, gap=x_l - x, v=v, a=a, v_smooth=v, x=x, x_l=x_l,
                      v_l=v_l, a_l=a_l, v_l_raw=v_l)


def sine_leader(duration: float = 60.0, dt: float = 0.1, v0: float = 20.0, amp: float = 3.0,
                period: float = 25.0, gap0: float = 30.0) -> tuple[np.ndarray, ...]:
    """t, v_l, a_l, x_l (x_l(0) = gap0 ahead of a follower at 0)."""
    t = np.arange(round(duration / dt) + 1) * dt
    w = 2 * np.pi / period
    v_l = v0 + amp * np.sin(w * t)
    a_l = amp * w * np.cos(w * t)
    x_l = gap0 + v0 * t + amp / w * (1 - np.cos(w * t))
    return t, v_l, a_l, x_l


def model_record(model: str, theta: list[float], v_f0: float = 22.0, **kw: float) -> PairRecord:
    """The follower driven by ``model`` with ``theta`` behind a sine leader: a record the fit must recover."""
    t, v_l, a_l, x_l = sine_leader(**kw)
    z = np.zeros_like(t)
    seed = record(t, v_l, a_l, x_l, np.full_like(t, v_f0), z, z)  # only the leader and the initial state are used
    run = run_model(model_spec(model), theta, seed)
    return record(t, v_l, a_l, x_l, run.v, run.a, run.x)
