"""The closed-loop layer's shape: no import cycles, data flows one way, no solver loaded on import,
and a result that is built once and serialises to JSON."""

from __future__ import annotations

import ast
import dataclasses
import json
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter
from importlib.resources import files

import numpy as np
import pytest

import mpc_acc.closedloop as closedloop
from mpc_acc.closedloop.metrics import compute_metrics, solver_stats
from mpc_acc.closedloop.result import proper_headway
from mpc_acc.closedloop.scenario import load_scenario

PKG = "mpc_acc.closedloop"


def _imports_inside_closedloop() -> dict[str, set[str]]:
    """Module -> the modules of the closed-loop layer it imports (at run time or for typing)."""
    root = files(PKG)
    graph: dict[str, set[str]] = {}
    paths = [p for p in root.iterdir() if p.name.endswith(".py")]
    paths += [p for p in root.joinpath("leaders").iterdir() if p.name.endswith(".py")]
    for path in paths:
        sub = "leaders." if path.parent.name == "leaders" else ""
        name = f"{PKG}.{sub}{path.name[:-3]}".removesuffix(".__init__")
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(PKG):
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith(PKG))
        graph[name] = deps - {name}
    return graph


def test_no_import_cycle_in_the_closed_loop():
    graph = _imports_inside_closedloop()
    assert f"{PKG}.sensor" in graph and f"{PKG}.leaders.traces" in graph
    # the package's own __init__ only names its modules for lazy import; leave it out
    graph = {m: d - {PKG} for m, d in graph.items() if m != PKG}
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as exc:  # pragma: no cover - the failure message is the point
        pytest.fail(f"import cycle: {exc.args[1]}")


def test_metrics_and_result_do_not_import_the_simulation():
    graph = _imports_inside_closedloop()
    assert graph[f"{PKG}.metrics"] == set()
    assert f"{PKG}.simulation" not in graph[f"{PKG}.result"]


def test_importing_the_closed_loop_loads_no_solver():
    # Whatever ``import mpc_acc`` itself loads, the closed-loop layer adds neither CasADi nor OSQP.
    code = (
        "import sys, mpc_acc\n"
        "before = {m.split('.')[0] for m in sys.modules}\n"
        "import mpc_acc.closedloop as cl\n"
        "from mpc_acc.closedloop import Follower, Scenario, Sensor, SimResult, load_scenario, simulate\n"
        "print(sorted({'casadi', 'osqp'} & ({m.split('.')[0] for m in sys.modules} - before)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_public_names_are_exported():
    for name in closedloop.__all__:
        assert getattr(closedloop, name) is not None
    assert closedloop.simulate.__module__ == f"{PKG}.simulation"
    assert closedloop.SimResult.__module__ == f"{PKG}.result"
    with pytest.raises(AttributeError):
        _ = closedloop.no_such_name


def test_result_is_built_once_and_serialises(problems_dir):
    sc = load_scenario(problems_dir / "leader_brake.toml", ["simulation.duration=3", "controller.name=minjerk"])
    r = closedloop.simulate(sc)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.metrics = {}  # type: ignore[misc]
    d = r.to_dict()
    assert d == r.summary() and json.loads(json.dumps(d)) == d
    assert d["steps"] == 30 and d["metrics"]["min_gap"] == float(np.min(r.gap))
    # the metrics are those of the arrays, computed without the result object
    again = compute_metrics(t=r.t, v=r.v, a=r.a, gap=r.gap, v_l=r.v_l, jerk_cmd=r.jerk_cmd, accel_cmd=r.accel_cmd,
                            target_gap=proper_headway(sc.config, r.v, r.v_l), collision=r.collision,
                            limits=sc.limits, dt=sc.dt)
    assert again == r.metrics
    assert np.array_equal(r.target_gap(), proper_headway(sc.config, r.v, r.v_l))
    stats = solver_stats(r.step_time, r.modes, object())
    assert stats["steps"] == 30 and stats["failures"] == 0 and stats["modes"] == r.solver["modes"]
