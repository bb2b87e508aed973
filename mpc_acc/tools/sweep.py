"""Parameter sweeps: one scenario run at every point of a grid of its fields, on any executor.

::

    mpc-acc sweep leader_brake --grid leader.decel=1:3:5 --grid controller.horizon=20:50:2 --json

Each ``--grid section.field=start:stop:count`` is a linearly spaced axis
(``count`` values from ``start`` to ``stop``, both included; ``count = 1`` is
``start`` alone); the sweep runs the cartesian product, each point as the
``--set`` overrides of one run, validated like any file. The points run on the
calibration's executors (serial, ``--workers N`` local processes, or a Dask
cluster with ``--scheduler ADDRESS``) and the results are identical wherever
they ran: every run is *reproducible* (mpc-qp and mpc-nlp without their time
budget, whose deadline misses would depend on the load of the machine the point
ran on; a ``controller.options.step_budget`` of the grid or file still applies
to the scenario's own controller).
"""

from __future__ import annotations

import argparse
import itertools
import math
from typing import Any

import numpy as np

from mpc_acc.calibration.executor import make_executor
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import controller_names, make_controller, without_time_budget
from mpc_acc.errors import ProblemError
from mpc_acc.io import check_output_path, dumps_json, write_csv

__all__ = ["MAX_POINTS", "add_arguments", "grid_points", "parse_axis", "run_from_args", "run_point", "sweep"]

MAX_POINTS = 10_000
"""Most points of one sweep (a grid is the product of its axes: a typo in a count multiplies it)."""

METRICS = ("min_gap", "min_time_gap", "rms_jerk", "max_abs_jerk", "min_accel", "max_accel", "collisions")


def parse_axis(text: str) -> tuple[str, list[float]]:
    """``section.field=start:stop:count`` -> (``section.field``, the values).

    Raises
    ------
    ProblemError
        Not of that form, non-finite numbers, or ``count`` not an integer in [1, MAX_POINTS].
    """
    key, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or "." not in key or len(parts) != 3:
        raise ProblemError("--grid", text, "section.field=start:stop:count")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise ProblemError("--grid", text, "section.field=start:stop:count with numbers start, stop and an "
                                           "integer count") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ProblemError("--grid", text, "finite start and stop")
    if not 1 <= count <= MAX_POINTS:
        raise ProblemError("--grid", text, f"a count in [1, {MAX_POINTS}]")
    values = [start] if count == 1 else [float(v) for v in np.linspace(start, stop, count)]
    return key.strip(), values


def grid_points(axes: list[tuple[str, list[float]]]) -> list[dict[str, float]]:
    """The cartesian product of the axes, as ``{field: value}`` per point (the first axis slowest)."""
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        raise ProblemError("--grid", ", ".join(keys), "each field on one axis only")
    n = math.prod(len(v) for _, v in axes)
    if n > MAX_POINTS:
        raise ProblemError("--grid", f"{n} points", f"at most {MAX_POINTS} points")
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in axes))]


def _override(key: str, value: float) -> str:
    """The ``--set`` text of a grid value (integral values as integers: ``controller.horizon=20``)."""
    return f"{key}={int(value)}" if float(value).is_integer() else f"{key}={value!r}"


def run_point(source: str, overrides: tuple[str, ...], controller: str | None) -> dict[str, Any]:
    """One run of the sweep (a top-level function of plain arguments: it runs on any executor).

    Returns the run's metrics (:data:`METRICS`, limit violations summed), its solver
    failures and deadline misses.
    """
    sc = load_scenario(source, list(overrides))
    name = controller or sc.controller
    res = simulate(sc, make_controller(name, without_time_budget(name, sc.config_for(name))))  # see the module
    m = res.metrics
    out: dict[str, Any] = {k: (None if m[k] is None else int(m[k]) if k == "collisions" else float(m[k]))
                           for k in METRICS}
    out["limit_violations"] = int(sum(int(v) for v in m["limit_violations"].values()))
    out["failures"] = int(res.solver.get("failures", 0))
    out["deadline_misses"] = int(res.solver.get("deadline_misses", 0))
    return out


def sweep(source: str, axes: list[tuple[str, list[float]]], controller: str | None = None,
          base: tuple[str, ...] = (), workers: int | None = None, scheduler: Any = None) -> dict[str, Any]:
    """Run ``source`` at every grid point (``base`` overrides first); returns the sweep as a JSON object.

    Every point is checked (loaded and validated) here before any runs, so a bad
    value fails at once, with its file and field.
    """
    if controller is not None and controller not in controller_names():
        raise ProblemError("--controller", controller, ", ".join(controller_names()))
    points = grid_points(axes)
    items = []
    for p in points:
        ov = (*base, *(_override(k, v) for k, v in p.items()))
        load_scenario(source, list(ov))  # validation only
        items.append((source, ov, controller))
    ex = make_executor(workers, scheduler)
    try:
        results = ex.map(run_point, items)
    finally:
        close = getattr(ex, "close", None)
        if close is not None:
            close()
    return {"scenario": source, "controller": controller or load_scenario(source).controller,
            "executor": ex.name, "axes": {k: v for k, v in axes},
            "points": [{"values": p, **r} for p, r in zip(points, results, strict=True)]}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mpc-acc sweep``."""
    p.add_argument("file", help="a scenario file or a shipped name")
    p.add_argument("--grid", action="append", default=[], metavar="SECTION.FIELD=START:STOP:COUNT", required=True,
                   help="an axis of the grid (repeat for more: the sweep runs their product)")
    p.add_argument("--controller", default=None, help="controller of every run (default: the file's)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override a field of every run")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="run the points on N local processes")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run the points on a Dask cluster")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", metavar="CSV", help="one row per point")


def run_from_args(args: argparse.Namespace) -> int:
    """``mpc-acc sweep``: exit 0; bad input raises (the CLI maps it to exit 2)."""
    axes = [parse_axis(a) for a in args.grid]
    if args.csv is not None:
        check_output_path(args.csv, "--csv")
    out = sweep(args.file, axes, args.controller, tuple(args.set), args.workers, args.scheduler)
    if args.csv:
        keys = [k for k, _ in axes]
        cols: dict[str, Any] = {k: [p["values"][k] for p in out["points"]] for k in keys}
        for k in (*METRICS, "limit_violations", "failures", "deadline_misses"):
            cols[k] = [math.nan if p[k] is None else p[k] for p in out["points"]]
        write_csv(args.csv, cols)
    if args.json:
        print(dumps_json(out))
    else:
        for p in out["points"]:
            vals = ", ".join(f"{k}={v:g}" for k, v in p["values"].items())
            print(f"{vals}: min_gap {p['min_gap']:.3f} m, rms_jerk {p['rms_jerk']:.4f} m/s^3, "
                  f"collisions {p['collisions']}, violations {p['limit_violations']}, failures {p['failures']}")
    return 0
