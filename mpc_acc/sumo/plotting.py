"""The time-space diagram of a SUMO run: every vehicle's position against time, coloured by speed."""

from __future__ import annotations

from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from mpc_acc.io import atomic_write

if TYPE_CHECKING:
    from mpc_acc.sumo.result import SumoResult

__all__ = ["plot_time_space"]


def plot_time_space(result: SumoResult, path: str | Path, loop_length: float | None = None,
                    title: str | None = None, window: float | None = 120.0) -> Path:
    """Write the time-space diagram of ``result`` to a PNG.

    Parameters
    ----------
    result : SumoResult
        The run.
    path : str or Path
        The PNG.
    loop_length : float, optional
        A ring's length [m]: positions are taken along it (a wave runs backwards
        as bands of slow, dark points); else the distance driven.
    title : str, optional
        Default: the scenario's name.
    window : float, optional
        Show the last ``window`` seconds only [s] (a 600 s ring run is too dense to read
        whole); None: the whole run.

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 5.5))
    vmax = max((float(np.max(r.v)) for r in result.vehicles if r.v.size), default=1.0)
    sc = None
    t_end = max((float(r.t[-1]) for r in result.vehicles if r.t.size), default=0.0)
    t_from = t_end - window if window is not None else -np.inf
    every = max(1, round(0.2 / result.dt))  # a point every 0.2 s draws each trajectory as a line
    for run in result.vehicles:
        keep = slice(None, None, every)
        t, v = run.t[keep], run.v[keep]
        s = (np.mod(run.pos, loop_length) if loop_length else run.x)[keep]
        shown = t >= t_from
        sc = ax.scatter(t[shown], s[shown], c=v[shown], s=5.0 if run.library else 2.0, cmap="RdYlGn",
                        vmin=0.0, vmax=vmax, marker="s" if run.library else "o", linewidths=0)
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="speed [m/s]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position along the ring [m]" if loop_length else "distance driven [m]")
    ax.set_title((title or result.name) + ("  (library vehicles: squares)" if any(
        r.library for r in result.vehicles) else ""))
    fig.tight_layout()

    def writer(fh: IO[Any]) -> None:
        fig.savefig(fh, format="png", dpi=110)

    out = atomic_write(path, writer, binary=True)
    plt.close(fig)
    return out
