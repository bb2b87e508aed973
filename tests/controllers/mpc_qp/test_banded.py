"""The banded exact path (controllers/mpc_qp/paths/banded.py): its fixing form against the oracles.

Oracles: the same path in the multiplier form (a multiplier unknown per bound row,
the system before the fixing form), and the KKT conditions of the QP itself
(tests/qp_kkt.py) at every sampled answer with an active bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from qp_kkt import kkt_violation

from mpc_acc.catalog import shipped_path
from mpc_acc.closedloop.scenario import load_scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers.mpc_qp.controller import MpcQpController

RUNS = {
    "leader_brake": ("leader_brake", []),
    "stop_and_go": ("stop_and_go", ["simulation.duration=60"]),
    "us06": ("us06", ["simulation.duration=40", "simulation.dt=0.05"]),
}


def _run(case: str, fixing: bool, check=None, compiled: bool = False):
    scenario, overrides = RUNS[case]
    # No time budget: which path answers must not depend on the machine's load.
    sc = load_scenario(shipped_path(scenario), [*overrides, "controller.options.step_budget=0"])
    ctrl = MpcQpController(sc.config)
    banded = ctrl.paths["banded"]
    assert banded.fixing  # the default
    banded.fixing = fixing
    banded.compiled = compiled and banded.compiled
    if check is not None:
        solve = banded.try_solve

        def checking(step):
            sol = solve(step)
            if sol is not None:
                check(ctrl, step, sol)
            return sol

        banded.try_solve = checking
    return simulate(sc, ctrl), ctrl


@pytest.mark.parametrize("case", sorted(RUNS))
def test_fixing_form_is_the_multiplier_form(case):
    # The same linear system after eliminating the bound rows: the same answers to rounding,
    # so the same steps answered by each path and the same closed loop. One exception,
    # measured: us06 at t = 5.25 s, at a standstill, the two forms accept different active
    # sets (v_1 >= 0 or v_2 >= 0 binding, the other row within ROW_TOL of zero); both are KKT
    # points to 1e-12 within the certificate's tolerances, the costs differ by 2.4e-7 (the
    # fixing form's is the lower), the commanded jerk by 1.7e-3 m/s^3 for two steps.
    _same_loop(case, _run(case, True, compiled=True), _run(case, False))


def _same_loop(case, run_a, run_b):
    (a, ca), (b, cb) = run_a, run_b
    assert ca.banded_hits == cb.banded_hits > 50
    assert ca.banded_soft_hits == cb.banded_soft_hits
    jerk_tol = 2e-3 if case == "us06" else 1e-9
    np.testing.assert_allclose(a.jerk_cmd, b.jerk_cmd, rtol=0, atol=jerk_tol)
    np.testing.assert_allclose(a.gap, b.gap, rtol=0, atol=1e-6)
    assert np.sum(np.abs(a.jerk_cmd - b.jerk_cmd) > 1e-9) <= 2


@pytest.mark.parametrize("case", sorted(RUNS))
def test_fixing_answers_satisfy_the_kkt_conditions(case):
    # Every answer with an active bound (the multipliers recovered from the stationarity rows):
    # rows within ROW_TOL, stationarity and the multipliers' signs to rounding.
    seen = []

    def check(ctrl, step, sol):
        lower, upper = ctrl.paths["banded"]._memory.active
        if not (lower | upper).any() or len(seen) >= 60:
            return
        z, y = sol.z, ctrl.last_dual
        primal, stat, sign = kkt_violation(step, z, y)
        seen.append((primal, stat, sign))

    _run(case, True, check, compiled=True)
    assert len(seen) >= 20
    worst = np.max(np.array(seen), axis=0)
    assert worst[0] <= 1e-7 and worst[1] <= 1e-8 and worst[2] <= 1e-9, worst


@pytest.mark.parametrize("case", sorted(RUNS))
def test_compiled_candidates_are_the_numpy_ones(case):
    # The candidate loop compiled (numba) against the same loop in numpy, both in the fixing
    # form: the same steps answered by each path, the same closed loop to rounding.
    pytest.importorskip("numba")
    # (us06's degenerate standstill step, see above: the compiled loop accepts the other set.)
    run_a, run_b = _run(case, True, compiled=True), _run(case, True, compiled=False)
    assert run_a[1].paths["banded"].compiled and not run_b[1].paths["banded"].compiled
    _same_loop(case, run_a, run_b)
