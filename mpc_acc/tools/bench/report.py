"""Reporting: the markdown tables, the plot and the files of a benchmark report."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.tools.bench.agreement import METRIC_TOL, METRICS, OPEN_LOOP_MAX, OPEN_LOOP_OVER_FRACTION, OPEN_LOOP_TOL
from mpc_acc.tools.bench.cases import DOMPC, DOMPC_EXACT
from mpc_acc.tools.bench.paths import PATHS

__all__ = ["markdown_report", "plot_report", "write_outputs"]

Row = dict[str, Any]


def _ms(x: float) -> str:
    return "n/a" if not math.isfinite(x) else (f"{x * 1e3:.3f}" if x < 0.1 else f"{x * 1e3:.0f}")


def _time_table(rows: list[Row], scen: str, title: str, cell: Any) -> list[str]:
    """One table of a scenario: a line per controller, a column per N, ``cell(row)`` in each."""
    horizons = sorted({r["N"] for r in rows})
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    lines = [f"### {scen}: {title}", "",
             "| controller | " + " | ".join(f"N = {n}" for n in horizons) + " |",
             "|---|" + "---:|" * len(horizons)]
    for lab in labels:
        cells = []
        for n in horizons:
            r = next((x for x in rows if x["scenario"] == scen and x["N"] == n and x["controller"] == lab), None)
            cells.append("" if r is None else cell(r))
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _share(r: Row) -> str:
    share = r.get("over_budget_share", math.nan)
    return "n/a" if share is None or not math.isfinite(share) else f"{100.0 * share:.2g}%"


def _tail_cell(r: Row) -> str:
    return (f"{_ms(r['p95_s'])} / {_ms(r.get('p99_s', math.nan))} / {_ms(r.get('p999_s', math.nan))} / "
            f"{_ms(r['max_s'])} ({_share(r)})")


def _tails_table(tails: list[Row]) -> list[str]:
    lines = ["### Step-time tails of mpc-qp (defaults, shield on, whole runs, no warm-up dropped)", "",
             "| run | N | dt [s] | steps | median [ms] | p95 [ms] | p99 [ms] | p99.9 [ms] | max [ms] "
             "| budget [ms] | over budget | deadline misses |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in tails:
        lines.append(f"| {r['scenario']} | {r['N']} | {r['dt']:g} | {r['samples']} | {_ms(r['median_s'])} | "
                     f"{_ms(r['p95_s'])} | {_ms(r['p99_s'])} | {_ms(r['p999_s'])} | {_ms(r['max_s'])} | "
                     f"{_ms(r['budget_s'])} | {r['over_budget_steps']} ({_share(r)}) | "
                     f"{r.get('deadline_misses', 0)} |")
    lines.append("")
    return lines


def _agreement_table(rows: list[Row]) -> list[str]:
    lines = [f"### Behaviour agreement with the reference: open loop (|commanded jerk difference| on the "
             f"same observations [m/s^3]: at most {OPEN_LOOP_OVER_FRACTION:.0%} of the steps above "
             f"{OPEN_LOOP_TOL:g}, none above {OPEN_LOOP_MAX:g}) and closed loop (|metric difference|, "
             f"tolerance {METRIC_TOL:g})", "",
             f"| scenario | N | controller | reference | open-loop max | p99 | steps > {OPEN_LOOP_TOL:g} | ok | "
             + " | ".join(METRICS) + " | ok |",
             "|---|---:|---|---|---:|---:|---:|---|" + "---:|" * len(METRICS) + "---|"]
    for r in rows:
        ag = r.get("agreement")
        if ag is None:
            continue
        ol = r.get("open_loop")
        ol_cells = ("- | - | - | -" if ol is None else
                    f"{ol['max_abs_diff']:.1e} | {ol['p99_abs_diff']:.1e} | {ol['over_tol']} | "
                    f"{'yes' if ol['ok'] else '**NO**'}")
        diff_cells = " | ".join(f"{ag['diffs'][k]:.1e}" for k in METRICS)
        lines.append(f"| {r['scenario']} | {r['N']} | {r['controller']} | {r['reference']} | {ol_cells} | "
                     f"{diff_cells} | {'yes' if ag['ok'] else '**NO**'} |")
    lines.append("")
    return lines


def _reference_table(rows: list[Row]) -> list[str]:
    lines = ["### Reference metrics (do-mpc)", "",
             "| scenario | N | run | " + " | ".join(METRICS) + " | failures |",
             "|---|---:|---|" + "---:|" * len(METRICS) + "---:|"]
    for r in rows:
        if r["controller"] in (DOMPC, DOMPC_EXACT):
            met = " | ".join(f"{r['metrics'][k]:.4f}" for k in METRICS)
            lines.append(f"| {r['scenario']} | {r['N']} | {r['controller']} | {met} | {r['solver']['failures']} |")
    lines.append("")
    return lines


def _paths_table(paths: list[Row]) -> list[str]:
    lines = ["### mpc-qp solve paths on the shipped scenarios (defaults, shield on)", "",
             "| scenario | steps | closed form | parametric KKT | banded KKT | banded, soft rows | cached KKT "
             "| interior point | OSQP | other | median step [ms] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in paths:
        counts: dict[str, int] = dict(r["counts"])
        by_path = [counts.pop(k, 0) for k in PATHS]
        other = sum(counts.values())
        pct = [f"{cnt} ({100.0 * cnt / max(r['steps'], 1):.0f}%)" for cnt in by_path]
        lines.append(f"| {r['scenario']} | {r['steps']} | {' | '.join(pct)} | {other} | "
                     f"{_ms(r['median_step_s'])} |")
    lines.append("")
    return lines


def markdown_report(report: dict[str, Any]) -> str:
    """The markdown tables of a :func:`~mpc_acc.tools.bench.runner.run_bench` report."""
    rows = report["closed_loop"]
    m = report["machine"]
    lines = [f"Machine: {m['nproc']} CPUs, {m['cpu']}, Python {m['python']}; "
             f"load average at start {', '.join(f'{x:.2f}' for x in m['loadavg_at_start'])}.", ""]
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        lines += _time_table(rows, scen, "median step time [ms] (ratio to do-mpc at the same N)",
                             lambda r: f"{_ms(r['median_s'])} ({r['ratio_vs_dompc']:.3g}x)")
        lines += _time_table(rows, scen, "p95 / p99 / p99.9 / max step time [ms] (share of steps over the "
                             "step budget, 20 % of dt)", _tail_cell)
    lines += _agreement_table(rows)
    lines += _reference_table(rows)
    b = report["batch"]
    lines.append(f"Closed form (approach_coefficients + evaluate): {b['approaches_per_s']:.3g} approaches/s "
                 f"({b['n']} per batch, median of {b['repeats']}: {b['batch_s'] * 1e3:.1f} ms).")
    lines.append("")
    lines.append("| collocation problem | first solve (with build) [ms] | median solve [ms] |")
    lines.append("|---|---:|---:|")
    for name, c in report["collocation"].items():
        lines.append(f"| {name} | {c['first_s'] * 1e3:.1f} | {c['median_s'] * 1e3:.1f} |")
    lines.append("")
    if report.get("paths"):
        lines += _paths_table(report["paths"])
    if report.get("tails"):
        lines += _tails_table(report["tails"])
    if report["mismatches"]:
        lines.append("**Behaviour mismatches:**")
        lines.append("")
        lines += [f"* {x}" for x in report["mismatches"]]
    else:
        lines.append("All compared controllers agree with their do-mpc reference within the tolerances.")
    lines.append("")
    return "\n".join(lines)


def plot_report(report: dict[str, Any], path: Path) -> None:
    """Median step time against N, one panel per scenario, log-log, written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["closed_loop"]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(6.0 * len(scenarios), 4.5), squeeze=False)
    for ax, scen in zip(axes[0], scenarios, strict=True):
        for lab in labels:
            pts = sorted((r["N"], r["median_s"]) for r in rows if r["scenario"] == scen and r["controller"] == lab)
            ns, ts = zip(*pts, strict=True)
            style = "--" if lab.startswith("do-mpc") else "-"
            ax.plot(ns, np.asarray(ts) * 1e3, style, marker="o", label=lab)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("horizon N")
        ax.set_ylabel("median step time [ms]")
        ax.set_title(scen)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _json_clean(x: Any) -> Any:
    """``x`` with non-finite floats as None: strict JSON has no NaN or Infinity."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_clean(v) for v in x]
    return x


def write_outputs(report: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    """Write ``bench.md``, ``bench.json`` and ``bench.png`` into ``out_dir`` (created if missing).

    Returns
    -------
    dict
        ``{"markdown": path, "json": path, "plot": path}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": out / "bench.md", "json": out / "bench.json", "plot": out / "bench.png"}
    paths["markdown"].write_text(markdown_report(report))
    paths["json"].write_text(json.dumps(_json_clean(report), indent=2))
    plot_report(report, paths["plot"])
    return paths
