"""closedloop/heap.py: the objects of the process kept out of the collector's scans during a run."""

from __future__ import annotations

import contextlib
import gc
import threading

import numpy as np

from mpc_acc.catalog import shipped_path
from mpc_acc.closedloop import simulation
from mpc_acc.closedloop.heap import frozen_heap
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import make_controller


def test_the_heap_is_frozen_during_the_steps_only(monkeypatch):
    sc = load_scenario(shipped_path("leader_brake"), ["simulation.duration=3"])
    ctrl = make_controller("idm", sc.config_for("idm"))
    seen = []
    step = ctrl.step

    def recording(obs):
        seen.append(gc.get_freeze_count())
        return step(obs)

    ctrl.step = recording
    assert gc.get_freeze_count() == 0
    res = simulate(sc, ctrl)
    assert len(seen) == len(res.t) and min(seen) > 1000  # the process's objects, frozen for every step
    assert gc.get_freeze_count() == 0  # released at the end
    # The same run without the freeze gives the same numbers: only the collector's timing moved.
    # (mpc-qp without its time budget: which path answers must not depend on the load.)
    sq = load_scenario(shipped_path("leader_brake"), ["simulation.duration=3", "controller.options.step_budget=0"])
    monkeypatch.setattr(simulation, "frozen_heap", contextlib.nullcontext)
    res2 = simulate(sq, "mpc-qp")
    monkeypatch.undo()
    res3 = simulate(sq, "mpc-qp")
    np.testing.assert_array_equal(res2.gap, res3.gap)
    np.testing.assert_array_equal(res2.jerk_cmd, res3.jerk_cmd)


def test_nested_and_concurrent_runs_share_one_freeze():
    with frozen_heap():
        inner = gc.get_freeze_count()
        assert inner > 0
        with frozen_heap():
            pass
        assert gc.get_freeze_count() >= inner  # the inner block did not release the outer one
        done = threading.Event()

        def other():
            with frozen_heap():
                done.set()

        th = threading.Thread(target=other)
        th.start()
        th.join()
        assert done.is_set() and gc.get_freeze_count() >= inner
    assert gc.get_freeze_count() == 0
