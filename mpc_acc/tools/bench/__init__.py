"""Benchmark: per-step cost of the controllers against a do-mpc reference, and batch throughput.

::

    from mpc_acc.tools.bench import BenchSettings, run_bench, write_outputs
    report = run_bench(BenchSettings())          # or BenchSettings.short()
    paths = write_outputs(report, "bench-out")   # bench.md, bench.json, bench.png

Modules, one concept each:

========================= ===========================================================
:mod:`.cases`             settings, the controllers compared, the shipped scenarios
:mod:`.timing`            the timing harness: median, p95, p99, p99.9 and max step
                          time and the share over the step budget; batch
                          throughput of the closed form; collocation solve times
:mod:`.tails`             the tail runs: mpc-qp's worst steps on us06 at dt = 0.05,
                          a leader braking at 5 m/s^2, a random trace
:mod:`.agreement`         the behaviour check against do-mpc (open and closed loop)
:mod:`.paths`             which mpc-qp solve path answers on the shipped scenarios
:mod:`.report`            markdown tables, plot, ``bench.md/json/png``
:mod:`.runner`            :func:`run_bench`, and the command line (``mpc-acc bench``)
:mod:`.dompc_ref`         the do-mpc reference controller (benchmark only: not in the
                          controller registry)
========================= ===========================================================

What is measured
----------------
* **Closed loop.** Each scenario (the shipped ``leader_brake`` and
  ``stop_and_go``, run for ``duration`` s at their 10 Hz) is simulated with
  every controller at every horizon N. The time of a step is the simulation's
  ``step_time`` (wall time of ``controller.step``); the first ``warmup_steps``
  steps of every repeat are dropped and the rest of all repeats pooled into
  median, p95, p99, p99.9 and max, and the share of steps over the step
  budget (20 % of ``dt``, :func:`~mpc_acc.closedloop.simulation.simulate`'s default).
* **Tails** (full benchmark only, not ``--short``). mpc-qp as users run it
  (defaults, shield on, N = 50), once and whole, on the runs where issue 12
  saw its worst steps: ``us06`` at ``dt = 0.05``, ``leader_brake`` with
  ``leader.decel = 5`` (outside the envelope) and a smooth random trace
  (:func:`~mpc_acc.tools.bench.tails.random_trace`, a seeded sum of sinusoids,
  at ``dt = 0.05``); see :mod:`mpc_acc.tools.bench.tails`.
* **Like with like.** mpc-qp runs with ``t_arrival_max = 0`` and mpc-nlp
  with ``engage_dv = 1e3`` (and its weights set to mpc-qp's), so that neither
  ever engages a time-scaled approach: both then solve the regulation problem
  that :class:`~mpc_acc.tools.bench.dompc_ref.DoMpcController` transcribes.
  The safety shield is off for every controller (it is not part of the
  optimisation being timed).
* **Behaviour check.** Before times are compared, each MPC is checked against
  its do-mpc reference at the same N, in open loop (same observations) and in
  closed loop (metrics); see :mod:`mpc_acc.tools.bench.agreement`.
* **Closed form.** Approaches per second of
  :func:`~mpc_acc.approach.closed_form.approach_coefficients` plus
  :func:`~mpc_acc.approach.closed_form.evaluate` (at one time per approach) on
  a batch of random approaches, median of repeats.
* **Collocation.** Solve time of
  :func:`~mpc_acc.approach.collocation.solve_collocation` on the shipped
  ``paper_approach`` and ``hard_approach``, median of repeats after a first
  (building) solve.

The names below are importable from this package; each is loaded from its
module on first use, so that importing the package (which the CLI does to
build its parser) does not import the closed loop, the solvers or do-mpc.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mpc_acc.tools.bench.agreement import (
        METRIC_TOL,
        METRICS,
        OPEN_LOOP_MAX,
        OPEN_LOOP_OVER_FRACTION,
        OPEN_LOOP_TOL,
        metric_agreement,
        open_loop_agreement,
    )
    from mpc_acc.tools.bench.cases import BenchSettings, ControllerSpec, controller_specs
    from mpc_acc.tools.bench.paths import PATH_SCENARIOS, PATHS, solve_paths
    from mpc_acc.tools.bench.report import markdown_report, write_outputs
    from mpc_acc.tools.bench.runner import add_arguments, main, run_bench, run_from_args
    from mpc_acc.tools.bench.tails import TAIL_CASES, tail_runs
    from mpc_acc.tools.bench.timing import batch_throughput, collocation_times, machine_info

__all__ = [
    "METRICS",
    "METRIC_TOL",
    "OPEN_LOOP_MAX",
    "OPEN_LOOP_OVER_FRACTION",
    "OPEN_LOOP_TOL",
    "PATHS",
    "PATH_SCENARIOS",
    "TAIL_CASES",
    "BenchSettings",
    "ControllerSpec",
    "add_arguments",
    "batch_throughput",
    "collocation_times",
    "controller_specs",
    "machine_info",
    "main",
    "markdown_report",
    "metric_agreement",
    "open_loop_agreement",
    "run_bench",
    "run_from_args",
    "solve_paths",
    "tail_runs",
    "write_outputs",
]

# Name -> the module of this package that defines it.
_WHERE = {
    "METRICS": "agreement", "METRIC_TOL": "agreement", "OPEN_LOOP_MAX": "agreement",
    "OPEN_LOOP_OVER_FRACTION": "agreement", "OPEN_LOOP_TOL": "agreement", "metric_agreement": "agreement",
    "open_loop_agreement": "agreement",
    "BenchSettings": "cases", "ControllerSpec": "cases", "controller_specs": "cases",
    "PATHS": "paths", "PATH_SCENARIOS": "paths", "solve_paths": "paths",
    "markdown_report": "report", "write_outputs": "report",
    "add_arguments": "runner", "main": "runner", "run_bench": "runner", "run_from_args": "runner",
    "TAIL_CASES": "tails", "tail_runs": "tails",
    "batch_throughput": "timing", "collocation_times": "timing", "machine_info": "timing",
}



def __getattr__(name: str) -> Any:
    """Load ``name`` from its module on first use (PEP 562)."""
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
