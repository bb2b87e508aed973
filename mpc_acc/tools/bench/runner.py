"""Benchmark: per-step cost of the controllers against a do-mpc reference, and batch throughput.

::

    from mpc_acc.tools.bench.runner import BenchSettings, run_bench, write_outputs
    report = run_bench(BenchSettings())          # or BenchSettings.short()
    paths = write_outputs(report, "bench-out")   # bench.md, bench.json, bench.png

What is measured
----------------
* **Closed loop.** Each scenario (``problems/leader_brake.toml`` and
  ``problems/stop_and_go.toml``, run for ``duration`` s at their 10 Hz) is
  simulated with every controller at every horizon N. The time of a step is
  the simulation's ``step_time`` (wall time of ``controller.step``); the
  first ``warmup_steps`` steps of every repeat are dropped and the rest of all
  repeats pooled into median, p95 and max.
* **Like with like.** mpc-qp runs with ``t_arrival_max = 0`` and mpc-nlp
  with ``engage_dv = 1e3`` (and its weights set to mpc-qp's), so that neither
  ever engages a time-scaled approach: both then solve the regulation problem
  that :class:`~mpc_acc.tools.bench.dompc_ref.DoMpcController` transcribes.
  The safety shield is off for every controller (it is not part of the
  optimisation being timed).
* **Behaviour check.** Before times are compared, each MPC is checked
  against its do-mpc reference at the same N: mpc-qp (every backend) against
  do-mpc on mpc-qp's tangent headway (the same QP), mpc-nlp against do-mpc on
  the exact Eq. 12 headway and mpc-nlp's unbounded leader-acceleration
  prediction (the same NLP), in two ways:

  - *open loop*: in one more (untimed) run of the MPC's closed loop the
    reference is stepped on the very same observation every step, and the
    two commanded jerks are compared (:data:`OPEN_LOOP_TOL`,
    :data:`OPEN_LOOP_OVER_FRACTION`, :data:`OPEN_LOOP_MAX`). This tests that
    both solve the same problem to the same answer, step by step, and is not
    affected by how the closed loop propagates differences;
  - *closed loop*: the metrics (min gap, min acceleration, final gap, rms
    jerk) of the MPC's own closed loop against the reference's own closed
    loop (:data:`METRIC_TOL`). This is what a user sees, but it also measures
    the loop's sensitivity: the plant's standstill (a stop inside a step
    resets the acceleration to 0) turns a 1e-8 difference in a planned
    ``v >= 0`` into a 0.05 m/s^2 step of the realised acceleration.

  Either exceeding its tolerance is reported as a mismatch.
* **Closed form.** Approaches per second of
  :func:`~mpc_acc.approach.closed_form.approach_coefficients` plus
  :func:`~mpc_acc.approach.closed_form.evaluate` (at one time per approach) on a batch
  of random approaches, median of repeats.
* **Collocation.** Solve time of :func:`~mpc_acc.approach.collocation.solve_collocation`
  on ``problems/paper_approach.toml`` and ``problems/hard_approach.toml``,
  median of repeats after a first (building) solve.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.catalog import shipped_dir
from mpc_acc.closedloop.scenario import Scenario, load_scenario
from mpc_acc.controllers import Command, Controller, ControllerConfig, Observation, make_controller
from mpc_acc.errors import InputError

__all__ = [
    "METRICS",
    "METRIC_TOL",
    "OPEN_LOOP_MAX",
    "OPEN_LOOP_OVER_FRACTION",
    "OPEN_LOOP_TOL",
    "PATHS",
    "PATH_SCENARIOS",
    "BenchSettings",
    "ControllerSpec",
    "add_arguments",
    "batch_throughput",
    "collocation_times",
    "controller_specs",
    "machine_info",
    "main",
    "markdown_report",
    "open_loop_agreement",
    "run_bench",
    "run_from_args",
    "solve_paths",
    "write_outputs",
]

PROBLEMS = shipped_dir()

METRICS = ("min_gap", "min_accel", "final_gap", "rms_jerk")
"""Closed-loop metrics compared against the do-mpc reference."""

METRIC_TOL = 1e-3
"""Largest accepted difference of each closed-loop metric from the reference run [m, m/s^2, m/s^3].

Both sides solve the same problem each step, and the stable closed loop
damps most differences, but not all: where the plan stops the follower
(``v_1 = 0`` active) the plant's standstill event is decided by the sign of
a ~1e-8 solver residual. Measured on stop_and_go at N = 10 (IPOPT's planned
``v_1 = -1.0e-8`` against Clarabel's ``+9.2e-11``, first jerks 2e-6 apart on
the same observation): one step of 0.047 m/s^2 in the realised
acceleration, 6.2e-4 m/s^3 in rms_jerk. 1e-3 covers that, is ten times
finer than the centimetre resolution at which the metrics are read, and
the open-loop check (:data:`OPEN_LOOP_TOL`) tells such loop sensitivity
apart from a different answer. A violation is reported, not hidden.
"""

OPEN_LOOP_TOL = 1e-2
"""Per-step tolerance of |commanded jerk - reference's| on the same observation [m/s^3].

1e-2 m/s^3 held over one 0.1 s step is :data:`METRIC_TOL` (1e-3 m/s^2) in the
acceleration one step ahead: the closed-loop tolerance applied to a single
step. A different problem or a failed solve shows as O(0.1..1) m/s^3 (a
stage-end time 1e-16 s off where the leader stops: 1.2; OSQP through
qpsolvers hitting max_iter: 5). Solver accuracy stays below it but is visible
in the table (max and p99). Measured on stop_and_go at N = 10 against do-mpc
(IPOPT, tol 1e-8): DAQP 3.5e-5, Clarabel 1.9e-4 (qpsolvers' defaults; the
first jerk is only weighted by ``w_u h``, so a 1e-8 objective gap allows
~1e-4 in it), proxqp 3.3e-3 (qpsolvers' defaults), mpc-qp's OSQP 2.1e-2 with
one polish refinement pass (``polish_refine_iter = 1``: OSQP accepts a
polished point that merely improves on the eps = 1e-2 ADMM point; 3e-4 left in
the initial-state rows) and 7.9e-4 with three.

The open-loop check passes when at most :data:`OPEN_LOOP_OVER_FRACTION` of
the steps exceed this and none exceeds :data:`OPEN_LOOP_MAX`.
"""

OPEN_LOOP_OVER_FRACTION = 0.01
"""Fraction of the steps (rounded down) that may exceed :data:`OPEN_LOOP_TOL`.

For isolated degenerate steps: at standstill behind a stopped leader, with
the gap a few mm short, ``v >= 0`` binds with a tiny multiplier and the
objective is flat in the jerk, so interior-point solvers stop ``mu /
lambda`` away from the bound. Measured on leader_brake at N = 25: mpc-nlp
(IPOPT without bound relaxation) and do-mpc (IPOPT's default relaxation)
command 1.03e-2 and 1.2e-5 m/s^3 on the same observation (planned speeds
below 5e-5 m/s).
"""

OPEN_LOOP_MAX = 0.1
"""No step may differ by more than this [m/s^3] (1e-2 m/s^2 over one step)."""

DOMPC = "do-mpc"
DOMPC_EXACT = "do-mpc (exact S)"


@dataclass(frozen=True)
class BenchSettings:
    """What to run.

    Attributes
    ----------
    horizons : tuple of int
        Horizons N.
    duration : float
        Closed-loop run length [s].
    scenarios : tuple of str
        Scenario files (relative to ``problems/`` unless absolute).
    repeats : int
        Timed repeats of every closed-loop run.
    warmup_steps : int
        Steps dropped at the start of every repeat.
    batch_size : int
        Random approaches of the closed-form throughput.
    batch_repeats : int
        Repeats of the throughput measurement.
    collocation_problems : tuple of str
        Approach files for the collocation timing.
    collocation_repeats : int
        Timed solves per problem (after the first).
    seed : int
        Random seed of the batch.
    open_loop : bool
        Also run the open-loop check (one more untimed closed-loop run of every
        checked MPC, with its reference stepped on the same observations).
    path_duration : float or None
        Length of the runs of the solve-path report (:func:`solve_paths`); None:
        each scenario's own.
    """

    horizons: tuple[int, ...] = (10, 25, 50, 100)
    duration: float = 60.0
    scenarios: tuple[str, ...] = ("leader_brake.toml", "stop_and_go.toml")
    repeats: int = 3
    warmup_steps: int = 5
    batch_size: int = 1_000_000
    batch_repeats: int = 5
    collocation_problems: tuple[str, ...] = ("paper_approach.toml", "hard_approach.toml")
    collocation_repeats: int = 5
    seed: int = 0
    open_loop: bool = True
    path_duration: float | None = None

    @classmethod
    def short(cls) -> BenchSettings:
        """A few seconds of closed loop at N = 10 only (for CI)."""
        return cls(horizons=(10,), duration=2.0, repeats=1, warmup_steps=2, batch_size=10_000, batch_repeats=2,
                   collocation_repeats=1, path_duration=5.0)


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of the benchmark.

    Attributes
    ----------
    label : str
        Row name.
    build : callable
        ``build(config) -> Controller``.
    reference : str or None
        Label of the do-mpc run its behaviour is checked against.
    repeats : int or None
        Repeats for this controller (None: the settings').
    """

    label: str
    build: Callable[[ControllerConfig], Controller]
    reference: str | None = None
    repeats: int | None = None


def _with_options(cfg: ControllerConfig, solver: str, **options: Any) -> ControllerConfig:
    return replace(cfg, solver=solver, options={"shield": False, **options})


def controller_specs() -> list[ControllerSpec]:
    """The controllers compared, in table order (every installed qpsolvers backend included)."""
    import qpsolvers

    from mpc_acc.controllers.mpc_nlp.controller import NlpWeights
    from mpc_acc.tools.bench.dompc_ref import DoMpcController

    def mk(name: str, solver: str, **options: Any) -> Callable[[ControllerConfig], Controller]:
        return lambda cfg: make_controller(name, _with_options(cfg, solver, **options))

    specs = [
        ControllerSpec("minjerk", mk("minjerk", "none")),
        ControllerSpec("mpc-qp osqp", mk("mpc-qp", "osqp", t_arrival_max=0.0), DOMPC),
    ]
    for s in sorted(qpsolvers.available_solvers):
        solver = "osqp-qpsolvers" if s == "osqp" else s
        # One timed repeat: cold solves, 10-1000x slower than the direct path, which vary little.
        specs.append(ControllerSpec(f"mpc-qp qpsolvers:{s}", mk("mpc-qp", solver, t_arrival_max=0.0), DOMPC,
                                    repeats=1))
    nlp_w = NlpWeights(regulation_gain=10.0, slack=(1.0, 1.0), vset_slack=(1.0, 1.0))
    specs += [
        ControllerSpec("mpc-nlp", mk("mpc-nlp", "ipopt", engage_dv=1e3, weights=nlp_w), DOMPC_EXACT),
        ControllerSpec(DOMPC, lambda cfg: DoMpcController(_with_options(cfg, "ipopt"))),
        ControllerSpec(DOMPC_EXACT, lambda cfg: DoMpcController(
            _with_options(cfg, "ipopt", headway="exact", leader_accel_time=math.inf, grid="mpc-nlp")), repeats=1),
    ]
    return specs


def _scenario(name: str, duration: float, horizon: int) -> Scenario:
    path = Path(name) if Path(name).is_absolute() else PROBLEMS / name
    sc = load_scenario(path, [f"simulation.duration={duration:g}"])
    return replace(sc, config=replace(sc.config, horizon=horizon))


def _stats(times: list[float]) -> dict[str, float]:
    arr = np.asarray(times, dtype=float)
    if arr.size == 0:
        return {"median_s": math.nan, "p95_s": math.nan, "max_s": math.nan, "samples": 0}
    return {"median_s": float(np.median(arr)), "p95_s": float(np.percentile(arr, 95)), "max_s": float(arr.max()),
            "samples": int(arr.size)}


def _run(spec: ControllerSpec, sc: Scenario, repeats: int, warmup: int) -> dict[str, Any]:
    """Build once, run ``repeats`` times; pooled step times and the first run's metrics."""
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
    return {"build_s": build_s, **_stats(times), "metrics": metrics, "solver": solver}


def _agreement(run: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    diffs: dict[str, float] = {}
    for k in METRICS:
        a, b = run["metrics"].get(k), ref["metrics"].get(k)
        diffs[k] = abs(float(a) - float(b)) if a is not None and b is not None else math.inf
    worst = max(diffs.values())
    return {"max_abs_diff": worst, "diffs": diffs, "ok": bool(worst <= METRIC_TOL), "tolerance": METRIC_TOL}


class _Shadowed(Controller):
    """Drives the loop with ``primary`` and steps ``reference`` on every same observation."""

    def __init__(self, primary: Controller, reference: Controller) -> None:
        super().__init__(primary.config)
        self.name = getattr(primary, "name", "primary")
        self.primary = primary
        self.reference = reference
        self.t: list[float] = []
        self.jerk: list[float] = []
        self.ref_jerk: list[float] = []
        self.fallback: list[bool] = []

    def reset(self, obs: Observation) -> None:
        self.primary.reset(obs)
        self.reference.reset(obs)

    def step(self, obs: Observation) -> Command:
        cmd = self.primary.step(obs)
        ref = self.reference.step(obs)
        self.t.append(obs.t)
        self.jerk.append(math.nan if cmd.jerk is None else float(cmd.jerk))
        self.ref_jerk.append(math.nan if ref.jerk is None else float(ref.jerk))
        self.fallback.append(bool(cmd.fallback or ref.fallback))
        return cmd

    def __getattr__(self, name: str) -> Any:  # failures, fallbacks, ... of the primary
        if name == "primary":
            raise AttributeError(name)
        return getattr(self.primary, name)


def open_loop_agreement(spec: ControllerSpec, reference: ControllerSpec, sc: Scenario) -> dict[str, Any]:
    """The commanded jerks of ``spec`` and of ``reference`` on the same observations.

    ``spec``'s controller runs ``sc`` in closed loop; every step the same
    observation is also given to a ``reference`` controller (which keeps its own
    warm start and previous plan, built from those observations), and the two
    commands are compared. The difference is then that of the two solvers on one
    problem, not how the loop propagates it.

    Returns
    -------
    dict
        ``max_abs_diff``, ``p99_abs_diff``, ``median_abs_diff`` [m/s^3], ``t_max``
        (time of the largest), ``steps``, ``over_tol`` (steps above
        :data:`OPEN_LOOP_TOL`), ``first_over_t`` (or None), ``fallback_steps``
        (steps where either side used its fallback), ``ok`` (at most ``allowed_over``
        steps above ``tolerance`` and none above ``max_tolerance``), ``tolerance``,
        ``allowed_over`` and ``max_tolerance``.
    """
    from mpc_acc.closedloop.simulation import simulate

    sh = _Shadowed(spec.build(sc.config), reference.build(sc.config))
    simulate(sc, sh)
    d = np.abs(np.asarray(sh.jerk) - np.asarray(sh.ref_jerk))
    d = np.where(np.isfinite(d), d, math.inf)
    if d.size == 0:
        return {"max_abs_diff": math.inf, "p99_abs_diff": math.inf, "median_abs_diff": math.inf, "t_max": None,
                "steps": 0, "over_tol": 0, "first_over_t": None, "fallback_steps": 0, "ok": False,
                "tolerance": OPEN_LOOP_TOL, "allowed_over": 0, "max_tolerance": OPEN_LOOP_MAX}
    over = np.flatnonzero(d > OPEN_LOOP_TOL)
    worst = float(d.max())
    return {
        "max_abs_diff": worst,
        "p99_abs_diff": float(np.percentile(d, 99)),
        "median_abs_diff": float(np.median(d)),
        "t_max": float(sh.t[int(np.argmax(d))]),
        "steps": int(d.size),
        "over_tol": int(over.size),
        "first_over_t": float(sh.t[int(over[0])]) if over.size else None,
        "fallback_steps": int(np.count_nonzero(sh.fallback)),
        "ok": bool(over.size <= int(OPEN_LOOP_OVER_FRACTION * d.size) and worst <= OPEN_LOOP_MAX),
        "tolerance": OPEN_LOOP_TOL,
        "allowed_over": int(OPEN_LOOP_OVER_FRACTION * d.size),
        "max_tolerance": OPEN_LOOP_MAX,
    }


PATH_SCENARIOS = ("closed_loop_approach.toml", "leader_brake.toml", "stop_and_go.toml", "sine_leader.toml",
                  "cut_in.toml", "udds.toml", "us06.toml", "real_trip.toml")
"""The shipped closed-loop scenarios of the solve-path report."""

PATHS = ("solved (closed form)", "solved (parametric KKT)", "solved (banded KKT)", "solved (cached KKT)", "solved")
"""mpc-qp's solve paths, fastest first (``"solved"``: OSQP)."""


def solve_paths(scenarios: tuple[str, ...] = PATH_SCENARIOS, duration: float | None = None) -> list[dict[str, Any]]:
    """How often each mpc-qp solve path answers, per shipped scenario, as users run it.

    mpc-qp with its defaults (approaches engaged, N from the file, the safety
    shield on, as :func:`~mpc_acc.controllers.make_controller` builds it), the
    whole scenario unless ``duration`` is given. Every step's solver status is
    counted (``SimResult.solver["statuses"]``).

    Returns
    -------
    list of dict
        Per scenario: ``scenario``, ``steps``, ``counts`` (status -> steps),
        ``fast_path_share`` (closed-form steps / steps), ``median_step_s``,
        ``collisions``, ``fallbacks``.
    """
    from mpc_acc.closedloop.simulation import simulate

    out = []
    for name in scenarios:
        path = Path(name) if Path(name).is_absolute() else PROBLEMS / name
        sc = load_scenario(path, [f"simulation.duration={duration:g}"] if duration else [])
        res = simulate(sc, make_controller("mpc-qp", sc.config))
        counts = res.solver["statuses"]
        steps = int(res.solver["steps"])
        out.append({"scenario": sc.name, "steps": steps, "counts": counts,
                    "fast_path_share": counts.get(PATHS[0], 0) / steps if steps else 0.0,
                    "median_step_s": res.solver["median_step_s"], "collisions": int(res.collision),
                    "fallbacks": int(res.solver["fallbacks"])})
    return out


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
        ``approaches_per_s`` (median), ``batch_s`` (median wall time), ``n``.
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
        Approach files (relative to ``problems/`` unless absolute).
    repeats : int
        Timed solves per problem.

    Returns
    -------
    dict
        Per problem: ``first_s`` (build + solve), ``median_s``, ``repeats``.
    """
    from mpc_acc.approach.collocation import solve_collocation
    from mpc_acc.approach.problem import load_approach

    out: dict[str, dict[str, Any]] = {}
    for name in problems:
        path = Path(name) if Path(name).is_absolute() else PROBLEMS / name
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
    """CPU count and model, Python and platform."""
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


@dataclass
class _Report:
    settings: dict[str, Any]
    machine: dict[str, Any]
    closed_loop: list[dict[str, Any]] = field(default_factory=list)
    batch: dict[str, Any] = field(default_factory=dict)
    collocation: dict[str, Any] = field(default_factory=dict)
    paths: list[dict[str, Any]] = field(default_factory=list)
    mismatches: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def run_bench(settings: BenchSettings | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the whole benchmark.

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
        ``paths`` (:func:`solve_paths`), ``mismatches``, ``wall_s``.
    """
    s = settings or BenchSettings()
    t_start = time.perf_counter()
    rep = _Report(settings=asdict(s), machine=machine_info())
    specs = controller_specs()
    for scen in s.scenarios:
        for N in s.horizons:
            sc = _scenario(scen, s.duration, N)
            rows: dict[str, dict[str, Any]] = {}
            for spec in specs:
                row = {"scenario": sc.name, "N": N, "controller": spec.label,
                       **_run(spec, sc, s.repeats, s.warmup_steps)}
                rows[spec.label] = row
                if progress is not None:
                    progress(f"{sc.name} N={N} {spec.label}: median {row['median_s'] * 1e3:.3f} ms")
            ref_t = rows[DOMPC]["median_s"]
            by_label = {spec.label: spec for spec in specs}
            for spec in specs:
                row = rows[spec.label]
                row["ratio_vs_dompc"] = row["median_s"] / ref_t if ref_t > 0 else math.nan
                if spec.reference is not None:
                    ag = row["agreement"] = _agreement(row, rows[spec.reference])
                    ol = row["open_loop"] = (open_loop_agreement(spec, by_label[spec.reference], sc)
                                             if s.open_loop else None)
                    row["reference"] = spec.reference
                    if ol is not None and not ol["ok"]:
                        first = ol["first_over_t"]
                        rep.mismatches.append(
                            f"{sc.name} N={N} {spec.label} vs {spec.reference}: open loop, commanded jerk differs "
                            f"on the same observation by more than {OPEN_LOOP_TOL:g} m/s^3 on {ol['over_tol']} of "
                            f"{ol['steps']} steps (allowed {ol['allowed_over']}; first at t = "
                            f"{first if first is None else round(first, 1)} s), by up to {ol['max_abs_diff']:.3g} "
                            f"(t = {ol['t_max']:.1f} s; allowed {OPEN_LOOP_MAX:g})")
                    if not ag["ok"]:
                        why = ("open loop not checked" if ol is None else
                               "open loop agrees: the closed loop amplifies solver-level differences"
                               if ol["ok"] else "open loop differs too")
                        rep.mismatches.append(
                            f"{sc.name} N={N} {spec.label} vs {spec.reference}: closed loop, max metric difference "
                            f"{ag['max_abs_diff']:.3g} > {METRIC_TOL:g} ({ag['diffs']}); {why}")
                    if progress is not None:
                        olt = "not checked" if ol is None else f"{ol['max_abs_diff']:.2g}"
                        progress(f"{sc.name} N={N} {spec.label} vs {spec.reference}: open-loop max |d jerk| "
                                 f"{olt}, closed-loop max |d metric| {ag['max_abs_diff']:.2g}")
                rep.closed_loop.append(row)
    rep.paths = solve_paths(duration=s.path_duration)
    rep.batch = batch_throughput(s.batch_size, s.batch_repeats, s.seed)
    rep.collocation = collocation_times(s.collocation_problems, s.collocation_repeats)
    rep.wall_s = time.perf_counter() - t_start
    return asdict(rep)


def _ms(x: float) -> str:
    return "n/a" if not math.isfinite(x) else (f"{x * 1e3:.3f}" if x < 0.1 else f"{x * 1e3:.0f}")


def markdown_report(report: dict[str, Any]) -> str:
    """The markdown tables of a :func:`run_bench` report."""
    rows = report["closed_loop"]
    lines: list[str] = []
    m = report["machine"]
    lines.append(f"Machine: {m['nproc']} CPUs, {m['cpu']}, Python {m['python']}; "
                 f"load average at start {', '.join(f'{x:.2f}' for x in m['loadavg_at_start'])}.")
    lines.append("")
    horizons = sorted({r["N"] for r in rows})
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        lines.append(f"### {scen}: median step time [ms] (ratio to do-mpc at the same N)")
        lines.append("")
        lines.append("| controller | " + " | ".join(f"N = {n}" for n in horizons) + " |")
        lines.append("|---|" + "---:|" * len(horizons))
        for lab in labels:
            cells = []
            for n in horizons:
                r = next((x for x in rows if x["scenario"] == scen and x["N"] == n and x["controller"] == lab), None)
                cells.append("" if r is None else f"{_ms(r['median_s'])} ({r['ratio_vs_dompc']:.3g}x)")
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append(f"### {scen}: p95 / max step time [ms]")
        lines.append("")
        lines.append("| controller | " + " | ".join(f"N = {n}" for n in horizons) + " |")
        lines.append("|---|" + "---:|" * len(horizons))
        for lab in labels:
            cells = []
            for n in horizons:
                r = next((x for x in rows if x["scenario"] == scen and x["N"] == n and x["controller"] == lab), None)
                cells.append("" if r is None else f"{_ms(r['p95_s'])} / {_ms(r['max_s'])}")
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(f"### Behaviour agreement with the reference: open loop (|commanded jerk difference| on the "
                 f"same observations [m/s^3]: at most {OPEN_LOOP_OVER_FRACTION:.0%} of the steps above "
                 f"{OPEN_LOOP_TOL:g}, none above {OPEN_LOOP_MAX:g}) and closed loop (|metric difference|, "
                 f"tolerance {METRIC_TOL:g})")
    lines.append("")
    lines.append(f"| scenario | N | controller | reference | open-loop max | p99 | steps > {OPEN_LOOP_TOL:g} | ok | "
                 + " | ".join(METRICS) + " | ok |")
    lines.append("|---|---:|---|---|---:|---:|---:|---|" + "---:|" * len(METRICS) + "---|")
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
    lines.append("### Reference metrics (do-mpc)")
    lines.append("")
    lines.append("| scenario | N | run | " + " | ".join(METRICS) + " | failures |")
    lines.append("|---|---:|---|" + "---:|" * len(METRICS) + "---:|")
    for r in rows:
        if r["controller"] in (DOMPC, DOMPC_EXACT):
            met = " | ".join(f"{r['metrics'][k]:.4f}" for k in METRICS)
            lines.append(f"| {r['scenario']} | {r['N']} | {r['controller']} | {met} | {r['solver']['failures']} |")
    lines.append("")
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
        lines.append("### mpc-qp solve paths on the shipped scenarios (defaults, shield on)")
        lines.append("")
        lines.append("| scenario | steps | closed form | parametric KKT | banded KKT | cached KKT | OSQP | other "
                     "| median step [ms] |")
        lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in report["paths"]:
            counts: dict[str, int] = dict(r["counts"])
            by_path = [counts.pop(k, 0) for k in PATHS]
            other = sum(counts.values())
            pct = [f"{cnt} ({100.0 * cnt / max(r['steps'], 1):.0f}%)" for cnt in by_path]
            lines.append(f"| {r['scenario']} | {r['steps']} | {' | '.join(pct)} | {other} | "
                         f"{_ms(r['median_step_s'])} |")
        lines.append("")
    if report["mismatches"]:
        lines.append("**Behaviour mismatches:**")
        lines.append("")
        lines += [f"* {x}" for x in report["mismatches"]]
    else:
        lines.append("All compared controllers agree with their do-mpc reference within the tolerances.")
    lines.append("")
    return "\n".join(lines)


def _plot(report: dict[str, Any], path: Path) -> None:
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


def write_outputs(report: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    """Write ``bench.md``, ``bench.json`` and ``bench.png`` into ``out_dir``.

    Returns
    -------
    dict
        ``{"markdown": path, "json": path, "plot": path}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": out / "bench.md", "json": out / "bench.json", "plot": out / "bench.png"}
    paths["markdown"].write_text(markdown_report(report))

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    paths["json"].write_text(json.dumps(clean(report), indent=2))
    _plot(report, paths["plot"])
    return paths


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
