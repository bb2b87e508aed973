"""The behaviour check: whether a controller solves the same problem as its do-mpc reference.

Before times are compared, each MPC is checked against its do-mpc reference at
the same N: mpc-qp (every backend) against do-mpc on mpc-qp's tangent headway
(the same QP), mpc-nlp against do-mpc on the exact Eq. 12 headway and
mpc-nlp's unbounded leader-acceleration prediction (the same NLP), in two ways:

* *open loop* (:func:`open_loop_agreement`): in one more (untimed) run of the
  MPC's closed loop the reference is stepped on the very same observation
  every step, and the two commanded jerks are compared (:data:`OPEN_LOOP_TOL`,
  :data:`OPEN_LOOP_OVER_FRACTION`, :data:`OPEN_LOOP_MAX`). This tests that both
  solve the same problem to the same answer, step by step, and is not affected
  by how the closed loop propagates differences;
* *closed loop* (:func:`metric_agreement`): the metrics (:data:`METRICS`) of
  the MPC's own closed loop against the reference's own closed loop
  (:data:`METRIC_TOL`). This is what a user sees, but it also measures the
  loop's sensitivity: the plant's standstill (a stop inside a step resets the
  acceleration to 0) turns a 1e-8 difference in a planned ``v >= 0`` into a
  0.05 m/s^2 step of the realised acceleration.

Either exceeding its tolerance is reported as a mismatch.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mpc_acc.controllers.base import Command, Controller, Observation
from mpc_acc.tools.bench.cases import ControllerSpec

if TYPE_CHECKING:
    from mpc_acc.closedloop.scenario import Scenario

__all__ = ["METRICS", "METRIC_TOL", "OPEN_LOOP_MAX", "OPEN_LOOP_OVER_FRACTION", "OPEN_LOOP_TOL",
           "ShadowedController", "metric_agreement", "open_loop_agreement"]

METRICS = ("min_gap", "min_accel", "final_gap", "rms_jerk")
"""Closed-loop metrics compared against the do-mpc reference."""

METRIC_TOL = 1e-3
"""Largest accepted difference of each closed-loop metric from the reference run [m, m/s^2, m/s^3].

Both sides solve the same problem each step, and the stable closed loop
damps most differences, but not all: where the plan stops the follower
(``v_1 = 0`` active) the plant's standstill event is decided by the sign of
a ~1e-8 solver residual. Measured on stop_and_go at N = 10 (IPOPT's planned
``v_1 = -1.0e-8`` against Clarabel's ``+9.2e-11``, first jerks 2e-6 apart on
the same observation): one step of 0.047 m/s^2 in the realised
acceleration, 6.2e-4 m/s^3 in rms_jerk. 1e-3 covers that, is ten times
finer than the centimetre resolution at which the metrics are read, and
the open-loop check (:data:`OPEN_LOOP_TOL`) tells such loop sensitivity
apart from a different answer. A violation is reported, not hidden.
"""

OPEN_LOOP_TOL = 1e-2
"""Per-step tolerance of |commanded jerk - reference's| on the same observation [m/s^3].

1e-2 m/s^3 held over one 0.1 s step is :data:`METRIC_TOL` (1e-3 m/s^2) in the
acceleration one step ahead: the closed-loop tolerance applied to a single
step. A different problem or a failed solve shows as O(0.1..1) m/s^3 (a
stage-end time 1e-16 s off where the leader stops: 1.2; OSQP through
qpsolvers hitting max_iter: 5). Solver accuracy stays below it but is visible
in the table (max and p99). Measured on stop_and_go at N = 10 against do-mpc
(IPOPT, tol 1e-8): DAQP 3.5e-5, Clarabel 1.9e-4 (qpsolvers' defaults; the
first jerk is only weighted by ``w_u h``, so a 1e-8 objective gap allows
~1e-4 in it), proxqp 3.3e-3 (qpsolvers' defaults), mpc-qp's OSQP 2.1e-2 with
one polish refinement pass (``polish_refine_iter = 1``: OSQP accepts a
polished point that merely improves on the eps = 1e-2 ADMM point; 3e-4 left in
the initial-state rows) and 7.9e-4 with three.

The open-loop check passes when at most :data:`OPEN_LOOP_OVER_FRACTION` of
the steps exceed this and none exceeds :data:`OPEN_LOOP_MAX`.
"""

OPEN_LOOP_OVER_FRACTION = 0.01
"""Fraction of the steps (rounded down) that may exceed :data:`OPEN_LOOP_TOL`.

For isolated degenerate steps: at standstill behind a stopped leader, with
the gap a few mm short, ``v >= 0`` binds with a tiny multiplier and the
objective is flat in the jerk, so interior-point solvers stop ``mu /
lambda`` away from the bound. Measured on leader_brake at N = 25: mpc-nlp
(IPOPT without bound relaxation) and do-mpc (IPOPT's default relaxation)
command 1.03e-2 and 1.2e-5 m/s^3 on the same observation (planned speeds
below 5e-5 m/s).
"""

OPEN_LOOP_MAX = 0.1
"""No step may differ by more than this [m/s^3] (1e-2 m/s^2 over one step)."""


def metric_agreement(run: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    """The closed-loop check of two :func:`~mpc_acc.tools.bench.timing.timed_run` rows.

    Returns
    -------
    dict
        ``diffs`` (|difference| per metric of :data:`METRICS`; inf where one is
        missing), ``max_abs_diff``, ``ok`` (at most :data:`METRIC_TOL`) and ``tolerance``.
    """
    diffs: dict[str, float] = {}
    for k in METRICS:
        a, b = run["metrics"].get(k), ref["metrics"].get(k)
        diffs[k] = abs(float(a) - float(b)) if a is not None and b is not None else math.inf
    worst = max(diffs.values())
    return {"max_abs_diff": worst, "diffs": diffs, "ok": bool(worst <= METRIC_TOL), "tolerance": METRIC_TOL}


class ShadowedController(Controller):
    """Drives the loop with ``primary`` and steps ``reference`` on every same observation.

    Parameters
    ----------
    primary : Controller
        Whose commands drive the plant.
    reference : Controller
        Stepped on the same observations; its commands are recorded only.

    Attributes
    ----------
    t, jerk, ref_jerk : list of float
        Per step: the observation time [s] and the two commanded jerks [m/s^3] (NaN for none).
    fallback : list of bool
        Per step: whether either side used its fallback.
    """

    def __init__(self, primary: Controller, reference: Controller) -> None:
        super().__init__(primary.config)
        self.name = getattr(primary, "name", "primary")
        self.primary = primary
        self.reference = reference
        self.t: list[float] = []
        self.jerk: list[float] = []
        self.ref_jerk: list[float] = []
        self.fallback: list[bool] = []

    def idle(self, sent: Command | None = None) -> None:
        """Both controllers' work between steps (``sent``: the command that went out)."""
        self.primary.idle(sent)
        self.reference.idle(sent)

    def reset(self, obs: Observation) -> None:
        """Reset both controllers."""
        self.primary.reset(obs)
        self.reference.reset(obs)

    def step(self, obs: Observation) -> Command:
        """Step both on ``obs``, record both jerks, return the primary's command."""
        cmd = self.primary.step(obs)
        ref = self.reference.step(obs)
        self.t.append(obs.t)
        self.jerk.append(math.nan if cmd.jerk is None else float(cmd.jerk))
        self.ref_jerk.append(math.nan if ref.jerk is None else float(ref.jerk))
        self.fallback.append(bool(cmd.fallback or ref.fallback))
        return cmd

    def __getattr__(self, name: str) -> Any:  # failures, fallbacks, ... of the primary, which simulate() reads
        if name == "primary":
            raise AttributeError(name)
        return getattr(self.primary, name)


def open_loop_agreement(spec: ControllerSpec, reference: ControllerSpec, sc: Scenario) -> dict[str, Any]:
    """The commanded jerks of ``spec`` and of ``reference`` on the same observations.

    ``spec``'s controller runs ``sc`` in closed loop; every step the same
    observation is also given to a ``reference`` controller (which keeps its own
    warm start and previous plan, built from those observations), and the two
    commands are compared. The difference is then that of the two solvers on one
    problem, not how the loop propagates it.

    Returns
    -------
    dict
        ``max_abs_diff``, ``p99_abs_diff``, ``median_abs_diff`` [m/s^3], ``t_max``
        (time of the largest), ``steps``, ``over_tol`` (steps above
        :data:`OPEN_LOOP_TOL`), ``first_over_t`` (or None), ``fallback_steps``
        (steps where either side used its fallback), ``ok`` (at most ``allowed_over``
        steps above ``tolerance`` and none above ``max_tolerance``), ``tolerance``,
        ``allowed_over`` and ``max_tolerance``.
    """
    from mpc_acc.closedloop.simulation import simulate

    sh = ShadowedController(spec.build(sc.config), reference.build(sc.config))
    simulate(sc, sh)
    d = np.abs(np.asarray(sh.jerk) - np.asarray(sh.ref_jerk))
    d = np.where(np.isfinite(d), d, math.inf)
    if d.size == 0:
        return {"max_abs_diff": math.inf, "p99_abs_diff": math.inf, "median_abs_diff": math.inf, "t_max": None,
                "steps": 0, "over_tol": 0, "first_over_t": None, "fallback_steps": 0, "ok": False,
                "tolerance": OPEN_LOOP_TOL, "allowed_over": 0, "max_tolerance": OPEN_LOOP_MAX}
    over = np.flatnonzero(d > OPEN_LOOP_TOL)
    worst = float(d.max())
    return {
        "max_abs_diff": worst,
        "p99_abs_diff": float(np.percentile(d, 99)),
        "median_abs_diff": float(np.median(d)),
        "t_max": float(sh.t[int(np.argmax(d))]),
        "steps": int(d.size),
        "over_tol": int(over.size),
        "first_over_t": float(sh.t[int(over[0])]) if over.size else None,
        "fallback_steps": int(np.count_nonzero(sh.fallback)),
        "ok": bool(over.size <= int(OPEN_LOOP_OVER_FRACTION * d.size) and worst <= OPEN_LOOP_MAX),
        "tolerance": OPEN_LOOP_TOL,
        "allowed_over": int(OPEN_LOOP_OVER_FRACTION * d.size),
        "max_tolerance": OPEN_LOOP_MAX,
    }
