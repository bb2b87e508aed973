"""The interior-point path: the chain's last resort with ``solver = "ipm"`` (the default).

The banded interior-point method (:mod:`~mpc_acc.controllers.mpc_qp.ipm`),
warm-started from the last solution advanced by one stage, with an iteration
cap sized from its measured per-iteration cost and the step's deadline: a step
ends in time by construction, and one that could not is reported as a deadline
miss (the controller then commands its certified fallback). A solve that
fails otherwise (iteration cap, numerical trouble: badly scaled QPs of horizons
under ~1.5 s, where the terminal weights reach 1e5-5e7 against jerk weights of
0.2) is handed to a backup, OSQP with what is left of the budget, when one is
given (``ipm_backup``).

On the prepared step that the banded paths leave to it (the predicted QP only
the interior point answered), the path first tests the prepared answer as it
is against the method's stopping test on the step's actual QP
(:meth:`~mpc_acc.controllers.mpc_qp.ipm.BandedIpm.certify`, ``ipm_certify``):
when the observation matched the prediction, that answer is already converged
there, and one residual evaluation replaces a warm solve.
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.ipm import BandedIpm, FloatArray, IpmResult, Polish
from mpc_acc.controllers.mpc_qp.paths.banded_soft import BandedSoftPath
from mpc_acc.controllers.mpc_qp.paths.osqp import OsqpPath
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["IpmPath"]

WARM_ITER = 20
"""Iterations after which a warm start still far from converging (``STALL_MU``) starts again cold
(warm starts converge in 5-16, p99 16, max 24, on 1,043 measured QPs; a stalled one not at all).
Centred (``ipm_warm_centre``, :data:`~mpc_acc.controllers.mpc_qp.ipm.WARM_CENTRE`) none of 458
measured warm solves stalled: the rule stays as the guard."""

WARM_CAP = 25
"""Iterations a warm start may take at most before the method starts again cold (its converged
solves take 5-16, p99 16, max 24 on the 1,043 QPs above; outside the envelope, behind a leader
braking at 10 m/s^2, warm starts below ``STALL_MU`` at 20 iterations then failed at 35, 57 and
100 iterations, 2-6 ms, where the cold start converges in about 25)."""

_STATUS = {"iteration cap": SolveStatus.IPM_CAP, "stalled": SolveStatus.IPM_CAP, "numerical": SolveStatus.IPM_NUMERICAL,
           "deadline": SolveStatus.DEADLINE}


class IpmPath:
    """Warm-started banded interior point with a per-step iteration cap.

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (the warm start; this path records its answers there).
    max_iter : int
        Iteration cap of a solve (``ipm_max_iter``).
    calibration : StepData or None
        A QP of the same layout to measure the per-iteration cost on (built by the
        controller from a typical observation); None: no measurement, the cap is
        ``max_iter`` alone and only the clock bounds a solve.
    polish : BandedSoftPath or None
        Its exact solve of the active set the iterate shows, tried on the way
        (:data:`~mpc_acc.controllers.mpc_qp.ipm.POLISH_MU`): an accepted one is the
        QP's optimum to rounding, iterations before the interior point's tolerance.
    backup : OsqpPath or None
        Asked when the method fails other than by the deadline; its answer (or
        failure) is the step's.
    compiled : bool
        Run the method's iterations compiled (:class:`BandedIpm`'s ``compiled``).
    riccati : bool
        In the compiled kernel, factorise by the stage-wise Riccati recursion
        (:class:`BandedIpm`'s ``riccati``).
    certify : bool
        On the prepared step left to this path (the memory's ``prepared_hard``), first
        take the prepared answer when it passes the method's stopping test on the
        step's QP (:meth:`BandedIpm.certify`).
    centre : bool
        Start the warm solves centred (``ipm_warm_centre``; :meth:`BandedIpm.solve`'s
        ``centre``).
    warm_up : StepData or None
        Without a calibration: a QP of the same layout to compile or load the method's
        kernel on now, not in the first step that needs it (:meth:`BandedIpm.warm_up`).

    Attributes
    ----------
    ipm : BandedIpm
        The method (its ``iter_cost_s`` is the measured cost of one iteration).
    hits : int
        Steps answered.
    iterations : int
        Iterations over all solves.
    polished : int
        Answers that the polish made exact.
    handed_over : int
        Failed solves handed to the backup.
    certified : int
        Steps answered by a prepared answer that passed the stopping test (no iteration).
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.IPM

    def __init__(self, step: StepData, memory: SolutionMemory, max_iter: int,
                 calibration: StepData | None = None, polish: BandedSoftPath | None = None,
                 backup: OsqpPath | None = None, compiled: bool = True, riccati: bool = True,
                 certify: bool = True, centre: bool = True, warm_up: StepData | None = None) -> None:
        self._memory = memory
        self._max_iter = max_iter
        self._soft = polish
        self._backup = backup
        self.polished = 0
        self.handed_over = 0
        self._certify = certify
        self._centre = centre
        self.certified = 0
        self.ipm = BandedIpm(step.layout, compiled=compiled, riccati=riccati)
        if calibration is not None:
            c = calibration
            self.ipm.calibrate(c.Px, c.Ax, c.q, c.lbd, c.ubd)
        elif warm_up is not None:
            w = warm_up
            self.ipm.warm_up(w.Px, w.Ax, w.q, w.lbd, w.ubd)
        self.hits = 0
        self.iterations = 0

    def cap(self, deadline: float) -> int:
        """Iterations that fit before ``deadline`` at the measured cost (at most ``max_iter``)."""
        cost = self.ipm.iter_cost_s
        if not cost or deadline == math.inf:
            return self._max_iter
        return max(0, min(self._max_iter, int((deadline - time.perf_counter()) / cost)))

    def try_solve(self, step: StepData) -> Solution:
        """The interior point's answer (solved, or not: this path is the last)."""
        t0 = time.perf_counter()
        mem = self._memory
        # Warm only from the last step's solution (advanced by one stage) or from the answer
        # prepared for this step's time (as it is): an older one starts the method farther
        # off than its cold start (measured: 15 iterations against 12).
        lag = step.t0 - mem.t0
        fresh = mem.primal is not None and (abs(lag - step.dt) < 1e-6 * step.dt or abs(lag) < 1e-6 * step.dt)
        warm = mem.warm_start(step) if fresh else None
        deadline = step.deadline
        cap = self.cap(deadline)
        if cap == 0:
            return Solution(SolveStatus.DEADLINE, False, None, None, None, 0, time.perf_counter() - t0)
        polish: Polish | None = None
        soft = self._soft
        if soft is not None:
            def polish(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray] | None:
                sol = soft.polish(step, y)  # records the exact answer in the memory
                if sol is None or sol.z is None:
                    return None
                return sol.z - step.z_ref, y
        args = (step.Px, step.Ax, step.q, step.lbd, step.ubd)
        # The prepared step whose QP only this method answered: when the observation matched the
        # prediction, its prepared answer already passes the stopping test on this QP. The test
        # is one residual evaluation, less than the one iteration that the cap above leaves time for.
        r = self.ipm.certify(*args, warm) if self._certify and warm is not None and mem.prepared_hard(step) else None
        if r is not None:
            self.certified += 1
        else:
            r = self.ipm.solve(*args, warm, max_iter=min(cap, WARM_CAP) if warm is not None else cap,
                               deadline=deadline, polish=polish, stall=WARM_ITER if warm is not None else 0,
                               centre=self._centre)
        # Whether the clock, not the method, ended the step's last solve: its cap cut short by
        # the time left, or no time left for the cold start after a failed warm one.
        clock = cap < self._max_iter
        if r.reason in ("stalled", "numerical", "iteration cap") and warm is not None:
            # A warm start that stalls (one stress case of 2000: 200 iterations without
            # converging, 17 cold): start again cold, with the whole iteration cap that the
            # time left allows (badly scaled QPs, such as N = 5 with terminal weights of 6e6,
            # need 45 cold iterations: the rest of a cap of 60 after 20 warm ones failed).
            left = self.cap(deadline)
            if left > 0:
                used = r.iterations
                r = self.ipm.solve(*args, None, max_iter=left, deadline=deadline, polish=polish)
                r = IpmResult(r.x, r.y, used + r.iterations, r.converged, r.reason, r.residual)
                clock = left < self._max_iter
            else:
                r = IpmResult(r.x, r.y, r.iterations, False, "deadline", r.residual)
        self.iterations += r.iterations
        if not r.converged:
            status = SolveStatus.DEADLINE if (r.reason == "iteration cap" and clock) else \
                _STATUS.get(r.reason, SolveStatus.IPM_NUMERICAL)
            if self._backup is not None and status is not SolveStatus.DEADLINE and time.perf_counter() < deadline:
                self.handed_over += 1
                return self._backup.try_solve(step)
            return Solution(status, False, None, None, None, r.iterations, time.perf_counter() - t0)
        self.hits += 1
        z = r.x + step.z_ref
        if r.reason == "polished":
            self.polished += 1  # the polish recorded its exact answer and active set
        else:
            mem.record(z, r.y, step.t0, step.uniform)
            mem.active = None  # the banded paths read the next guess off this dual
            mem.stable = (step.T_h, step.Px)
        return Solution(SolveStatus.IPM, True, z, None, None, r.iterations, time.perf_counter() - t0)
