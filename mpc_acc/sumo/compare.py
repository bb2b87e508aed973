"""SUMO's car-following models against the library's controllers, behind the same replayed leader.

Every row runs the same straight SUMO scenario (one follower behind a leader
replaying a trace): SUMO drives the follower with one of its models
(:data:`SUMO_MODEL_PARAMS`, SUMO's documented defaults with the library's time
headway ``tau = 1 s``), or the library drives it with a registry controller.
Their metrics are computed alike (:func:`~mpc_acc.closedloop.metrics.compute_metrics`):
SUMO's acceleration is its ``(v_k - v_{k-1}) / dt`` (piecewise-constant speed
per step under the Euler update), the library's is its exact plant's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from mpc_acc.sumo.bridge import run_sumo
from mpc_acc.sumo.scenario import SumoScenario

__all__ = ["LIBRARY_CONTROLLERS", "SUMO_MODEL_PARAMS", "compare_models", "markdown_table"]

SUMO_MODEL_PARAMS: dict[str, tuple[str, dict[str, object]]] = {
    # label -> (SUMO carFollowModel, vType attributes); accel 2.6, decel 4.5, emergencyDecel 9 m/s^2,
    # minGap 2.5 m are SUMO's defaults, given here so that the table says what ran.
    "ACC": ("ACC", {"accel": 2.6, "decel": 4.5, "emergencyDecel": 9.0, "tau": 1.0}),
    "CACC": ("CACC", {"accel": 2.6, "decel": 4.5, "emergencyDecel": 9.0, "tau": 1.0}),
    "IDM": ("IDM", {"accel": 2.6, "decel": 4.5, "emergencyDecel": 9.0, "tau": 1.0, "delta": 4.0}),
    "Krauss": ("Krauss", {"accel": 2.6, "decel": 4.5, "emergencyDecel": 9.0, "tau": 1.0, "sigma": 0.5}),
    "Krauss sigma=0": ("Krauss", {"accel": 2.6, "decel": 4.5, "emergencyDecel": 9.0, "tau": 1.0, "sigma": 0.0}),
}
"""The SUMO models of the comparison and their parameters."""

LIBRARY_CONTROLLERS = ("mpc-qp", "minjerk", "idm")
"""The library's controllers of the comparison by default (``mpc-nlp`` is slow on a whole cycle)."""


def compare_models(scenario: SumoScenario, sumo_models: Mapping[str, tuple[str, dict[str, object]]] | None = None,
                   controllers: Sequence[str] = LIBRARY_CONTROLLERS) -> list[dict[str, Any]]:
    """Run the follower of a straight scenario with each SUMO model and each library controller.

    Parameters
    ----------
    scenario : SumoScenario
        A straight-road scenario (its leader is replayed; one follower is used).
    sumo_models : mapping, optional
        Label -> (SUMO model, vType attributes); default :data:`SUMO_MODEL_PARAMS`.
    controllers : sequence of str
        Registry names.

    Returns
    -------
    list of dict
        One row each: ``follower`` (``sumo:<label>`` or the registry name), ``params``,
        ``collisions``, ``min_gap`` [m], ``min_time_gap`` [s], ``rms_jerk``,
        ``max_abs_jerk`` [m/s^3], ``limit_violations`` (total), ``emergency_brakes``,
        ``mean_speed`` [m/s].
    """
    one = replace(scenario, vehicles=1)
    rows = []
    for label, (model, params) in (sumo_models if sumo_models is not None else SUMO_MODEL_PARAMS).items():
        res = run_sumo(replace(one, control_every=0, model=model, vtype=dict(params)))
        rows.append(_row(f"sumo:{label}", ", ".join(f"{k}={v}" for k, v in params.items()), res))
    for name in controllers:
        res = run_sumo(replace(one, control_every=1), controller=name)
        rows.append(_row(name, "library defaults, shielded" if name.startswith("mpc") else "library defaults", res))
    return rows


def _row(follower: str, params: str, res: Any) -> dict[str, Any]:
    run = res.vehicle("f1")
    m = run.metrics
    return {"follower": follower, "params": params, "collisions": run.collisions, "min_gap": m.get("min_gap"),
            "min_time_gap": m.get("min_time_gap"), "rms_jerk": m.get("rms_jerk"),
            "max_abs_jerk": m.get("max_abs_jerk"), "limit_violations": m["limit_violations"]["total"],
            "emergency_brakes": run.emergency_brakes, "mean_speed": float(run.v.mean())}


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The comparison as a Markdown table."""
    head = ("| follower | collisions | min gap [m] | min time gap [s] | rms jerk [m/s^3] | max abs jerk [m/s^3] "
            "| limit violations | emergency brakes | mean speed [m/s] |")
    lines = [head, "|" + " --- |" * 9]

    def num(x: float | None, fmt: str = ".3f") -> str:
        return "-" if x is None else format(x, fmt)

    for r in rows:
        lines.append(f"| {r['follower']} | {r['collisions']} | {num(r['min_gap'])} | {num(r['min_time_gap'])} "
                     f"| {num(r['rms_jerk'])} | {num(r['max_abs_jerk'])} | {r['limit_violations']} "
                     f"| {r['emergency_brakes']} | {num(r['mean_speed'])} |")
    return "\n".join(lines)
