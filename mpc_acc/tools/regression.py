"""The regression harness's runs and comparison (kept importable from either layout)."""

from __future__ import annotations

import platform
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpc_acc.catalog import scenario_names, shipped_path
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import controller_names, make_controller, without_time_budget

ARRAYS = ("t", "x", "v", "a", "gap", "x_l", "v_l", "a_l", "jerk_cmd", "accel_cmd")
"""The :class:`SimResult` arrays compared (``step_time`` is wall time and is not)."""

COUNTS = ("failures", "fallbacks", "clipped", "shield_overrides", "emergencies", "bad_observations",
          "track_held_steps", "leader_held_steps", "leader_lost_steps", "statuses", "modes")
"""The solver statistics compared (every count; not the timings)."""

def runs() -> list[tuple[str, str, str, tuple[str, ...]]]:
    """``(key, scenario, controller, overrides)`` of every run of the harness."""
    out: list[tuple[str, str, str, tuple[str, ...]]] = []
    for scn in scenario_names():
        for ctrl in controller_names():
            out.append((f"{scn}/{ctrl}", scn, ctrl, ()))
        # the cached-KKT path answers at a coarse step
        out.append((f"{scn}/mpc-qp/dt0.2", scn, "mpc-qp", ("simulation.dt=0.2",)))
    # a qpsolvers backend, and OSQP as the last resort (the default is the interior point)
    out.append(("leader_brake/mpc-qp/clarabel", "leader_brake", "mpc-qp", ("controller.solver=clarabel",)))
    out.append(("leader_brake/mpc-qp/osqp", "leader_brake", "mpc-qp", ("controller.solver=osqp",)))
    # outside the envelope: the soft rows and the interior point answer
    out.append(("leader_brake/mpc-qp/decel5", "leader_brake", "mpc-qp", ("leader.decel=5",)))
    return out


def _numba_version() -> str:
    """Numba's version (it compiles mpc-qp's interior point), or "none"."""
    try:
        import numba
    except ImportError:  # pragma: no cover - a machine without numba
        return "none"
    return str(getattr(numba, "__version__", "?"))


def _cpu() -> str:
    """The processor and the SIMD extensions numpy dispatches to: BLAS and numpy pick their kernels by them.

    The same code and library versions round differently on another processor (measured:
    16 mpc-qp runs by up to 1.4e-13 on an AMD EPYC against a baseline recorded on another
    machine), so bit-identity is only asked of runs on the same one.
    """
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:  # pragma: no cover - not Linux
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # pragma: no cover - another numpy layout
        features = {}
    return f"{model} [{' '.join(sorted(k for k, v in features.items() if v))}]"


def run_all(duration: float | None = None,
            progress: Callable[[str], None] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Run the harness: arrays keyed ``run|array`` and the metadata (counts, versions)."""
    import casadi
    import osqp
    import scipy

    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"runs": {}, "versions": {
        "python": platform.python_version(), "numpy": np.__version__, "scipy": getattr(scipy, "__version__", "?"),
        "osqp": getattr(osqp, "__version__", "?"), "casadi": getattr(casadi, "__version__", "?"),
        "numba": _numba_version(), "cpu": _cpu()}}
    for key, scn, ctrl, overrides in runs():
        extra = list(overrides)
        if duration is not None:
            extra.append(f"simulation.duration={duration}")
        sc = load_scenario(shipped_path(scn), extra)
        # No time budget: a deadline miss depends on the machine's load, and the harness
        # compares behaviour bit for bit.
        res = simulate(sc, make_controller(ctrl, without_time_budget(ctrl, sc.config_for(ctrl))))
        for name in ARRAYS:
            arrays[f"{key}|{name}"] = np.asarray(getattr(res, name), dtype=np.float64)
        meta["runs"][key] = {"collision": res.collision, **{c: res.solver.get(c) for c in COUNTS}}
        if progress is not None:
            progress(key)
    return arrays, meta


@dataclass
class Report:
    """Outcome of :func:`compare_runs`."""

    total: int = 0
    identical: int = 0
    status_equal: int = 0
    lines: list[str] = field(default_factory=list)
    max_diff: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Every run bit-identical with equal counts."""
        return self.identical == self.total and self.status_equal == self.total


def compare_runs(old: dict[str, np.ndarray], old_meta: dict[str, Any],
                 new: dict[str, np.ndarray], new_meta: dict[str, Any]) -> Report:
    """Compare two harness outputs run by run."""
    rep = Report()
    for key in sorted(set(old_meta["runs"]) | set(new_meta["runs"])):
        rep.total += 1
        if key not in old_meta["runs"] or key not in new_meta["runs"]:
            rep.lines.append(f"{key}: only in {'new' if key in new_meta['runs'] else 'old'}")
            continue
        worst, same = 0.0, True
        for name in ARRAYS:
            a, b = old[f"{key}|{name}"], new[f"{key}|{name}"]
            if a.shape != b.shape:
                same, worst = False, np.inf
                continue
            if not np.array_equal(a, b, equal_nan=True):
                same = False
                with np.errstate(invalid="ignore"):
                    worst = max(worst, float(np.nanmax(np.abs(a - b))))
        rep.max_diff[key] = worst
        counts_same = old_meta["runs"][key] == new_meta["runs"][key]
        rep.identical += same
        rep.status_equal += counts_same
        if not same or not counts_same:
            rep.lines.append(f"{key}: {'identical' if same else f'max |diff| {worst:.3g}'}; counts "
                             + ("equal" if counts_same else f"{old_meta['runs'][key]} -> {new_meta['runs'][key]}"))
    return rep
