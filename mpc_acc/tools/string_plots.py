"""Figures of platoons and string stability: the string in time and space, and the gain against the period."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.tools.plotting import _pyplot, save_figure

__all__ = ["plot_platoon", "plot_string_gain"]


def plot_platoon(result: Any, path: str | Path, title: str = "") -> Path:
    """Time-space diagram, speeds and gaps of every vehicle of a platoon run.

    Parameters
    ----------
    result : PlatoonResult
        The run (:func:`~mpc_acc.closedloop.platoon.simulate_platoon`).
    path : str or Path
        PNG file to write.
    title : str
        Figure title (default: the scenario, the size and the controllers).
    """
    plt = _pyplot()
    fig, (ax_x, ax_v, ax_g) = plt.subplots(3, 1, figsize=(9, 11), sharex=True)
    xs, vs = result.positions(), result.speeds()
    size = len(result.vehicles)
    cmap = plt.get_cmap("viridis")
    t = result.t
    for i, (x, v) in enumerate(zip(xs, vs, strict=True)):
        color = "k" if i == 0 else cmap((i - 1) / max(size - 1, 1))
        lw = 1.6 if i == 0 else 1.0
        label = "leader" if i == 0 else (f"{i}" if size <= 10 or i in (1, size) else None)
        ax_x.plot(t[: x.size], x, color=color, lw=lw, label=label)
        ax_v.plot(t[: v.size], v, color=color, lw=lw, label=label)
        if i:
            r = result.vehicles[i - 1]
            ax_g.plot(r.t, r.gap, color=color, lw=lw, label=label)
            if r.collision and r.collision_time is not None:
                ax_g.plot([r.collision_time], [0.0], "rx", ms=9)
    first = result.vehicles[0]
    ax_g.plot(first.t, first.target_gap(), "k--", lw=0.8, label="S (follower 1)")
    ax_x.set_ylabel("position [m] (leader starts at 0)")
    ax_v.set_ylabel("speed [m/s]")
    ax_g.set_ylabel("gap to the vehicle ahead [m]")
    ax_g.set_xlabel("time [s]")
    for ax in (ax_x, ax_v, ax_g):
        ax.grid(True, alpha=0.3)
    ax_v.legend(fontsize=7, loc="best", ncol=2, title="vehicle", title_fontsize=7)
    pl = result.platoon
    names = sorted(set(pl.controllers))
    fig.suptitle(title or f"{pl.scenario.name}: platoon of {size} ({', '.join(names)}, {pl.update})")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_string_gain(curves: Sequence[Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Small-signal gain between consecutive vehicles against the period, one curve per sweep.

    Parameters
    ----------
    curves : sequence of dict
        Sweeps (:func:`~mpc_acc.tools.string_stability.sweep`): ``periods_s``,
        ``gain``, ``controller``, optionally ``analytic_gain`` and ``label``.
    path : str or Path
        PNG file to write.
    title : str
        Figure title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for c in curves:
        label = c.get("label") or c["controller"]
        periods = np.asarray(c["periods_s"], dtype=float)
        (line,) = ax.semilogx(periods, c["gain"], "o-", ms=3, label=f"{label} (max {c['max_gain']:.4f})")
        if c.get("analytic_gain") is not None:
            ax.semilogx(periods, c["analytic_gain"], "--", color=line.get_color(), lw=1, label=f"{label}: analytic")
    ax.axhline(1.0, color="r", lw=1, ls=":", label="|Γ| = 1")
    ticks = [p for p in (1, 2, 3, 5, 10, 20, 40, 80, 160, 320) if periods.min() <= p <= periods.max()]
    ax.set_xticks(ticks, [f"{p:g}" for p in ticks])
    ax.minorticks_off()
    ax.set_xlabel("period of the leader's speed oscillation [s]")
    ax.set_ylabel("speed amplitude ratio |Γ| (behind / ahead)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "string stability: small-signal gain between consecutive vehicles")
    fig.tight_layout()
    return save_figure(fig, path)
