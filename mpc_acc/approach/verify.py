"""Verification: the collocation OCP against the closed-form quintic.

For every case where no limit binds, the collocation solution (polynomial
control, default settings) must equal the closed form; the largest differences
in position, speed, acceleration and jerk are reported at the collocation
nodes and on a dense grid between them. Where a limit binds, the OCP must
honour every limit on the dense grid and cost at least as much as the
unconstrained quintic. A convergence study shows how piecewise-constant
control approaches the quintic as the number of intervals grows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.approach.closed_form import solve_closed_form
from mpc_acc.approach.collocation import CollocationSettings, solve_collocation
from mpc_acc.approach.problem import Approach, load_approach
from mpc_acc.approach.trajectory import Trajectory, limit_violations
from mpc_acc.catalog import approach_names, resolve, shipped_path
from mpc_acc.errors import InputError
from mpc_acc.limits import PROFILES

__all__ = [
    "TOLERANCE",
    "convergence_study",
    "default_problem_files",
    "verify",
    "verify_case",
]

TOLERANCE = {"x": 1e-6, "v": 1e-6, "a": 1e-6, "jerk": 1e-5}
"""Largest allowed |collocation - closed form| where no limit binds (SI units).

The transcription is exact (see :mod:`mpc_acc.approach.collocation`); what remains is
IPOPT's tolerance (1e-12), a few nm in position on the shipped cases.
"""

DENSE_POINTS = 2001


def _errors(a: Trajectory, b: Trajectory) -> dict[str, float]:
    return {
        "x": float(np.max(np.abs(a.x - b.x))),
        "v": float(np.max(np.abs(a.v - b.v))),
        "a": float(np.max(np.abs(a.a - b.a))),
        "jerk": float(np.max(np.abs(a.jerk - b.jerk))),
    }


def verify_case(approach: Approach, settings: CollocationSettings | None = None) -> dict[str, Any]:
    """Solve one approach both ways and compare.

    Returns
    -------
    dict
        ``name``, ``limits_bind`` (the closed form breaks a limit),
        ``max_abs_err`` (dense grid and nodes together), ``max_abs_err_nodes``,
        ``max_abs_err_dense``, ``cost_closed_form``, ``cost_collocation``,
        ``active`` constraints, ``violations`` of the OCP on the dense grid,
        ``status`` and ``passed``.
    """
    s = settings or CollocationSettings()
    cf = solve_closed_form(approach, samples=DENSE_POINTS)
    binds = not limit_violations(cf.trajectory, approach.limits)["ok"]
    res = solve_collocation(approach, s)
    t_dense = np.linspace(0.0, res.tf, DENSE_POINTS)
    dense = res.dense(t_dense)
    err_nodes = _errors(res.trajectory, solve_closed_form(approach, t=res.t).trajectory)
    err_dense = _errors(dense, solve_closed_form(approach, t=t_dense).trajectory)
    err = {k: max(err_nodes[k], err_dense[k]) for k in err_nodes}
    viol = limit_violations(dense, approach.limits)
    viol_nodes = limit_violations(res.trajectory, approach.limits)
    out: dict[str, Any] = {
        "name": approach.name,
        "limits": approach.limits.name,
        "tf": res.tf,
        "limits_bind": binds,
        "status": res.status,
        "max_abs_err": err,
        "max_abs_err_nodes": err_nodes,
        "max_abs_err_dense": err_dense,
        "cost_closed_form": cf.cost,
        "cost_collocation": res.cost,
        "active": res.active_constraints,
        "violations": {k: v for k, v in viol.items() if k != "ok"},
        "solve_time_s": res.solve_time_s,
    }
    if binds:
        # The OCP must respect the limits everywhere and cannot beat the unconstrained optimum.
        passed = (
            res.success
            and viol["ok"]
            and viol_nodes["ok"]
            and res.cost >= cf.cost * (1.0 - 1e-9)
            and bool(res.active_constraints)
        )
        out["check"] = "limits honoured on nodes and dense grid, cost >= unconstrained"
    else:
        passed = res.success and all(err[k] <= TOLERANCE[k] for k in TOLERANCE)
        out["check"] = "equals the closed form within " + ", ".join(f"{k} {v:g}" for k, v in TOLERANCE.items())
    out["passed"] = bool(passed)
    return out


def convergence_study(
    approach: Approach, intervals: Sequence[int] = (5, 10, 20, 40, 80, 160)
) -> dict[str, Any]:
    """Error of piecewise-constant jerk against the closed form as N grows.

    The limits are switched off so that the quintic is the exact answer. The
    observed order between N and 2N is ``log2(e_N / e_2N)``.
    """
    free = replace(approach, limits=PROFILES["none"])
    rows: list[dict[str, Any]] = []
    for n in intervals:
        res = solve_collocation(free, CollocationSettings(intervals=n, degree=1, control="constant"))
        t_dense = np.linspace(0.0, res.tf, DENSE_POINTS)
        e = _errors(res.dense(t_dense), solve_closed_form(free, t=t_dense).trajectory)
        rows.append({"intervals": n, "max_abs_err": e, "cost": res.cost, "status": res.status})
    for i in range(1, len(rows)):
        prev, cur = rows[i - 1], rows[i]
        ratio = prev["intervals"] / cur["intervals"]
        cur["order"] = {
            k: (
                math.log(cur["max_abs_err"][k] / prev["max_abs_err"][k]) / math.log(ratio)
                if cur["max_abs_err"][k] > 0 and prev["max_abs_err"][k] > 0
                else None
            )
            for k in ("x", "v", "a", "jerk")
        }
    return {
        "case": approach.name,
        "control": "constant",
        "rows": rows,
        "cost_closed_form": solve_closed_form(free).cost,
    }


def default_problem_files() -> list[Path]:
    """The shipped approach problems (scenario files are left out)."""
    files = [shipped_path(name) for name in approach_names()]
    if not files:
        raise InputError("no FILE given and no shipped approach problems found (a broken install?)")
    return files


def verify(files: Sequence[str | Path] = (), overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Verify every approach file (default: the shipped ones); see :func:`verify_case`."""
    paths = [resolve(f) for f in files] or default_problem_files()
    cases = [verify_case(load_approach(p, list(overrides))) for p in paths]
    unbound = [p for p, c in zip(paths, cases, strict=True) if not c["limits_bind"]]
    conv = convergence_study(load_approach(unbound[0], list(overrides))) if unbound else None
    return {"cases": cases, "convergence": conv, "passed": all(c["passed"] for c in cases)}
