"""The timing harness: per-step cost of a controller in closed loop, closed-form throughput, collocation.

* :func:`timed_run` builds a controller once and runs a scenario ``repeats``
  times; the time of a step is the simulation's ``step_time`` (wall time of
  ``controller.step``). The first ``warmup`` steps of every repeat are dropped
  and the rest of all repeats pooled into median, p95, p99, p99.9, max and
  the share of steps over the step budget (:func:`step_time_stats`).
* :func:`batch_throughput`: approaches per second of the closed form on a
  batch of random approaches, median of repeats.
* :func:`collocation_times`: solve time of the collocation OCP, median of
  repeats after a first (building) solve.
"""

from __future__ import annotations

import math
import os
import platform
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mpc_acc.tools.bench.agreement import METRICS
from mpc_acc.tools.bench.cases import ControllerSpec, problem_path

if TYPE_CHECKING:
    from mpc_acc.closedloop.scenario import Scenario

__all__ = ["batch_throughput", "collocation_times", "machine_info", "step_time_stats", "timed_run"]


def step_time_stats(times: list[float], budget_s: float | None = None) -> dict[str, Any]:
    """Median, percentiles, max and the steps over a budget of pooled step times.

    Parameters
    ----------
    times : list of float
        Step times [s].
    budget_s : float, optional
        Step budget [s]; None: no budget (the over-budget counts are 0).

    Returns
    -------
    dict
        ``median_s``, ``p95_s``, ``p99_s``, ``p999_s`` (99.9th percentile),
        ``max_s`` [s] (NaN when empty), ``samples``, ``budget_s`` [s] (or None),
        ``over_budget_steps`` (times strictly above the budget) and
        ``over_budget_share`` (of the samples; NaN when empty).
    """
    arr = np.asarray(times, dtype=float)
    over = int(np.count_nonzero(arr > budget_s)) if budget_s is not None else 0
    tail = {"samples": int(arr.size), "budget_s": budget_s, "over_budget_steps": over,
            "over_budget_share": over / arr.size if arr.size else math.nan}
    if arr.size == 0:
        return {"median_s": math.nan, "p95_s": math.nan, "p99_s": math.nan, "p999_s": math.nan, "max_s": math.nan,
                **tail}
    return {"median_s": float(np.median(arr)), "p95_s": float(np.percentile(arr, 95)),
            "p99_s": float(np.percentile(arr, 99)), "p999_s": float(np.percentile(arr, 99.9)),
            "max_s": float(arr.max()), **tail}


def timed_run(spec: ControllerSpec, sc: Scenario, repeats: int, warmup: int) -> dict[str, Any]:
    """Build ``spec``'s controller once and run ``sc`` ``repeats`` times (``spec.repeats`` if set).

    Returns
    -------
    dict
        ``build_s`` (construction time [s]), the :func:`step_time_stats` of
        the pooled step times after ``warmup`` steps of every repeat (budget:
        the default step budget of :func:`~mpc_acc.closedloop.simulation.simulate`,
        20 % of ``dt``), and the
        first run's ``metrics`` (:data:`~mpc_acc.tools.bench.agreement.METRICS`
        and ``collision``) and ``solver`` counts (``steps``, ``failures``,
        ``fallbacks``).
    """
    from mpc_acc.closedloop.metrics import STEP_BUDGET_FRACTION
    from mpc_acc.closedloop.simulation import simulate

    t0 = time.perf_counter()
    ctrl = spec.build(sc.config)
    build_s = time.perf_counter() - t0
    times: list[float] = []
    metrics: dict[str, Any] = {}
    solver: dict[str, Any] = {}
    for r in range(max(1, spec.repeats or repeats)):
        res = simulate(sc, ctrl)
        times.extend(res.step_time[warmup:].tolist())
        if r == 0:
            metrics = {k: res.metrics.get(k) for k in METRICS}
            solver = {k: res.solver.get(k) for k in ("steps", "failures", "fallbacks")}
            metrics["collision"] = bool(res.collision)
    return {"build_s": build_s, **step_time_stats(times, STEP_BUDGET_FRACTION * sc.dt), "metrics": metrics,
            "solver": solver}


def batch_throughput(n: int = 1_000_000, repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """Closed-form approaches per second (coefficients + one evaluation each).

    Parameters
    ----------
    n : int
        Random approaches per batch: follower 15..35 m/s, leader 5..(v - 1) m/s,
        gap 30..250 m, accelerations within +-1 m/s^2, ``tf`` from ``p* L / dv``.
    repeats : int
        Timed batches; the median is reported.
    seed : int
        Random seed.

    Returns
    -------
    dict
        ``approaches_per_s`` (median), ``batch_s`` (median wall time), ``n``, ``repeats``.
    """
    from mpc_acc.approach.closed_form import P_STAR, approach_coefficients, evaluate

    rng = np.random.default_rng(seed)
    v = rng.uniform(15.0, 35.0, n)
    vl = rng.uniform(5.0, v - 1.0)
    gap = rng.uniform(30.0, 250.0, n)
    af = rng.uniform(-1.0, 1.0, n)
    P, tau_d = 6.0, 1.0
    L = np.maximum(gap - (P + tau_d * vl), 1.0)
    tf = P_STAR * L / (v - vl)
    s = rng.uniform(0.0, 1.0, n) * tf
    walls = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        c = approach_coefficients(v, af, gap, vl, 0.0, P, tau_d, tf)
        x, _, _, _ = evaluate(c, s)
        walls.append(time.perf_counter() - t0)
        if not np.all(np.isfinite(x)):  # pragma: no cover - sanity
            raise RuntimeError("non-finite closed-form batch")
    med = float(np.median(walls))
    return {"n": n, "repeats": len(walls), "batch_s": med, "approaches_per_s": n / med}


def collocation_times(problems: tuple[str, ...], repeats: int = 5) -> dict[str, dict[str, Any]]:
    """Median solve time of :func:`~mpc_acc.approach.collocation.solve_collocation` after the first (building) solve.

    Parameters
    ----------
    problems : tuple of str
        Approach files (shipped names unless absolute paths).
    repeats : int
        Timed solves per problem.

    Returns
    -------
    dict
        Per problem (by file stem): ``first_s`` (build + solve), ``median_s``, ``repeats``.
    """
    from mpc_acc.approach.collocation import solve_collocation
    from mpc_acc.approach.problem import load_approach

    out: dict[str, dict[str, Any]] = {}
    for name in problems:
        path = problem_path(name)
        appr = load_approach(path)
        t0 = time.perf_counter()
        solve_collocation(appr)
        first = time.perf_counter() - t0
        walls = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            solve_collocation(appr)
            walls.append(time.perf_counter() - t0)
        out[path.stem] = {"first_s": first, "median_s": float(np.median(walls)), "repeats": len(walls)}
    return out


def machine_info() -> dict[str, Any]:
    """CPU count and model, Python, platform and the load average at the start (timings depend on all)."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = (math.nan, math.nan, math.nan)
    return {"nproc": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "platform": platform.platform(), "loadavg_at_start": list(load)}
