"""What the benchmark runs: its settings, the controllers compared and the scenarios.

The scenario and problem files are the shipped ones, found through
:mod:`mpc_acc.catalog` (so the benchmark runs from an installed wheel in any
directory); an absolute path names any other file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mpc_acc.catalog import shipped_path

if TYPE_CHECKING:  # the closed loop and the controllers are imported when a case is built, not with the CLI
    from mpc_acc.closedloop.scenario import Scenario
    from mpc_acc.controllers import Controller, ControllerConfig

__all__ = ["DOMPC", "DOMPC_EXACT", "BenchSettings", "ControllerSpec", "bench_scenario", "controller_specs",
           "problem_path"]

DOMPC = "do-mpc"
"""Label of the do-mpc reference on mpc-qp's tangent headway (the same QP as mpc-qp's)."""

DOMPC_EXACT = "do-mpc (exact S)"
"""Label of the do-mpc reference on the exact Eq. 12 headway (the same NLP as mpc-nlp's)."""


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
        Scenario files (shipped names unless absolute paths).
    repeats : int
        Timed repeats of every closed-loop run.
    warmup_steps : int
        Steps dropped at the start of every repeat.
    batch_size : int
        Random approaches of the closed-form throughput.
    batch_repeats : int
        Repeats of the throughput measurement.
    collocation_problems : tuple of str
        Approach files for the collocation timing (shipped names unless absolute paths).
    collocation_repeats : int
        Timed solves per problem (after the first).
    seed : int
        Random seed of the batch.
    open_loop : bool
        Also run the open-loop check (one more untimed closed-loop run of every
        checked MPC, with its reference stepped on the same observations).
    path_duration : float or None
        Length of the runs of the solve-path report
        (:func:`~mpc_acc.tools.bench.paths.solve_paths`) [s]; None: each scenario's own.
    tails : bool
        Also run the tail cases (:func:`~mpc_acc.tools.bench.tails.tail_runs`: us06
        at dt = 0.05, a leader braking at 5 m/s^2, a random trace; tens of seconds).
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
    tails: bool = True

    @classmethod
    def short(cls) -> BenchSettings:
        """A few seconds of closed loop at N = 10 only, no tail runs (for CI)."""
        return cls(horizons=(10,), duration=2.0, repeats=1, warmup_steps=2, batch_size=10_000, batch_repeats=2,
                   collocation_repeats=1, path_duration=5.0, tails=False)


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


def problem_path(name: str) -> Path:
    """The shipped problem file ``name`` (``.toml`` optional), or ``name`` itself if it is an absolute path."""
    return Path(name) if Path(name).is_absolute() else shipped_path(name)


def bench_scenario(name: str, duration: float, horizon: int) -> Scenario:
    """The scenario ``name`` (see :func:`problem_path`) run for ``duration`` s at horizon N = ``horizon``."""
    from mpc_acc.closedloop.scenario import load_scenario

    sc = load_scenario(problem_path(name), [f"simulation.duration={duration:g}"])
    return replace(sc, config=replace(sc.config, horizon=horizon))


def _with_options(cfg: ControllerConfig, solver: str, **options: Any) -> ControllerConfig:
    # The safety shield is off for every controller: it is not part of the optimisation being timed.
    return replace(cfg, solver=solver, options={"shield": False, **options})


def controller_specs() -> list[ControllerSpec]:
    """The controllers compared, in table order (every installed qpsolvers backend included).

    mpc-qp runs with ``t_arrival_max = 0`` and mpc-nlp with ``engage_dv = 1e3``
    (and its weights set to mpc-qp's), so that neither engages a time-scaled
    approach: both then solve the regulation problem that the do-mpc reference
    (:class:`~mpc_acc.tools.bench.dompc_ref.DoMpcController`) transcribes.

    Raises
    ------
    ParameterError
        If do-mpc (the reference) is not installed.
    """
    import qpsolvers

    from mpc_acc.controllers import make_controller
    from mpc_acc.tools.bench.dompc_ref import DoMpcController, import_do_mpc

    import_do_mpc()  # without do-mpc there is no reference: say so before any run, not after minutes of them

    def mk(name: str, solver: str, **options: Any) -> Callable[[ControllerConfig], Controller]:
        return lambda cfg: make_controller(name, _with_options(cfg, solver, **options))

    specs = [
        ControllerSpec("minjerk", mk("minjerk", "none")),
        ControllerSpec("mpc-qp ipm", mk("mpc-qp", "ipm", t_arrival_max=0.0), DOMPC),
        ControllerSpec("mpc-qp osqp", mk("mpc-qp", "osqp", t_arrival_max=0.0), DOMPC),
    ]
    for s in sorted(qpsolvers.available_solvers):
        solver = "osqp-qpsolvers" if s == "osqp" else s
        # One timed repeat: cold solves, 10-1000x slower than the direct path, which vary little.
        specs.append(ControllerSpec(f"mpc-qp qpsolvers:{s}", mk("mpc-qp", solver, t_arrival_max=0.0), DOMPC,
                                    repeats=1))
    # mpc-nlp with mpc-qp's regulation gain, acceleration weight (6 since issue 14) and unit slack
    # penalties, as the exact reference has them
    from mpc_acc.tools.bench.dompc_ref import mpc_qp_defaults

    nlp_w = {"terminal_gain_reg": 10.0, "w_a": mpc_qp_defaults()["w_a"], "slack_lin": 1.0, "slack_quad": 1.0,
             "vset_slack_lin": 1.0, "vset_slack_quad": 1.0}
    specs += [
        ControllerSpec("mpc-nlp", mk("mpc-nlp", "ipopt", engage_dv=1e3, **nlp_w), DOMPC_EXACT),
        ControllerSpec(DOMPC, lambda cfg: DoMpcController(_with_options(cfg, "ipopt"))),
        ControllerSpec(DOMPC_EXACT, lambda cfg: DoMpcController(
            _with_options(cfg, "ipopt", headway="exact", leader_accel_time=math.inf, grid="mpc-nlp")), repeats=1),
    ]
    return specs
