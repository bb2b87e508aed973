"""Run the whole benchmark, from :class:`BenchSettings` or from the command line.

::

    from mpc_acc.tools.bench import BenchSettings, run_bench, write_outputs
    report = run_bench(BenchSettings())          # or BenchSettings.short()
    paths = write_outputs(report, "bench-out")   # bench.md, bench.json, bench.png

``mpc-acc bench`` and ``scripts/bench.py`` share :func:`add_arguments` and
:func:`run_from_args`. This module is imported whenever the CLI builds its
parser, so it imports the closed loop, the controllers and the solvers only
inside :func:`run_bench` (``mpc-acc list`` must not pay for them).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from mpc_acc.errors import InputError
from mpc_acc.tools.bench.cases import DOMPC, BenchSettings

__all__ = ["add_arguments", "main", "run_bench", "run_from_args"]


@dataclass
class _Report:
    settings: dict[str, Any]
    machine: dict[str, Any]
    closed_loop: list[dict[str, Any]] = field(default_factory=list)
    batch: dict[str, Any] = field(default_factory=dict)
    collocation: dict[str, Any] = field(default_factory=dict)
    paths: list[dict[str, Any]] = field(default_factory=list)
    tails: list[dict[str, Any]] = field(default_factory=list)
    mismatches: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def _open_loop_mismatch(where: str, ol: dict[str, Any]) -> str:
    from mpc_acc.tools.bench.agreement import OPEN_LOOP_MAX, OPEN_LOOP_TOL

    first = ol["first_over_t"]
    return (f"{where}: open loop, commanded jerk differs on the same observation by more than {OPEN_LOOP_TOL:g} "
            f"m/s^3 on {ol['over_tol']} of {ol['steps']} steps (allowed {ol['allowed_over']}; first at t = "
            f"{first if first is None else round(first, 1)} s), by up to {ol['max_abs_diff']:.3g} "
            f"(t = {ol['t_max']:.1f} s; allowed {OPEN_LOOP_MAX:g})")


def _closed_loop_mismatch(where: str, ag: dict[str, Any], ol: dict[str, Any] | None) -> str:
    from mpc_acc.tools.bench.agreement import METRIC_TOL

    why = ("open loop not checked" if ol is None else
           "open loop agrees: the closed loop amplifies solver-level differences"
           if ol["ok"] else "open loop differs too")
    return (f"{where}: closed loop, max metric difference {ag['max_abs_diff']:.3g} > {METRIC_TOL:g} "
            f"({ag['diffs']}); {why}")


def run_bench(settings: BenchSettings | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the whole benchmark.

    Every scenario at every N with every controller
    (:func:`~mpc_acc.tools.bench.cases.controller_specs`) is timed
    (:func:`~mpc_acc.tools.bench.timing.timed_run`), each MPC checked against
    its do-mpc reference (:mod:`~mpc_acc.tools.bench.agreement`); then the
    solve-path report, the tail runs (:mod:`~mpc_acc.tools.bench.tails`, if
    ``settings.tails``), the closed-form throughput and the collocation times.

    Parameters
    ----------
    settings : BenchSettings, optional
        Defaults to the full benchmark.
    progress : callable, optional
        Called with a line of text after every closed-loop run.

    Returns
    -------
    dict
        JSON-ready: ``settings``, ``machine``, ``closed_loop`` (one row per
        scenario, N and controller: step-time stats, metrics, ``ratio_vs_dompc``
        and ``agreement`` with its reference), ``batch``, ``collocation``,
        ``paths`` (:func:`~mpc_acc.tools.bench.paths.solve_paths`), ``tails``
        (:func:`~mpc_acc.tools.bench.tails.tail_runs`; empty without), ``mismatches``, ``wall_s``.
    """
    from mpc_acc.tools.bench.agreement import metric_agreement, open_loop_agreement
    from mpc_acc.tools.bench.cases import bench_scenario, controller_specs
    from mpc_acc.tools.bench.paths import solve_paths
    from mpc_acc.tools.bench.tails import tail_runs
    from mpc_acc.tools.bench.timing import batch_throughput, collocation_times, machine_info, timed_run

    s = settings or BenchSettings()
    t_start = time.perf_counter()
    rep = _Report(settings=asdict(s), machine=machine_info())
    specs = controller_specs()
    by_label = {spec.label: spec for spec in specs}
    for scen in s.scenarios:
        for N in s.horizons:
            sc = bench_scenario(scen, s.duration, N)
            rows: dict[str, dict[str, Any]] = {}
            for spec in specs:
                row = {"scenario": sc.name, "N": N, "controller": spec.label,
                       **timed_run(spec, sc, s.repeats, s.warmup_steps)}
                rows[spec.label] = row
                if progress is not None:
                    progress(f"{sc.name} N={N} {spec.label}: median {row['median_s'] * 1e3:.3f} ms")
            ref_t = rows[DOMPC]["median_s"]
            for spec in specs:
                row = rows[spec.label]
                row["ratio_vs_dompc"] = row["median_s"] / ref_t if ref_t > 0 else math.nan
                if spec.reference is not None:
                    where = f"{sc.name} N={N} {spec.label} vs {spec.reference}"
                    ag = row["agreement"] = metric_agreement(row, rows[spec.reference])
                    ol = row["open_loop"] = (open_loop_agreement(spec, by_label[spec.reference], sc)
                                             if s.open_loop else None)
                    row["reference"] = spec.reference
                    if ol is not None and not ol["ok"]:
                        rep.mismatches.append(_open_loop_mismatch(where, ol))
                    if not ag["ok"]:
                        rep.mismatches.append(_closed_loop_mismatch(where, ag, ol))
                    if progress is not None:
                        olt = "not checked" if ol is None else f"{ol['max_abs_diff']:.2g}"
                        progress(f"{where}: open-loop max |d jerk| {olt}, closed-loop max |d metric| "
                                 f"{ag['max_abs_diff']:.2g}")
                rep.closed_loop.append(row)
    rep.paths = solve_paths(duration=s.path_duration)
    if s.tails:
        rep.tails = tail_runs()
        if progress is not None:
            for r in rep.tails:
                progress(f"tail {r['scenario']}: p99 {r['p99_s'] * 1e3:.3f} ms, max {r['max_s'] * 1e3:.3f} ms, "
                         f"{r['over_budget_steps']} of {r['samples']} steps over budget")
    rep.batch = batch_throughput(s.batch_size, s.batch_repeats, s.seed)
    rep.collocation = collocation_times(s.collocation_problems, s.collocation_repeats)
    rep.wall_s = time.perf_counter() - t_start
    return asdict(rep)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the benchmark's options (``--short``, ``--out``, ``--repeats``) to ``parser``.

    Shared by ``mpc-acc bench`` and ``scripts/bench.py``.
    """
    parser.add_argument("--short", action="store_true", help="a few seconds of closed loop, N = 10 only (CI)")
    parser.add_argument("--out", default="bench-out", help="output directory (default: bench-out)")
    parser.add_argument("--repeats", type=int, default=None,
                        help="timed repeats of every closed-loop run (integer >= 1; default: 3, 1 with --short)")
    return parser


def run_from_args(args: argparse.Namespace) -> int:
    """Run the benchmark for parsed :func:`add_arguments` options; write and print the report.

    Returns
    -------
    int
        1 if a behaviour check failed (a mismatch), else 0.

    Raises
    ------
    InputError
        If ``--repeats`` is below 1.
    """
    from mpc_acc.tools.bench.report import markdown_report, write_outputs

    settings = BenchSettings.short() if args.short else BenchSettings()
    if args.repeats is not None:
        if args.repeats < 1:
            raise InputError(f"--repeats = {args.repeats} out of range (allowed: integer >= 1)")
        settings = replace(settings, repeats=args.repeats)
    report = run_bench(settings, progress=lambda line: print(line, file=sys.stderr, flush=True))
    paths = write_outputs(report, args.out)
    print(markdown_report(report))
    for kind, path in paths.items():
        print(f"{kind}: {path}", file=sys.stderr)
    return 1 if report["mismatches"] else 0


def main(argv: list[str] | None = None) -> int:
    """``python scripts/bench.py [--short] [--out DIR] [--repeats N]``; returns the exit status.

    0 when every behaviour check passed, 1 on a mismatch, 2 for bad arguments.
    """
    parser = add_arguments(argparse.ArgumentParser(
        prog="bench.py", description="Benchmark the controllers' per-step cost against do-mpc."))
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except InputError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
