"""The figure of ``mpc-acc fit --plot``: observed and simulated gap, speed and acceleration over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpc_acc.calibration.records import PairRecord
from mpc_acc.calibration.trajectory import ModelFit
from mpc_acc.tools.plotting import save_figure

__all__ = ["plot_fit"]


def plot_fit(rec: PairRecord, fits: list[ModelFit], path: str | Path) -> Path:
    """Write three panels (gap, speed, acceleration) with the record and every model; the split is marked."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    obs = (rec.gap, rec.v, rec.a)
    for ax, y, label in zip(axes, obs, ("gap [m]", "speed [m/s]", "acceleration [m/s^2]"), strict=True):
        ax.plot(rec.t, y, color="black", lw=1.2, label="observed")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].plot(rec.t, rec.v_l, color="0.6", lw=0.8, label="leader")
    for f in fits:
        t = np.concatenate([f.cal_run.t, f.val_run.t + f.split_s])
        for ax, key in zip(axes, ("gap", "v", "a"), strict=True):
            ax.plot(t, np.concatenate([getattr(f.cal_run, key), getattr(f.val_run, key)]), lw=0.9,
                    label=f"{f.model} (val {f.validation['rmse_gap_m']:.2f} m)" if key == "gap" else None)
    if fits:
        for ax in axes:
            ax.axvline(fits[0].split_s, color="0.4", ls="--", lw=0.8)
    axes[0].legend(fontsize=8, ncol=3)
    axes[1].legend(fontsize=8)
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(f"{rec.name} ({rec.driver}): calibration | validation")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
