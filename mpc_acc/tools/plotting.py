"""Figures of approach solutions (headless: the Agg backend is used)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.approach.trajectory import Trajectory
from mpc_acc.io import atomic_write
from mpc_acc.limits import LimitProfile

__all__ = ["plot_approach", "plot_run", "save_figure"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    plt = _pyplot()
    try:
        return atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi), binary=True)
    finally:
        plt.close(fig)


def plot_approach(
    curves: Sequence[tuple[str, Trajectory]],
    limits: LimitProfile,
    path: str | Path,
    target_gap: float | None = None,
    title: str = "",
) -> Path:
    """Headway, speed, acceleration and jerk against time, with the limits drawn.

    Parameters
    ----------
    curves : sequence of (label, Trajectory)
        Trajectories to overlay.
    limits : LimitProfile
        Drawn as dashed lines (acceleration, jerk, time-gap headway).
    path : str or Path
        PNG file to write.
    target_gap : float, optional
        The target headway S(tf), drawn as a horizontal line.
    title : str
        Figure title.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax_g, ax_v, ax_a, ax_j = axes
    for label, tr in curves:
        ax_g.plot(tr.t, tr.gap, label=label)
        ax_v.plot(tr.t, tr.v, label=label)
        ax_a.plot(tr.t, tr.a, label=label)
        ax_j.plot(tr.t, tr.jerk, label=label)
    ref = curves[0][1]
    ax_v.plot(ref.t, ref.v_l, "k:", label="leader")
    if target_gap is not None:
        ax_g.axhline(target_gap, color="k", ls=":", lw=1, label=f"target {target_gap:.3g} m")
    if limits.time_gap > 0:
        ax_g.plot(ref.t, limits.time_gap * ref.v, "r--", lw=1, label=f"time gap {limits.time_gap:g} s")
    for val, name in ((limits.a_max, "a_max"), (limits.a_min, "a_min")):
        if math.isfinite(val):
            ax_a.axhline(val, color="r", ls="--", lw=1, label=name)
    if math.isfinite(limits.jerk_max):
        jl = limits.jerk_limit(ref.v)
        ax_j.plot(ref.t, jl, "r--", lw=1, label="|jerk| limit")
        ax_j.plot(ref.t, -jl, "r--", lw=1)
    ax_g.set_ylabel("headway [m]")
    ax_v.set_ylabel("speed [m/s]")
    ax_a.set_ylabel("acceleration [m/s$^2$]")
    ax_j.set_ylabel("jerk [m/s$^3$]")
    ax_j.set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_run(results: Sequence[Any], path: str | Path, title: str = "") -> Path:
    """Closed-loop runs: gap with the target gap, speeds, acceleration and jerk with the limits, step time.

    Parameters
    ----------
    results : sequence of SimResult
        Runs of one scenario to overlay (e.g. one per controller).
    path : str or Path
        PNG file to write.
    title : str
        Figure title (default: the scenario name).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(8, 12), sharex=True)
    ax_g, ax_v, ax_a, ax_j, ax_t = axes
    first = results[0]
    lim = first.scenario.limits
    ax_v.plot(first.t, first.v_l, "k:", label="leader")
    for res in results:
        lab = res.controller
        (line,) = ax_g.plot(res.t, res.gap, label=lab)
        ax_g.plot(res.t, res.target_gap(), ls="--", lw=0.8, color=line.get_color())
        ax_v.plot(res.t, res.v, label=lab)
        ax_a.plot(res.t, res.a, label=lab)
        jerk = np.diff(res.a) / res.scenario.dt if res.a.size > 1 else np.zeros(0)
        ax_j.plot(res.t[1:], jerk, label=lab)
        ax_t.semilogy(res.t, np.maximum(res.step_time, 1e-7) * 1e3, label=lab)
    if lim.time_gap > 0:
        ax_g.plot(first.t, lim.time_gap * first.v, "r:", lw=1, label=f"time gap {lim.time_gap:g} s")
    for val, name in ((lim.a_max, "a_max"), (lim.a_min, "a_min")):
        if math.isfinite(val):
            ax_a.axhline(val, color="r", ls="--", lw=1, label=name)
    if math.isfinite(lim.jerk_max):
        jl = lim.jerk_limit(first.v)
        ax_j.plot(first.t, jl, "r--", lw=1, label="|jerk| limit")
        ax_j.plot(first.t, -jl, "r--", lw=1)
    ax_g.set_ylabel("gap [m] (dashed: target)")
    ax_v.set_ylabel("speed [m/s]")
    ax_a.set_ylabel("accel [m/s$^2$]")
    ax_j.set_ylabel("jerk [m/s$^3$]")
    ax_t.set_ylabel("step time [ms]")
    ax_t.set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or first.scenario.name)
    fig.tight_layout()
    return save_figure(fig, path)
