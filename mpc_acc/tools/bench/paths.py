"""The solve-path report: which of mpc-qp's solve paths answers, step by step, on the shipped scenarios."""

from __future__ import annotations

from typing import Any

from mpc_acc.tools.bench.cases import problem_path

__all__ = ["PATHS", "PATH_SCENARIOS", "solve_paths"]

PATH_SCENARIOS = ("closed_loop_approach.toml", "leader_brake.toml", "stop_and_go.toml", "sine_leader.toml",
                  "cut_in.toml", "udds.toml", "us06.toml", "real_trip.toml")
"""The shipped closed-loop scenarios of the solve-path report."""

PATHS = ("solved (closed form)", "solved (parametric KKT)", "solved (banded KKT)", "solved (banded KKT, soft rows)",
         "solved (cached KKT)", "solved (interior point)", "solved")
"""mpc-qp's solve paths, fastest first: the values of
:class:`~mpc_acc.controllers.mpc_qp.SolveStatus` (``"solved"``: OSQP), spelt out so that
building the CLI's parser does not import mpc-qp (a test checks they are the enum's)."""


def solve_paths(scenarios: tuple[str, ...] = PATH_SCENARIOS, duration: float | None = None) -> list[dict[str, Any]]:
    """How often each mpc-qp solve path answers, per shipped scenario, as users run it.

    mpc-qp with its defaults (approaches engaged, N from the file, the safety
    shield on, as :func:`~mpc_acc.controllers.make_controller` builds it), the
    whole scenario unless ``duration`` is given. Every step's solver status is
    counted (``SimResult.solver["statuses"]``).

    Parameters
    ----------
    scenarios : tuple of str
        Scenario files (shipped names unless absolute paths).
    duration : float, optional
        Run length [s]; None (or 0): each scenario's own.

    Returns
    -------
    list of dict
        Per scenario: ``scenario``, ``steps``, ``counts`` (status -> steps),
        ``fast_path_share`` (closed-form steps / steps), ``median_step_s``,
        ``collisions``, ``fallbacks``.
    """
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.controllers import make_controller

    out = []
    for name in scenarios:
        sc = load_scenario(problem_path(name), [f"simulation.duration={duration:g}"] if duration else [])
        res = simulate(sc, make_controller("mpc-qp", sc.config))
        counts = res.solver["statuses"]
        steps = int(res.solver["steps"])
        out.append({"scenario": sc.name, "steps": steps, "counts": counts,
                    "fast_path_share": counts.get(PATHS[0], 0) / steps if steps else 0.0,
                    "median_step_s": res.solver["median_step_s"], "collisions": int(res.collision),
                    "fallbacks": int(res.solver["fallbacks"])})
    return out
