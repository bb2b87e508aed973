"""The tail runs: step-time tails of mpc-qp as users run it, on the runs where its worst steps were seen.

Issue 12 measured the worst steps of mpc-qp (shielded defaults, N = 50) on three
kinds of run, which the closed-loop tables (short runs of ``leader_brake`` and
``stop_and_go``) do not reach:

* ``us06`` at ``simulation.dt = 0.05`` (12,000 steps of an aggressive cycle);
* ``leader_brake`` with ``leader.decel = 5``: a leader braking at 5 m/s^2 to a
  stop, harder than the follower's own 3 m/s^2 (outside the envelope);
* ``random_trace``: the leader on a smooth random speed trace
  (:func:`random_trace`: a sum of sinusoids from a fixed seed), at
  ``dt = 0.05``.

Each is run once, whole, with the controller of the file (mpc-qp) and the
shield on; the step times are summarised as
:func:`~mpc_acc.tools.bench.timing.step_time_stats` does, against the default
step budget (:data:`~mpc_acc.closedloop.metrics.STEP_BUDGET_FRACTION` of ``dt``).
Only the full benchmark runs them (they take tens of seconds; ``--short`` is for CI).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from mpc_acc.tools.bench.cases import problem_path

if TYPE_CHECKING:
    from mpc_acc.closedloop.scenario import Scenario

__all__ = ["RANDOM_TRACE_SEED", "TAIL_CASES", "random_trace", "tail_runs", "tail_scenario"]

TAIL_CASES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("us06 dt=0.05", "us06.toml", ("simulation.dt=0.05",)),
    ("leader_brake decel=5", "leader_brake.toml", ("leader.decel=5",)),
    ("random_trace dt=0.05", "udds.toml", ("simulation.dt=0.05", "simulation.duration=300")),
)
"""The tail runs: label, the shipped scenario file and its overrides. ``random_trace`` takes
only the settings (driver, limits, controller) of ``udds`` and replaces its leader by :func:`random_trace`."""

RANDOM_TRACE_SEED = 12
"""Seed of :func:`random_trace` in the tail runs."""


def random_trace(duration: float, dt: float, seed: int = RANDOM_TRACE_SEED) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random leader speed trace: ``(t, v)`` [s, m/s], sampled at ``dt`` from 0 to ``duration``.

    ``v(t) = 18 + sum_i A_i sin(2 pi t / T_i + phi_i)`` over six sinusoids with
    periods ``T_i`` uniform in 15..200 s, amplitudes ``A_i`` uniform in 1..5 m/s
    and phases uniform, clipped to 0..35 m/s. With :data:`RANDOM_TRACE_SEED`
    over 300 s: 3.5..32.9 m/s and ``|a| <= 1.73`` m/s^2, inside the envelope
    but never constant, so the controller keeps re-planning.

    Parameters
    ----------
    duration, dt : float
        Length and sample interval [s].
    seed : int
        Random seed (the same seed gives the same trace).
    """
    rng = np.random.default_rng(seed)
    periods = rng.uniform(15.0, 200.0, 6)
    amps = rng.uniform(1.0, 5.0, 6)
    phases = rng.uniform(0.0, 2.0 * np.pi, 6)
    t = np.arange(round(duration / dt) + 1) * dt
    v = 18.0 + np.sum(amps[:, None] * np.sin(2.0 * np.pi * t[None, :] / periods[:, None] + phases[:, None]), axis=0)
    return t, np.clip(v, 0.0, 35.0)


def tail_scenario(label: str) -> Scenario:
    """The scenario of the tail run ``label`` (one of :data:`TAIL_CASES`)."""
    from mpc_acc.closedloop.leaders.traces import Trace, TraceLeader
    from mpc_acc.closedloop.scenario import load_scenario

    _, name, overrides = next(c for c in TAIL_CASES if c[0] == label)
    sc = load_scenario(problem_path(name), list(overrides))
    if not label.startswith("random_trace"):
        return replace(sc, name=label)
    t, v = random_trace(sc.duration, sc.dt)
    leader = TraceLeader(Trace(name="random_trace", t=t, v=v, dt=sc.dt, source_path=f"seed {RANDOM_TRACE_SEED}"))
    v0 = float(v[0])  # steady following at the leader's speed and the proper headway
    return replace(sc, name=label, leader=leader, v0=v0, a0=0.0, gap0=sc.config.headway(v0, v0), notes=())


def tail_runs(labels: tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """Run the tail cases once each with mpc-qp's defaults (shield on) and summarise their step times.

    Parameters
    ----------
    labels : tuple of str, optional
        The cases to run (default: all of :data:`TAIL_CASES`).

    Returns
    -------
    list of dict
        Per case: ``scenario`` (the label), ``N``, ``dt`` [s], the
        :func:`~mpc_acc.tools.bench.timing.step_time_stats` of all its steps
        (no warm-up dropped: the first steps count on a car too) against the
        default budget, ``collision``, ``min_gap`` [m], ``deadline_misses`` (steps whose
        solve did not end within the controller's budget) and ``statuses``.
    """
    from mpc_acc.closedloop.metrics import STEP_BUDGET_FRACTION
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller
    from mpc_acc.tools.bench.timing import step_time_stats

    out = []
    for label in labels or tuple(c[0] for c in TAIL_CASES):
        sc = tail_scenario(label)
        res = simulate(sc, make_controller("mpc-qp", sc.config))
        out.append({"scenario": label, "N": sc.config.horizon, "dt": sc.dt,
                    **step_time_stats(res.step_time.tolist(), STEP_BUDGET_FRACTION * sc.dt),
                    "collision": bool(res.collision), "min_gap": res.metrics["min_gap"],
                    "deadline_misses": int(res.solver.get("deadline_misses", 0)),
                    "statuses": res.solver["statuses"]})
    return out
