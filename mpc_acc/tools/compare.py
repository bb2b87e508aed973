"""Every controller on every scenario: a metrics table (markdown, CSV) and one figure per scenario."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import SimResult, simulate
from mpc_acc.controllers import controller_names
from mpc_acc.io import atomic_write
from mpc_acc.tools.plotting import plot_run

__all__ = ["COLUMNS", "compare", "metrics_row"]

COLUMNS = (
    "scenario", "controller", "steps", "collisions", "min_gap", "min_time_gap", "min_time_gap_settled", "min_ttc",
    "min_accel", "max_accel", "max_abs_jerk", "rms_jerk", "violations_commanded", "violations_realised",
    "final_gap", "final_rel_speed", "time_to_settle", "failures", "fallbacks", "median_step_us", "p95_step_us",
    "max_step_us",
)


def metrics_row(res: SimResult) -> dict[str, Any]:
    """One table row of a run."""
    m, s = res.metrics, res.solver
    lv = m.get("limit_violations", {})
    return {
        "scenario": res.scenario.name, "controller": res.controller, "steps": s["steps"],
        "collisions": m["collisions"], "min_gap": m.get("min_gap"), "min_time_gap": m.get("min_time_gap"),
        "min_time_gap_settled": m.get("min_time_gap_settled"), "min_ttc": m.get("min_ttc"),
        "min_accel": m.get("min_accel"), "max_accel": m.get("max_accel"), "max_abs_jerk": m.get("max_abs_jerk"),
        "rms_jerk": m.get("rms_jerk"),
        "violations_commanded": lv.get("commanded_accel", 0) + lv.get("commanded_jerk", 0),
        "violations_realised": lv.get("realised_accel", 0) + lv.get("realised_jerk", 0),
        "final_gap": m.get("final_gap"), "final_rel_speed": m.get("final_rel_speed"),
        "time_to_settle": m.get("time_to_settle"), "failures": s["failures"], "fallbacks": s["fallbacks"],
        "median_step_us": s["median_step_s"] * 1e6, "p95_step_us": s["p95_step_s"] * 1e6,
        "max_step_us": s["max_step_s"] * 1e6,
    }


def _cell(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def compare(
    scenario_files: Sequence[str | Path],
    controllers: Sequence[str] | None = None,
    out: str | Path = "comparison",
    duration: float | None = None,
    overrides: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Run every controller on every scenario; write ``metrics.md``, ``metrics.csv`` and a PNG per scenario.

    Parameters
    ----------
    scenario_files : sequence of path
        Scenario files.
    controllers : sequence of str, optional
        Registry names (default: all).
    out : path
        Output folder.
    duration : float, optional
        Cut every run to this many seconds (a short setting for CI).
    overrides : sequence of str
        Extra ``--set`` items applied to every scenario.
    """
    names = list(controllers or controller_names())
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for f in scenario_files:
        extra = list(overrides) + ([f"simulation.duration={duration}"] if duration else [])
        runs = []
        for name in names:
            sc = load_scenario(f, [*extra, f"controller.name={name}"])
            res = simulate(sc)
            runs.append(res)
            rows.append(metrics_row(res))
        plot_run(runs, out_dir / f"{Path(f).stem}.png")
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + " --- |" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r[c]) for c in COLUMNS) + " |" for r in rows]
    md = "# Closed-loop comparison\n\nTimes in microseconds; gaps in m; accelerations in m/s^2.\n\n" + "\n".join(lines)
    atomic_write(out_dir / "metrics.md", lambda fh: fh.write(md + "\n"))

    def csv_writer(fh: Any) -> None:
        import csv

        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow(["" if r[c] is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else r[c]) for c in COLUMNS])

    atomic_write(out_dir / "metrics.csv", csv_writer)
    return rows
