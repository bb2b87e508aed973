"""mpc-qp's steady lane (controllers/mpc_qp/lane.py): the general path's answer and state, in one pass.

Oracle: the same controller with the lane off (``steady_lane = false``), fed the same
observations in lockstep. Every step's command and every piece of state the next
steps read must be equal, bit for bit, whichever of the two answered.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc import load_scenario, simulate
from mpc_acc.catalog import shipped_path
from mpc_acc.controllers import make_controller
from mpc_acc.controllers.base import Command, Controller, Observation
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.controllers.mpc_qp.lane import Steady

# What StepData.begin and the paths write, and the caches' keys the next steps read.
STEP_FIELDS = ("t0", "v0", "a0", "gap0", "v_l", "a_l", "leader", "t_rem", "v_set", "prev", "T_h", "hs", "tk",
               "reach", "h", "t_end", "uniform", "vq", "n_track", "fast_ok", "param_key", "stage", "deadline",
               "bounds_key", "acc_plain", "v_plain", "A_key")
MEMORY_FIELDS = ("t0", "uniform", "active", "soft_active", "stable", "hard_at", "predicted", "ahead_at")


def _same(x: object, y: object) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return isinstance(x, np.ndarray) and isinstance(y, np.ndarray) and x.shape == y.shape \
            and x.tobytes() == y.tobytes()
    if isinstance(x, tuple) and isinstance(y, tuple):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y, strict=True))
    if isinstance(x, float) and isinstance(y, float):
        return (math.isnan(x) and math.isnan(y)) or (x == y and math.copysign(1.0, x) == math.copysign(1.0, y))
    return bool(x == y) if type(x) is type(y) else False


def _state(c: MpcQpController) -> dict[str, object]:
    d, mem = c.data, c._memory
    out: dict[str, object] = {f"step.{k}": getattr(d, k, "(not yet)") for k in STEP_FIELDS}
    out.update({f"memory.{k}": getattr(mem, k) for k in MEMORY_FIELDS})
    lazy = mem._lazy
    # The lazy record: the map (by its key and set) and its product and theta.
    out["memory.lazy"] = None if lazy is None else (lazy[0].key, lazy[0].active, lazy[1], lazy[2])
    out["memory.z"], out["memory.y"] = mem._z, mem._y
    for name, path in c.paths.items():
        for counter in ("hits", "iterations", "factorisations", "builds", "certified"):
            if hasattr(path, counter):
                out[f"{name}.{counter}"] = getattr(path, counter)
    out["maps"] = tuple((pm.key, pm.active) for pm in c.parametric_maps)
    for k in ("_next", "_step_no", "_last_plan_step", "failures", "fallbacks", "deadline_misses", "prepared",
              "prepare_failures"):
        out[k] = getattr(c, k)
    out["engagement"] = c._engagement.t_arrival
    lm = c._leader
    out["leader"] = (lm.odometer, lm.missing, lm.lost_speed, lm._ref, lm._since)
    return out


def _command(cmd: Command) -> tuple[object, ...]:
    info = {k: v for k, v in cmd.info.items() if k != "solve_time_s"}
    return cmd.jerk, cmd.accel, cmd.mode, cmd.solver_ok, cmd.fallback, tuple(sorted(info.items(), key=str))


class Twin(Controller):
    """The shielded controller with the lane (answers) beside one without (checked every step)."""

    def __init__(self, a: Controller, b: Controller) -> None:
        super().__init__(a.config)
        self.a, self.b = a, b
        self.name = a.name
        self.lane_steps = 0
        self.steps = 0
        self.searched = 0

    def _inner(self, c: Controller) -> MpcQpController:
        inner = getattr(c, "inner", c)
        assert isinstance(inner, MpcQpController)
        return inner

    def reset(self, obs: Observation) -> None:
        self.a.reset(obs)
        self.b.reset(obs)
        self._check("reset")

    def idle(self, sent: Command | None = None) -> None:
        self.a.idle(sent)
        self.b.idle(sent)
        self._check("idle")

    def step(self, obs: Observation) -> Command:
        ca, cb = self.a.step(obs), self.b.step(obs)
        self.steps += 1
        lane = self._inner(self.a)._lane
        if lane is not None and lane.refused_key is not None:
            self.searched += 1  # the chain skipped the parametric path's search (the lane's failed already)
        assert _same(_command(ca), _command(cb)), (obs, ca, cb)
        if isinstance(self._inner(self.a)._last_solved, Steady):
            self.lane_steps += 1
        self._check(f"step at t = {obs.t}")
        return ca

    def _check(self, where: str) -> None:
        ia, ib = self._inner(self.a), self._inner(self.b)
        sa, sb = _state(ia), _state(ib)
        diff = [k for k in sa if not _same(sa[k], sb[k])]
        assert not diff, f"{where}: {diff}"
        pa, pb = ia.last_plan, ib.last_plan
        assert (pa is None) == (pb is None)
        if pa is not None and pb is not None:
            for k in ("t", "gap", "v", "a", "jerk", "v_l", "a_l", "h"):
                assert _same(np.asarray(getattr(pa, k)), np.asarray(getattr(pb, k))), (where, k)
            assert (pa.status, pa.ok, pa.mode, pa.iterations, pa.t0, pa.t_rem) == \
                (pb.status, pb.ok, pb.mode, pb.iterations, pb.t0, pb.t_rem), where

    def __getattr__(self, name: str) -> object:  # the counters simulate() reads
        return getattr(self.__dict__["a"], name)


@pytest.mark.parametrize(("problem", "overrides", "share"), [
    ("leader_brake", (), 0.5),
    ("leader_brake", ("leader.decel=5",), 0.1),  # braking to a stop: mostly the banded paths and the IPM
    ("stop_and_go", ("simulation.duration=60",), 0.5),
    ("cut_in", (), 0.5),
    ("udds", ("simulation.duration=120",), 0.5),
    ("us06", ("simulation.duration=60", "simulation.dt=0.05"), 0.5),
    ("udds", ("simulation.duration=60", "controller.options.prepare=false"), 0.5),  # no step prepared ahead
])
def test_the_lane_leaves_every_step_as_the_solve_chain_does(problem, overrides, share):
    # No time budget: which path answers must not depend on the machine's load.
    common = ["controller.horizon=50", "controller.options.step_budget=0", *overrides]
    sc = load_scenario(shipped_path(problem), common)
    off = load_scenario(shipped_path(problem), [*common, "controller.options.steady_lane=false"])
    twin = Twin(make_controller("mpc-qp", sc.config_for("mpc-qp")), make_controller("mpc-qp", off.config_for("mpc-qp")))
    assert twin._inner(twin.a)._lane is not None and twin._inner(twin.b)._lane is None
    res = simulate(sc, twin)
    assert res.metrics["collisions"] == 0
    # The lane answered its share of the steps (the rest went through the chain, as before it).
    print(problem, overrides, twin.lane_steps, "of", twin.steps, "searched", twin.searched)
    assert twin.lane_steps > share * twin.steps, (twin.lane_steps, twin.steps)
    # Steps whose map search failed in the lane went on without the parametric path's same search.
    assert twin.searched > 0


def test_a_refused_step_writes_nothing():
    # Steady following, then an observation whose map certificate fails (the leader 30 m
    # closer than the map's active set allows): the lane must leave everything as it was.
    sc = load_scenario(shipped_path("stop_and_go"), ["controller.horizon=50", "controller.options.step_budget=0",
                                                     "simulation.duration=20"])
    c = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner = c.inner
    seen: list[Observation] = []
    step = c.step
    c.step = lambda obs: (seen.append(obs), step(obs))[1]  # type: ignore[method-assign]
    simulate(sc, c)
    assert isinstance(inner._last_solved, Steady)
    last = seen[-1]
    before = _state(inner)
    lane = inner._lane
    v_set = inner.config.v_set
    refused = [
        (last.t + 0.1, last.v, last.a, 0.3 * last.gap, last.v_l, last.a_l, 0.0, v_set),  # the certificate fails
        (last.t + 0.1, last.v, 2.5, last.gap, last.v_l, last.a_l, 0.0, v_set),  # a0 beyond a_max
        (last.t + 0.1, last.v, last.a, last.gap, last.v_l, last.a_l, 60.0, v_set),  # an arrival beyond N dt
        (last.t + 0.1, last.v, last.a, last.gap, last.v_l, last.a_l, 0.0, v_set - 1.0),  # another set speed
    ]
    for args in refused:
        assert lane.try_step(*args) is None, args
        after = _state(inner)
        assert [k for k in before if not _same(before[k], after[k])] == [], args
    # And the same call as the last step is accepted (the lane is not simply off).
    assert lane.try_step(last.t, last.v, last.a, last.gap, last.v_l, last.a_l, 0.0, v_set) is not None


def test_a_lane_that_raises_leaves_the_step_to_the_solve_chain():
    # step() never raises for a solver problem: a lane that fails (here every call) hands each
    # step to the chain, which gives the run without the lane, bit for bit.
    common = ["controller.horizon=50", "controller.options.step_budget=0", "simulation.duration=20"]
    sc = load_scenario(shipped_path("stop_and_go"), common)
    off = load_scenario(shipped_path("stop_and_go"), [*common, "controller.options.steady_lane=false"])
    c = make_controller("mpc-qp", sc.config_for("mpc-qp"))
    inner = c.inner
    lane = inner._lane
    real = lane.try_step
    calls = {"n": 0}

    def broken(*args, **kw):
        calls["n"] += 1
        lane.refused_key = (0.0, 0, 0.0, 0, 0.0)  # a stale key must not be used either
        raise FloatingPointError("injected")

    def prepared(t, v0, a0, gap, v_l, a_l, t_rem, v_set, count=True):
        # The preparation keeps the working lane (a failed preparation is another run: no guess).
        if inner._chain.pending is not None:
            inner._chain.learn()
        return real(t, v0, a0, gap, v_l, a_l, t_rem, v_set, count)

    lane.try_step = broken  # the step's call
    inner._steady = prepared
    res = simulate(sc, c)
    ref = simulate(off, make_controller("mpc-qp", off.config_for("mpc-qp")))
    assert calls["n"] > 100 and c.failures == 0 and c.fallbacks == 0
    np.testing.assert_array_equal(res.jerk_cmd, ref.jerk_cmd)
