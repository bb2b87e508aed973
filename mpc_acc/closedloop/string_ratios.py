"""Time-domain string-stability ratios of a platoon run: how a disturbance grows from vehicle to vehicle.

For each consecutive pair (vehicle ``i - 1`` ahead, ``i`` behind; vehicle 0 is the
head leader) the ratio of vehicle ``i``'s norm to vehicle ``i - 1``'s, in L2 and
L-infinity, of three signals:

* the speed error ``v - v(0)`` (the deviation from the initial, equilibrium speed);
* the acceleration ``a``;
* the spacing error ``e = (gap - S) - (gap - S)(0)``, ``S`` the proper headway of
  Eq. 12 (pairs of two followers only: the head leader has no gap).

A ratio above 1 means the disturbance grew from ``i - 1`` to ``i``.  A norm of a
signal that is zero (no disturbance) gives no ratio (``None``).  Pairs are
compared over the time both vehicles ran (a collision ends a run).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["RATIO_KEYS", "string_ratios"]

FloatArray = npt.NDArray[np.float64]

RATIO_KEYS = ("speed_l2", "speed_linf", "accel_l2", "accel_linf", "spacing_l2", "spacing_linf")
"""The ratios of each pair, in this order."""

_TINY = 1e-12  # a norm at or below this is no disturbance


def _norms(x: FloatArray) -> tuple[float, float]:
    if x.size == 0:
        return 0.0, 0.0
    return float(np.sqrt(np.mean(x * x))), float(np.max(np.abs(x)))


def _ratio(num: float, den: float) -> float | None:
    return num / den if den > _TINY else None


def string_ratios(v: Sequence[FloatArray], a: Sequence[FloatArray],
                  spacing_error: Sequence[FloatArray | None]) -> dict[str, Any]:
    """Ratios of the L2 and L-infinity norms between consecutive vehicles.

    Parameters
    ----------
    v, a : sequence of ndarray
        Speed [m/s] and acceleration [m/s^2] of vehicles 0 (head leader) to N,
        sampled on one time grid from ``t = 0`` (a shorter array: a run that
        stopped early).
    spacing_error : sequence of ndarray or None
        The spacing error [m] of each vehicle (None for the head leader).

    Returns
    -------
    dict
        ``pairs``: one dict per pair with ``ahead``, ``behind`` and the ratios
        :data:`RATIO_KEYS` (None where undefined); ``max``: the largest of each
        ratio over the pairs (None if no pair has it).
    """
    pairs: list[dict[str, Any]] = []
    for i in range(1, len(v)):
        n = min(v[i - 1].size, v[i].size)
        row: dict[str, Any] = {"ahead": i - 1, "behind": i}
        sigs = {
            "speed": (v[i - 1][:n] - v[i - 1][0], v[i][:n] - v[i][0]) if n else (np.zeros(0), np.zeros(0)),
            "accel": (a[i - 1][:n], a[i][:n]),
        }
        ahead_e, behind_e = spacing_error[i - 1], spacing_error[i]
        if ahead_e is not None and behind_e is not None:
            m = min(ahead_e.size, behind_e.size)
            sigs["spacing"] = (ahead_e[:m], behind_e[:m])
        for key in ("speed", "accel", "spacing"):
            if key not in sigs:
                row[f"{key}_l2"] = row[f"{key}_linf"] = None
                continue
            (l2_a, inf_a), (l2_b, inf_b) = _norms(sigs[key][0]), _norms(sigs[key][1])
            row[f"{key}_l2"] = _ratio(l2_b, l2_a)
            row[f"{key}_linf"] = _ratio(inf_b, inf_a)
        pairs.append(row)
    worst: dict[str, float | None] = {}
    for key in RATIO_KEYS:
        vals = [p[key] for p in pairs if p[key] is not None]
        worst[key] = max(vals) if vals else None
    return {"pairs": pairs, "max": worst}
