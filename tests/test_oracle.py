"""Every method on the same problems against the closed form (Eq. 14), with a tolerance per method.

The quintic is the exact optimum of the unconstrained approach. Each numerical
method solves a transcription of it; the tolerance says what that
transcription's own error is, so that a failure means a bug and not a
discretisation:

================================ ============================================================
method                           tolerance, and why
================================ ============================================================
collocation, polynomial jerk     x 1e-6 m, v 1e-7 m/s, a 1e-7 m/s^2: the quintic's quadratic
(Legendre and Radau, N=40, d=3)  jerk lies in the degree-3 control space, so the transcription
                                 is exact and only IPOPT's tolerance (1e-12) and conditioning
                                 remain (measured: 4.7e-9 m, 4.0e-10 m/s, 6.0e-11 m/s^2).
mpc-qp, every solve path;        piecewise-constant jerk on N = 50 stages of length h: the
mpc-nlp (exact and Radau)        O(h^2) bound of the discrete optimum against the quintic,
                                 |dx| <= (h^2/12) T^2 max|j'|, |dv| <= (h^2/12) T max|j'|,
                                 |da| <= (h^2/12) max|j'| (tests/test_mpc_qp.py derives it),
                                 plus the soft terminal penalty's 1e-3; and every path within
                                 its solver's accuracy of the exact banded solve (same QP).
================================ ============================================================
"""

from __future__ import annotations

import numpy as np
import pytest

from mpc_acc import CollocationSettings, solve_closed_form, solve_collocation
from mpc_acc.controllers.mpc_nlp.controller import MpcNlpController
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from problems import APPROACHES, PAPER_TF, PAPER_UNLIMITED, controller_config, observation


def test_paper_reaching_time():
    """Hiraoka et al. (2005): tf = p L / dv = 2.367 * 184 / 10 = 43.5528 s."""
    assert PAPER_UNLIMITED.tf == pytest.approx(PAPER_TF, abs=1e-9)


@pytest.mark.parametrize("name", sorted(APPROACHES))
@pytest.mark.parametrize("scheme", ["legendre", "radau"])
def test_collocation(name, scheme):
    ap = APPROACHES[name]
    col = solve_collocation(ap, CollocationSettings(scheme=scheme))
    tr = col.trajectory
    ref = solve_closed_form(ap, t=tr.t).trajectory
    assert np.max(np.abs(tr.x - ref.x)) < 1e-6
    assert np.max(np.abs(tr.v - ref.v)) < 1e-7
    assert np.max(np.abs(tr.a - ref.a)) < 1e-7


def _bounds(h: float) -> tuple[float, float, float]:
    c = solve_closed_form(PAPER_UNLIMITED).coeffs
    T = PAPER_UNLIMITED.tf
    tt = np.linspace(0.0, T, 2001)
    jp = float(np.max(np.abs(120.0 * c[0] * tt + 24.0 * c[1])))
    base = h * h / 12.0 * jp
    return base * T * T + 1e-3, base * T + 1e-3, base + 1e-3


# mpc-qp's solve paths, each forced by its options, with the status that names it.
QP_PATHS = {
    "closed form": ({}, "solved (closed form)"),
    "banded KKT": ({"fast_path": False}, "solved (banded KKT)"),
    "OSQP": ({"fast_path": False, "banded": False}, "solved"),
    "interior point": ({"fast_path": False, "banded": False, "solver": "ipm"}, "solved (interior point)"),
    "clarabel": ({"fast_path": False, "banded": False, "solver": "clarabel"}, None),
}


def _qp_plan(opts: dict):
    opts = dict(opts)
    solver = opts.pop("solver", "osqp")
    # No time budget: a loaded test machine must not turn the plan into a deadline miss.
    ctrl = MpcQpController(controller_config(PAPER_UNLIMITED, solver=solver, options={"step_budget": 0.0, **opts}))
    obs = observation(PAPER_UNLIMITED)
    ctrl.reset(obs)
    cmd = ctrl.step(obs)
    return ctrl.last_plan, cmd.info.get("status")


def _nlp_plan(transcription: str):
    ctrl = MpcNlpController(controller_config(PAPER_UNLIMITED, options={"transcription": transcription}))
    obs = observation(PAPER_UNLIMITED)
    ctrl.reset(obs)
    ctrl.step(obs)
    return ctrl.last_plan, None


METHODS = {**{f"mpc-qp {k}": (lambda o=o: _qp_plan(o)) for k, (o, _) in QP_PATHS.items()},
           "mpc-nlp exact": lambda: _nlp_plan("exact"), "mpc-nlp radau": lambda: _nlp_plan("radau")}


@pytest.fixture(scope="module")
def plans():
    return {name: run() for name, run in METHODS.items()}


@pytest.mark.parametrize("method", list(METHODS))
def test_mpc_first_plan(plans, method):
    plan, status = plans[method]
    assert plan is not None
    if method.startswith("mpc-qp"):
        want = QP_PATHS[method.removeprefix("mpc-qp ")][1]
        if want is not None:
            assert status == want
    assert plan.t[-1] == pytest.approx(PAPER_UNLIMITED.tf, rel=1e-9)
    ref = solve_closed_form(PAPER_UNLIMITED, t=plan.t).trajectory
    bx, bv, ba = _bounds(float(np.max(np.diff(plan.t))))
    assert np.max(np.abs(plan.gap - (ref.x_l - ref.x))) <= bx
    assert np.max(np.abs(plan.v - ref.v)) <= bv
    assert np.max(np.abs(plan.a - ref.a)) <= ba


# Against the banded KKT solve (exact to rounding): the closed-form path is exact too
# (1e-9); OSQP (ADMM, eps 1e-2 then polished) and clarabel (interior point) to their
# own accuracy (measured 2.9e-6 m/s for OSQP).
PATH_TOL = {"closed form": 1e-9, "banded KKT": 0.0, "OSQP": 1e-5, "clarabel": 1e-5}


def test_qp_paths_solve_the_same_qp(plans):
    ref, _ = plans["mpc-qp banded KKT"]
    for k, tol in PATH_TOL.items():
        plan, _ = plans[f"mpc-qp {k}"]
        assert np.max(np.abs(plan.v - ref.v)) <= tol, k
        assert np.max(np.abs(plan.gap - ref.gap)) <= 10 * tol, k


def test_the_oracle_can_fail():
    """A plan that ignores its target (no tracking, no terminal weight) is caught by the same bounds."""
    plan, _ = _qp_plan({"terminal_gain": 0.0, "w_gap": 0.0, "w_v": 0.0, "w_a": 0.0, "fast_path": False})
    ref = solve_closed_form(PAPER_UNLIMITED, t=plan.t).trajectory
    bx, _, _ = _bounds(float(np.max(np.diff(plan.t))))
    assert np.max(np.abs(plan.gap - (ref.x_l - ref.x))) > bx
