r"""Minimum-jerk MPC as a sparse QP (a banded interior point or OSQP after exact direct paths; any qpsolvers backend).

Every control step the controller replans the follower's motion over a
time-scaled horizon and commands the first planned jerk.

Formulation
-----------
Variables are the stage states ``(gap_k, v_k, a_k)``, ``k = 0..N``, the jerks
``u_k`` held over stage ``k`` and two slack vectors (time gap, set speed); the
rows are named blocks (:mod:`~mpc_acc.controllers.mpc_qp.layout`). The dynamics
are equality rows of the exact zero-order-hold triple integrator over a stage of
length ``h``::

    v+ = v + a h + u h^2/2,   a+ = a + u h,
    gap+ = gap + (x_l,k+1 - x_l,k) - (v h + a h^2/2 + u h^3/6)

with the leader predicted at constant acceleration from the observation,
stopping at zero speed and accelerating for at most ``leader_accel_time``
(:mod:`~mpc_acc.controllers.common.prediction`).

The horizon spans ``T_h = max(T_rem, N dt)``: the first stage is one control
step ``dt`` (so ``u_0`` is exactly what is applied) and the other ``N - 1``
stages share ``T_h - dt`` equally (:mod:`~mpc_acc.controllers.common.horizon`),
where ``T_rem`` is the remaining time to the planned arrival (``tf = p L / dv``
fixed at engagement, or recomputed every step with ``config.arrival ==
"replan"``). Only matrix *values* depend on ``h``, so OSQP is set up once; each
step updates the bounds, updates P or A only when their values changed, and
warm-starts primal and dual from the last solution, advanced by one stage on
that grid (:mod:`~mpc_acc.controllers.mpc_qp.data`,
:mod:`~mpc_acc.controllers.mpc_qp.warm`).

Cost: ``sum_k w_u u_k^2 h`` (the minimum-jerk cost) plus tracking of the target
following state ``gap = S(v, v_l)``, ``v = v_l``, ``a = a_l`` at the stage ends
with ``t_k >= T_rem`` (stage weights times ``h``) and at the terminal stage
(``terminal_gain`` times the minimum-jerk stiffness while the arrival is the
horizon end; ``terminal_gain_reg`` once it lies inside). The headway ``S`` of
Eq. 12 is quadratic in ``v``; the target point of each tracked stage is exact,
``(v_l, S(v_l, v_l))``, and the penalty is on the deviation from the tangent
there, with one slope for the horizon from the leader speed rounded to
``slope_speed_step`` (so P rarely changes).

Constraints: ``a_min <= a_k <= a_max`` (relaxed to what the jerk limit can reach
when the current acceleration is already outside), ``|u_k| <= jerk_limit(v)`` at
the largest planned speed of the stage, ``v_k >= 0`` (hard; relaxed to the
fastest speed the jerk limit can reach when that is negative, braking hard near
a stop, where the QP would otherwise have no solution); ``gap_k - (time_gap
+ time_gap_margin) v_k >= -s_k`` and ``v_k <= v_set + sigma_k`` (soft, linear +
quadratic penalties).

No reaching time
    When ``dv <= 0`` or ``L <= 0`` the controller plans with ``T_rem = 0``: pure
    regulation to the target state with the stage weights on every stage.

Free cruise
    Without a leader (``gap`` infinite or beyond ``config.detection_range``)
    every stage tracks ``v_set`` and ``a = 0``.

Missing leader
    A NaN gap (or non-finite leader speed/acceleration with a finite gap) is held
    for ``hold_steps`` steps, then lost: the controller cruises without
    accelerating (set speed capped at the speed when the leader was lost)
    (:mod:`~mpc_acc.controllers.common.memory`).

Time budget
    ``step_budget`` (a fraction of ``dt``): the interior point's iteration cap is
    sized from its measured per-iteration cost and what is left of the budget, and
    OSQP gets the rest as its time limit. A solve that cannot finish in time is a
    deadline miss (:attr:`MpcQpController.deadline_misses`) and the step falls back.

Preparation
    With ``prepare`` (the default) :meth:`MpcQpController.idle`, called by the
    loop once the command is out, solves the QP of the next observation as the
    planning model predicts it (the follower's triple integrator under the jerk
    that went out, the leader's constant-acceleration prediction) and leaves that
    answer as the next step's warm start and active-set guess (the idea of
    advanced-step MPC: the work moves out of the time between observation and
    command). When only the interior point answers the predicted QP, the soft
    banded path's exact solve of the active set its dual shows (at most
    :data:`PREPARE_POLISH_TRIES` candidates) leaves that exact set instead; when
    that fails too, the next step leaves out the banded paths' candidates (which
    failed on the predicted QP) and goes to the interior point, warm from the
    prepared answer (``SolutionMemory.hard_at``), which it takes as it is when it
    passes the method's stopping test on the step's actual QP (``ipm_certify``:
    the observation matched the prediction). The next step still solves its
    own QP and accepts only its optimum; a prediction that missed only costs that
    step the candidates it tries, and one that missed by more than ``miss_gap``
    or ``miss_accel`` (a leader braking hard from a constant speed, a car cutting
    in) sends the step to the interior point without them.
    :meth:`MpcQpController.reset` prepares the first step so, from the first
    observation itself: its grid, matrices and factorisations are then built
    before the loop starts, not in its first step.

Fallback
    When the solver fails, raises or returns non-finite values the command
    comes from the previous plan shifted by the elapsed time (if it is less
    than ``N`` steps old), else from a bounded braking law. ``failures`` and
    ``fallbacks`` count these events; :meth:`MpcQpController.step` never
    raises for a solver problem and never returns NaN.

Solve order
    Every answer is the QP's optimum, whichever path gives it
    (:mod:`~mpc_acc.controllers.mpc_qp.paths`, :mod:`~mpc_acc.controllers.mpc_qp.chain`):
    the parametric form of a recurring banded solve, the closed form of the
    approach, the banded exact solve of the guessed active set (of the bound
    rows, then of every row with the slacks), (the cached general KKT
    factorisation, off by default,) else the last resort: the banded
    interior point (``solver = "ipm"``, the default; tolerance 1e-9) or OSQP
    (``solver = "osqp"``; polished, re-solved tighter when polishing fails). The
    direct paths are exact to rounding and accept a candidate
    only when it satisfies the QP's optimality conditions
    (:mod:`~mpc_acc.controllers.mpc_qp.certificate`). The status of each plan
    says which path answered (:class:`~mpc_acc.controllers.mpc_qp.solution.SolveStatus`).

Steady lane
    A step with a leader and no arrival beyond ``N dt`` first asks the steady
    lane (``steady_lane``, :mod:`~mpc_acc.controllers.mpc_qp.lane`): the
    parametric path's preconditions and map search in one pass, without
    building the step's QP through the chain. It refuses before writing
    anything; what it accepts is the parametric path's answer, with the same
    state left behind, bit for bit. The preparation asks it first too.

Options: :class:`~mpc_acc.controllers.mpc_qp.options.MpcQpOptions` (``config.options``).
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from mpc_acc.approach.headway import Headway
from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import braking_jerk, clip_jerk
from mpc_acc.controllers.common.engagement import Engagement
from mpc_acc.controllers.common.horizon import reaching_time
from mpc_acc.controllers.common.memory import LeaderMemory, LeaderStatus
from mpc_acc.controllers.common.prediction import leader_prediction, leader_state
from mpc_acc.controllers.mpc_qp.chain import SolveChain
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.lane import Steady, SteadyLane
from mpc_acc.controllers.mpc_qp.layout import QpLayout
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.controllers.mpc_qp.parametric import ParametricMap
from mpc_acc.controllers.mpc_qp.paths import (
    BandedPath,
    BandedSoftPath,
    CachedKktPath,
    ClosedFormPath,
    IpmPath,
    OsqpPath,
    ParametricPath,
    QpSolversPath,
)
from mpc_acc.controllers.mpc_qp.plan import Plan
from mpc_acc.controllers.mpc_qp.solution import Solution, SolvePath, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import ActiveSet, SolutionMemory
from mpc_acc.errors import ParameterError

__all__ = ["MpcQpController", "Plan", "leader_prediction"]

FloatArray = npt.NDArray[np.float64]

_LEADER, _HELD, _LOST = LeaderStatus.LEADER, LeaderStatus.HELD, LeaderStatus.LOST
_DEADLINE = SolveStatus.DEADLINE
_IPM = SolveStatus.IPM
_PARAMETRIC = SolveStatus.PARAMETRIC

SOLVE_SHARE = 0.8
"""Share of the step budget the solve chain may use (the rest: the command, the shield, the loop)."""

PREPARE_POLISH_TRIES = 20
"""Candidates the preparation gives the exact solve of the active set an interior-point answer shows."""

PATH_COUNTERS = ("hits", "iterations", "polished", "handed_over", "certified", "cycles", "factorisations", "builds",
                 "matrix_updates")
"""The paths' counters that describe the steps' solves (a preparation's are not counted)."""

CALIBRATION_OBSERVATION = (0.0, 20.0, 0.0, 40.0, 20.0, 0.0)
"""``(t, v, a, gap, v_l, a_l)`` of the QP the interior point's iteration cost is measured on."""


class _Solved(NamedTuple):
    """A step's solve and the step data its :class:`Plan` takes (built from it on demand)."""

    solution: Solution
    v_l: FloatArray
    a_l: FloatArray
    t: FloatArray
    h: FloatArray
    t0: float
    t_rem: float
    leader: bool
    headway_params: tuple[float, float, float, float]


def _command(jerk: float, mode: str, ok: bool, info: dict[str, Any]) -> Command:
    """``Command(jerk=jerk, mode=mode, solver_ok=ok, fallback=not ok, info=info)``, built directly.

    The frozen dataclass's generated ``__init__`` sets each field through
    ``object.__setattr__`` and then checks that exactly one of jerk and accel is set
    (here always jerk): ~1 us of a ~25 us step, measured on the 2-core test machine.
    The result is the same frozen ``Command``.
    """
    cmd = object.__new__(Command)
    d = cmd.__dict__  # (item by item: ~0.2 us less than update() with keywords)
    d["jerk"] = jerk
    d["accel"] = None
    d["mode"] = mode
    d["solver_ok"] = ok
    d["fallback"] = not ok
    d["info"] = info
    return cmd


def resolve_solver(name: str) -> tuple[str, str]:
    """Map ``config.solver`` to (backend kind ``"ipm"``, ``"osqp"`` or ``"qpsolvers"``, qpsolvers name)."""
    import qpsolvers

    if name == "ipm":
        return "ipm", "ipm"
    avail = list(qpsolvers.available_solvers)
    if name == "osqp":
        try:
            import osqp  # noqa: F401
        except ImportError:  # pragma: no cover - osqp is a dependency
            raise ParameterError(
                f"controller.solver = 'osqp' is not installed (available via qpsolvers: {avail})"
            ) from None
        return "osqp", "osqp"
    qp_name = "osqp" if name == "osqp-qpsolvers" else name
    if qp_name not in avail:
        raise ParameterError(
            f"controller.solver = {name!r} unknown or not installed "
            f"(allowed: 'ipm', 'osqp', 'osqp-qpsolvers' or one of qpsolvers.available_solvers = {avail})"
        )
    return "qpsolvers", qp_name


class MpcQpController(Controller):
    """Receding-horizon minimum-jerk ACC solved as a sparse QP.

    Parameters
    ----------
    config : ControllerConfig
        ``config.solver`` is ``"ipm"`` (the banded interior point, the default),
        ``"osqp"`` (OSQP used directly, set up once) or a
        :data:`qpsolvers.available_solvers` name (``"clarabel"``, ``"daqp"``,
        ``"proxqp"``, ...); ``"osqp-qpsolvers"`` is OSQP through qpsolvers.
        ``config.options``: :class:`~mpc_acc.controllers.mpc_qp.options.MpcQpOptions`.

    Raises
    ------
    ParameterError
        If the solver is unknown or not installed, or an option is invalid.

    Attributes
    ----------
    options : MpcQpOptions
        The validated options.
    failures : int
        Steps on which the solver failed (status, exception, non-finite).
    deadline_misses : int
        Steps whose solve could not end within the time budget (``step_budget``).
    prepared : int
        Steps prepared ahead of their observation (``prepare``): the next step by
        :meth:`idle`, the first by :meth:`reset`; their solves are not in the
        paths' counters.
    prepare_failures : int
        Preparations that found no answer (the next step then starts from the last one).
    fallbacks : int
        Steps whose command came from a fallback.
    paths : dict of str to SolvePath
        The solve paths in the chain, in order (``"parametric"``, ``"closed_form"``,
        ``"banded"``, ``"banded_soft"``, ``"cached_kkt"``, ``"osqp"``, or ``"qpsolvers"``).
    """

    name = "mpc-qp"
    Options: ClassVar[type[MpcQpOptions]] = MpcQpOptions
    _last_solved: _Solved | Steady | None
    _last_built: Plan | None

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self.failures = 0
        self.fallbacks = 0
        self.deadline_misses = 0
        o = self.options = MpcQpOptions.from_mapping(config.options, owner=self.name)
        backend, qp_name = resolve_solver(config.solver)
        lim = config.limits
        tg = float(lim.time_gap)
        # The planned time gap: the profile's plus a margin, so that the soft constraint's
        # few-centimetre sloppiness (and the replanning drift) never breaches the profile.
        # A profile without a time gap ("none") gets no margin either.
        tg_plan = tg + o.time_gap_margin if tg > 0.0 else 0.0
        self._N = config.horizon
        self._jl_const = lim.jerk_is_constant
        self._jl0 = float(lim.jerk_values[0])
        self._hw = Headway.from_config(config)
        self._layout = QpLayout(config.horizon, tg_plan)
        self._nx, self._iu = 3 * (config.horizon + 1), self._layout.iu  # the states' and jerks' offsets in z
        direct = backend in ("ipm", "osqp")  # the exact direct paths, then the last resort
        self._data = StepData(self._layout, config, o, tg_plan, fast_path=o.fast_path and direct)
        self._memory = SolutionMemory(self._layout, o.miss_gap, o.miss_accel)
        self.paths: dict[str, SolvePath] = {}
        parametric: ParametricPath | None = None
        if direct:
            banded = BandedPath(self._data, self._memory, o.banded_iter, compiled=o.ipm_compiled)
            # A speed-dependent jerk limit moves the jerk bounds every step: no map then.
            if o.banded and o.parametric and self._jl_const:
                parametric = self.paths["parametric"] = ParametricPath(self._data, self._memory, banded,
                                                                        o.leader_accel_time, o.ipm_compiled)
            # A typical QP to compile or load the kernels on now, not in the loop's first steps.
            typical = self._typical_step(config, o, tg_plan) if o.fast_path or o.banded else None
            if o.fast_path and typical is not None:
                closed = self.paths["closed_form"] = ClosedFormPath(self._data, self._memory, compiled=o.ipm_compiled)
                closed.warm_up(typical)
            if o.banded and typical is not None:
                self.paths["banded"] = banded
                banded.warm_up(typical)
                if o.banded_soft:
                    soft_path = BandedSoftPath(self._data, self._memory, o.banded_iter, banded,
                                               compiled=o.ipm_compiled)
                    soft_path.warm_up(typical)
                    self.paths["banded_soft"] = soft_path
            kkt = CachedKktPath(self._data, self._memory) if o.kkt_cache else None
            if kkt is not None:
                self.paths["cached_kkt"] = kkt
            if backend == "ipm":
                soft = self.paths.get("banded_soft")
                backup = OsqpPath(self._data, self._memory, o, None, banded if o.banded else None) \
                    if o.ipm_backup else None
                self.paths["ipm"] = IpmPath(self._data, self._memory, o.ipm_max_iter,
                                            calibration=self._calibration_step(config, o, tg_plan),
                                            polish=soft if o.ipm_polish and isinstance(soft, BandedSoftPath) else None,
                                            backup=backup, compiled=o.ipm_compiled,
                                            riccati=o.ipm_riccati, certify=o.ipm_certify,
                                            centre=o.ipm_warm_centre, warm_up=typical)
            else:
                self.paths["osqp"] = OsqpPath(self._data, self._memory, o, kkt, banded if o.banded else None)
        else:
            self.paths["qpsolvers"] = QpSolversPath(self._data, self._memory, qp_name)
        self._chain = SolveChain(list(self.paths.values()), parametric)
        # The parametric step at the plain horizon in one pass (the same answers: lane.py).
        lane = SteadyLane(self._data, parametric) if parametric is not None and o.steady_lane \
            else None
        self._lane = lane if lane is not None and lane.enabled else None
        # clip_jerk's acceleration limits and dt (an infinite limit: no bound, as clip_jerk's isfinite test).
        self._clip_limits = (lim.a_min if math.isfinite(lim.a_min) else -math.inf,
                             lim.a_max if math.isfinite(lim.a_max) else math.inf, float(config.dt))
        self._jl_finite = math.isfinite(self._jl0)
        # The solve chain's share of the step budget (none without a budget, or for a qpsolvers backend).
        self._solve_budget = SOLVE_SHARE * o.step_budget * config.dt if direct and o.step_budget > 0.0 else math.inf
        self._counters = [(path, name) for path in self.paths.values() for name in PATH_COUNTERS
                          if hasattr(path, name)]
        self.prepared = 0
        self.prepare_failures = 0
        self._leader = LeaderMemory(o.hold_steps, config.detection_range, config.dt)
        self._engagement = Engagement(config.p, o.t_arrival_max, o.reengage_dv, replan=config.arrival == "replan",
                                      remaining="arrival")
        self.reset_state()

    def _calibration_step(self, config: ControllerConfig, o: MpcQpOptions, tg_plan: float) -> StepData | None:
        """A typical QP of this controller (steady following at 20 m/s), to time the interior point on.

        A StepData of its own, so that the controller's caches are untouched. None without a
        time budget (nothing to calibrate).
        """
        if o.step_budget <= 0.0:
            return None
        return self._typical_step(config, o, tg_plan)

    def _typical_step(self, config: ControllerConfig, o: MpcQpOptions, tg_plan: float) -> StepData:
        """The QP of :data:`CALIBRATION_OBSERVATION`, built to its matrices in a StepData of its own."""
        cal = StepData(self._layout, config, o, tg_plan, fast_path=False)
        t, v, a, gap, v_l, a_l = CALIBRATION_OBSERVATION
        cal.begin(t, v, a, gap, v_l, a_l, True, 0.0, config.v_set, None)
        cal.advance(Stage.MATRICES)
        return cal

    # -------------------------------------------------------------- read-only views

    @property
    def layout(self) -> QpLayout:
        """The QP's variables, row blocks and sparsity."""
        return self._layout

    @property
    def data(self) -> StepData:
        """The QP of the last planned step (bounds, target, P and A values)."""
        return self._data

    @property
    def last_plan(self) -> Plan | None:
        """The newest successful plan of :meth:`step` (None before the first)."""
        return self._last_plan()

    def _last_plan(self) -> Plan | None:
        """The last step's plan, built from its solve on first use (most steps only need its first jerk)."""
        built = self._last_built
        if built is None and self._last_solved is not None:
            built = self._last_built = self._plan_from(self._last_solved)
        return built

    @property
    def parametric_maps(self) -> tuple[ParametricMap, ...]:
        """The parametric maps kept, the most recent last (empty without the parametric path)."""
        pm = self.paths.get("parametric")
        return tuple(pm.maps) if isinstance(pm, ParametricPath) else ()

    @property
    def active_bounds(self) -> ActiveSet | None:
        """Active lower and upper bound rows of the last solution, when a direct path found it."""
        return self._memory.active

    @property
    def last_dual(self) -> np.ndarray | None:
        """The dual of the last solution (OSQP's convention, ``P x + q + A'y = 0``), None before the first."""
        return self._memory.dual

    def _hits(self, name: str) -> int:
        path = self.paths.get(name)
        return path.hits if path is not None else 0

    @property
    def closed_form_hits(self) -> int:
        """Plans given by the closed-form path (no solver call)."""
        return self._hits("closed_form")

    @property
    def param_hits(self) -> int:
        """Solves answered by the parametric form of a recurring banded solve."""
        return self._hits("parametric")

    @property
    def banded_hits(self) -> int:
        """Solves answered by the banded KKT solve."""
        return self._hits("banded")

    @property
    def banded_soft_hits(self) -> int:
        """Solves answered by the banded KKT solve with soft rows."""
        return self._hits("banded_soft")

    @property
    def ipm_certified(self) -> int:
        """Steps answered by a prepared interior-point answer that passed the stopping test (``ipm_certify``)."""
        path = self.paths.get("ipm")
        return int(getattr(path, "certified", 0))

    @property
    def kkt_hits(self) -> int:
        """Solves answered by the cached KKT factorisation."""
        return self._hits("cached_kkt")

    # -------------------------------------------------------------- interface

    def reset_state(self) -> None:
        """Forget the approach, the last plan and the held leader (the solver's warm start stays)."""
        self._engagement.reset()
        # The last successful step's solve (_Solved) and its Plan, built only when asked for.
        self._last_solved = None
        self._last_built = None
        self._last_plan_step = 0
        self._step_no = 0
        self._leader.reset()
        # What idle() predicts the next observation from: (t, v, a, gap, v_l, a_l, leader, v_set, jerk).
        self._next: tuple[float, float, float, float, float, float, bool, float, float] | None = None

    def reset(self, obs: Observation) -> None:
        """Start a new run from the first observation (counters start again at zero).

        With ``prepare`` the first observation's QP is solved here, as :meth:`idle`
        prepares the later steps (see :meth:`_prepare_first`).
        """
        self.reset_state()
        self._leader.reset(obs)
        self._memory.predicted = None  # (a prediction of the last run's)
        self._memory.ahead_at = math.nan
        self.failures = 0
        self.fallbacks = 0
        self.deadline_misses = 0
        self.prepared = 0
        self.prepare_failures = 0
        if self.options.prepare:
            self._prepare_first(obs)

    def _prepare_first(self, obs: Observation) -> None:
        """Solve the first observation's QP before the first step, as :meth:`idle` prepares the others.

        The first step then finds its grid, matrices and factorisations built and its
        answer as its warm start, instead of building them cold within its time (the
        longest step of most runs otherwise). It still solves its own QP. Only a plain
        observation (finite follower state; a leader with a finite gap and state, or
        none) is prepared; the first step of any other starts cold as before.
        """
        if not (math.isfinite(obs.v) and math.isfinite(obs.a)):
            return
        if obs.has_leader:
            if obs.gap > self.config.detection_range:
                leader, gap, v_l, a_l, t_rem = False, math.inf, 0.0, 0.0, 0.0
            else:
                leader, gap, v_l, a_l = True, obs.gap, obs.v_l, obs.a_l
                t_rem = self._engagement.peek(obs.t, obs.v - v_l, gap - self._hw(v_l, v_l))
        elif obs.gap == math.inf:
            leader, gap, v_l, a_l, t_rem = False, math.inf, 0.0, 0.0, 0.0
        else:
            return
        self._solve_ahead(obs.t, obs.v, obs.a, gap, v_l, a_l, leader, t_rem, self.config.v_set)
        self._chain.learn(eager=self.options.prepare_maps)

    def _reaching_time(self, v: float, gap: float, v_l: float) -> float:
        """``p L / dv`` capped at ``t_arrival_max``, or 0 when undefined (dv <= 0 or L <= 0)."""
        return reaching_time(v - v_l, gap - self._hw(v_l, v_l), self.config.p, self.options.t_arrival_max)

    def plan(self, obs: Observation, t_rem: float | None = None) -> Plan:
        """Build and solve the open-loop QP for one observation.

        Does not change the controller's closed-loop state (approach, last
        plan, counters); only the solver's warm start is affected.

        Parameters
        ----------
        obs : Observation
            The observation; a leader beyond ``detection_range`` or with a
            non-finite gap means free cruise.
        t_rem : float, optional
            Remaining time to arrival [s]; by default ``p L / dv`` as at
            engagement (0 when no reaching time exists).

        Returns
        -------
        Plan
        """
        leader = obs.has_leader and obs.gap <= self.config.detection_range
        if leader and t_rem is None:
            t_rem = self._reaching_time(obs.v, obs.gap, obs.v_l)
        return self._plan(obs.t, obs.v, obs.a, obs.gap, obs.v_l, obs.a_l, leader, t_rem or 0.0,
                          self.config.v_set, None)

    def idle(self, sent: Command | None = None) -> None:
        """Between steps: learn from the last step and prepare the next one.

        Builds the parametric map the last step's banded answer teaches (a banded
        solve of nine right-hand sides, 0.2-0.5 ms at N = 50, on a few % of the
        steps); without the call the next step builds it first. With ``prepare`` it
        then solves the QP of the next observation as the planning model predicts
        it, under the jerk of ``sent`` (the command that went out; this
        controller's own when None or not a jerk), with the step's time budget
        (an interior-point answer followed by the exact solve of the set it shows),
        and learns from that answer too: the next step starts from it. Each step
        still accepts only its own QP's optimum, so the plans are the QP's optima
        with or without the call.

        Parameters
        ----------
        sent : Command, optional
            The command that went out (the safety shield may have replaced this
            controller's).
        """
        self._chain.learn()
        nxt, self._next = self._next, None
        if nxt is not None and self.options.prepare:
            self._prepare(nxt, sent)
            self._chain.learn(eager=self.options.prepare_maps)

    def _prepare(self, nxt: tuple[float, float, float, float, float, float, bool, float, float],
                 sent: Command | None) -> None:
        """Solve the QP of the predicted next observation (the paths' counters left as they were)."""
        t, v, a, gap, v_l, a_l, leader, v_set, jerk = nxt
        if sent is not None and sent.jerk is not None and math.isfinite(sent.jerk):
            jerk = sent.jerk
        dt = self.config.dt
        t1 = t + dt
        # The first stage of the plan: the exact zero-order hold of the triple integrator.
        v1 = v + a * dt + 0.5 * jerk * dt * dt
        a1 = a + jerk * dt
        dx = v * dt + 0.5 * a * dt * dt + jerk * dt**3 / 6.0
        if v1 < 0.0:  # the plant stops inside the step and holds
            v1, a1, dx = 0.0, max(a1, 0.0), max(dx, 0.0)
        t_rem = 0.0
        self._memory.predicted = None
        if leader:
            dx_l, v_l1, a_l1 = leader_state(v_l, a_l, dt, self.options.leader_accel_time)
            gap, v_l, a_l = gap + dx_l - dx, v_l1, a_l1
            t_rem = self._engagement.peek(t1, v1 - v_l, gap - self._hw(v_l, v_l))
            self._memory.predicted = (t1, gap, a_l)
        self._solve_ahead(t1, v1, a1, gap, v_l, a_l, leader, t_rem, v_set)

    def _solve_ahead(self, t1: float, v1: float, a1: float, gap: float, v_l: float, a_l: float, leader: bool,
                     t_rem: float, v_set: float) -> None:
        """Solve the QP of an observation still to come (the paths' counters left as they were)."""
        self._memory.hard_at = math.nan
        if self._lane is not None and leader:
            # The steady lane first, uncounted (it writes nothing when it refuses): the parametric
            # answer, a map's, leaves nothing to polish.
            try:
                steady = self._steady(t1, v1, a1, gap, v_l, a_l, t_rem, v_set, count=False)
            except Exception:  # (as below: the next step solves its own QP anyway)
                self._lane.refused_key = None
                self.prepare_failures += 1
                return
            if steady is not None:
                self._memory.ahead_at = t1
                self.prepared += 1
                return
        prev = self._last_plan() if self._data.needs_prev else None
        kept = [(path, name, getattr(path, name)) for path, name in self._counters]
        self._data.deadline = time.perf_counter() + self._solve_budget
        try:
            lane = self._lane
            searched = lane.refused_key if lane is not None and leader else None
            sol = self._solve(t1, v1, a1, gap, v_l, a_l, leader, t_rem, v_set, prev, searched).solution
            ok = sol.ok
            if ok:
                self._memory.ahead_at = t1  # (not before: the step's own search is capped after it)
            soft = self.paths.get("banded_soft")
            if ok and sol.status is _IPM and isinstance(soft, BandedSoftPath):
                # The interior point's answer is the optimum to its tolerance; the exact solve of
                # the active set its dual shows, when it passes the certificate within
                # PREPARE_POLISH_TRIES candidates, leaves that set for the next step's soft path.
                # When it does not, the next step's banded paths would fail as theirs did here:
                # it goes to the interior point (hard_at), warm from this answer.
                mem = self._memory
                dual = mem.dual
                pol = soft.polish(self._data, dual, budget=PREPARE_POLISH_TRIES) if dual is not None else None
                if pol is not None and mem.active is not None:
                    mem.soft_active = None  # no soft row in the set: the (cheaper) banded path's guess
                if pol is None:
                    mem.hard_at = t1
        except Exception:  # the next step solves its own QP anyway: only the guess is lost
            ok = False
        finally:
            self._data.deadline = math.inf
            for path, name, value in kept:
                setattr(path, name, value)
        if ok:
            self.prepared += 1
        else:
            self.prepare_failures += 1

    def _steady(self, t: float, v0: float, a0: float, gap: float, v_l: float, a_l: float, t_rem: float,
                v_set: float, count: bool = True) -> Steady | None:
        """The steady lane's answer for a step with a leader (None: the solve chain's turn, nothing written)."""
        chain = self._chain
        if chain.pending is not None:
            chain.learn()  # (as _solve does first)
        return self._lane.try_step(t, v0, a0, gap, v_l, a_l, t_rem, v_set, count)  # type: ignore[union-attr]

    def _plan(self, t0: float, v0: float, a0: float, gap0: float, v_l: float, a_l: float,
              leader: bool, t_rem: float, v_set: float, prev: Plan | None) -> Plan:
        return self._plan_from(self._solve(t0, v0, a0, gap0, v_l, a_l, leader, t_rem, v_set, prev))

    def _solve(self, t0: float, v0: float, a0: float, gap0: float, v_l: float, a_l: float,
               leader: bool, t_rem: float, v_set: float, prev: Plan | None,
               searched: tuple[float, int, float, int, float] | None = None) -> _Solved:
        """Solve the step's QP: what its :class:`Plan` is made of (:meth:`_plan_from`).

        ``searched``: the steady lane's ``refused_key`` for these data (:meth:`SolveChain.solve`).
        """
        step = self._data
        self._chain.learn()  # a lesson of the last step that no idle() took: before the data change
        step.begin(t0, v0, a0, gap0, v_l, a_l, leader, t_rem, v_set, prev)
        sol = self._chain.solve(step, searched)
        vl, al = sol.v_l, sol.a_l
        if vl is None or al is None:  # (a path gives both or neither)
            vl, al = step.vl, step.al
        return _Solved(sol, vl, al, step.tk, step.hs, step.t0, step.t_rem, leader, step.headway_params)

    def _plan_from(self, solved: _Solved | Steady) -> Plan:
        """The plan of a solve (views of its arrays; NaN without a solution)."""
        if isinstance(solved, Steady):  # the lane's answer: the parametric path's Solution, built now
            zs, vls, als = solved.pm.plan(solved.out)
            solved = _Solved(Solution(_PARAMETRIC, True, zs, vls, als, 0, solved.solve_time_s), vls, als,
                             solved.tk, solved.hs, solved.t0, 0.0, True, self._data.headway_params)
        sol, vl, al, tk, hs, t0, t_rem, leader, headway_params = solved
        N, z = self._N, sol.z
        if z is not None:
            nx, iu = self._nx, self._iu
            gap, v, a, jerk = z[0:nx:3], z[1:nx:3], z[2:nx:3], z[iu:iu + N]
        else:
            nanv = np.full(N + 1, np.nan)
            gap, v, a, jerk = nanv, nanv, nanv, np.full(N, np.nan)
        return Plan.fast(
            t=tk, gap=gap, v=v, a=a, jerk=jerk, v_l=vl, a_l=al, h=hs, t0=t0,
            t_rem=t_rem, mode="follow" if leader else "cruise", status=sol.status, ok=sol.ok,
            iterations=sol.iterations, solve_time_s=sol.solve_time_s, headway_params=headway_params,
        )

    # ------------------------------------------------------------------ step

    def step(self, obs: Observation) -> Command:
        """The jerk for the step starting at ``obs.t`` (never NaN, never raises for a solver problem)."""
        t_start = time.perf_counter()
        cfg = self.config
        self._step_no += 1
        mem = self._leader
        kind, gap, v_l, a_l = mem.observe(obs)
        leader = kind is _LEADER or kind is _HELD
        v0 = obs.v if math.isfinite(obs.v) else None
        a0 = obs.a if math.isfinite(obs.a) else None

        eng = self._engagement
        if not leader:
            eng.reset()
            t_rem = 0.0
        elif v0 is not None:
            # Fixed arrival: engage only on a clear approach (dv > reengage_dv, L > 0), first or
            # after an arrival: tiny residuals in steady following would otherwise start p L / dv
            # approaches capped at t_arrival_max (measured on cut_in: a 60 s shrinking-horizon
            # "approach" for a 1 m gap error), during which P and A change every step; the stage
            # weights regulate such residuals anyway.
            t_rem = eng.update(obs.t, v0 - v_l, gap - self._hw(v_l, v_l))
        else:
            t_rem = eng.time_left(obs.t)
        lost = mem.lost_speed
        v_set = cfg.v_set if kind is not _LOST or lost is None else min(cfg.v_set, lost)

        info: dict[str, Any]
        lane = self._lane
        if lane is not None and leader and v0 is not None and a0 is not None:
            chain = self._chain  # (_steady, inline)
            try:  # (free unless it raises: then the general path below solves, and reports its error)
                if chain.pending is not None:
                    chain.learn()
                steady = lane.try_step(obs.t, v0, a0, gap, v_l, a_l, t_rem, v_set)
            except Exception:
                steady = lane.refused_key = None
            if steady is not None:
                # The general path's success below, for the parametric answer (a leader, no arrival ahead).
                t_arr = eng.t_arrival
                info = {"t_arrival": t_arr if t_arr is not None else math.nan, "t_rem": t_rem, "leader": kind,
                        "solve_time_s": steady.solve_time_s, "status": _PARAMETRIC, "iterations": 0,
                        "h": self._data.h, "mode": "follow"}
                self._last_solved, self._last_built, self._last_plan_step = steady, None, self._step_no
                # clip_jerk(jerk, a0, jl0, cfg) with its limits' constants (a constant jerk limit), inline.
                jerk = steady.out.item(steady.pm.n_check + self._iu)  # (a Python float)
                if not math.isfinite(jerk):
                    jerk = 0.0
                a_lo, a_hi, dt = self._clip_limits
                lo = (a_lo - a0) / dt
                hi = (a_hi - a0) / dt
                if lo > jerk:
                    jerk = lo
                if hi < jerk:
                    jerk = hi
                jl = self._jl0
                if self._jl_finite:
                    if -jl > jerk:
                        jerk = -jl
                    if jl < jerk:
                        jerk = jl
                self._next = (obs.t, v0, a0, gap, v_l, a_l, True, v_set, jerk)
                return _command(jerk, "follow", True, info)

        solved: _Solved | None = None
        err = ""
        if v0 is None or a0 is None:
            err = "non-finite follower state"
        else:
            prev = self._last_plan() if self._data.needs_prev else None
            self._data.deadline = t_start + self._solve_budget
            try:
                solved = self._solve(obs.t, v0, a0, gap, v_l, a_l, leader, t_rem, v_set, prev,
                                     lane.refused_key if lane is not None and leader else None)
            except Exception as exc:  # a solver problem must never escape step()
                err = f"{type(exc).__name__}: {exc}"
                solved = None
            finally:
                self._data.deadline = math.inf  # plan() and other callers have no budget
        a_now = a0 if a0 is not None else 0.0
        v_now = v0 if v0 is not None else 0.0
        t_arr = eng.t_arrival if (leader and eng.t_arrival is not None) else math.nan
        sol = solved.solution if solved is not None else None
        if sol is not None:
            info = {"t_arrival": t_arr, "t_rem": t_rem, "leader": kind, "solve_time_s": sol.solve_time_s,
                    "status": sol.status, "iterations": sol.iterations, "h": self._data.h}
        else:
            info = {"t_arrival": t_arr, "t_rem": t_rem, "leader": kind, "solve_time_s": 0.0, "status": err,
                    "iterations": None, "h": math.nan}

        if sol is not None and sol.ok:
            # The plan itself is built only when asked for (last_plan, a fallback, a speed-dependent
            # jerk limit): most steps need only its first jerk, z[iu] (the plan's jerk[0]).
            self._last_solved, self._last_built, self._last_plan_step = solved, None, self._step_no
            mode = "follow" if leader else "cruise"
            info["mode"] = mode
            jl = self._jl0 if self._jl_const else cfg.limits.jerk_limit_at(max(v_now, 0.0))  # (_clip, inline)
            jerk = clip_jerk(float(sol.z[self._iu]), a_now, jl, cfg)  # type: ignore[index]
            self._next = (obs.t, v_now, a_now, gap, v_l, a_l, leader, v_set, jerk)  # a plan: v, a finite
            return _command(jerk, mode, True, info)

        if sol is not None and sol.status == _DEADLINE:
            self.deadline_misses += 1  # in time, but no optimum: not a solver failure
        else:
            self.failures += 1
        self.fallbacks += 1
        jerk = self._clip(self._fallback(obs.t, v_now, a_now, gap if leader else math.inf, v_l), v_now, a_now)
        info["mode"] = "fallback"
        self._next = (obs.t, v_now, a_now, gap, v_l, a_l, leader, v_set, jerk) if v0 is not None and a0 is not None \
            else None
        return _command(jerk, "fallback", False, info)

    def _fallback(self, t: float, v: float, a: float, gap: float, v_l: float) -> float:
        """Previous plan shifted, else the bounded braking law."""
        prev = self._last_plan()
        if prev is not None and prev.ok and self._step_no - self._last_plan_step < self._N:
            idx = int(np.searchsorted(prev.t, t - prev.t0 + 1e-9, side="right")) - 1
            if 0 <= idx < self._N and math.isfinite(float(prev.jerk[idx])):
                return float(prev.jerk[idx])
        jl = self._jl0 if self._jl_const else self.config.limits.jerk_limit_at(v)
        return braking_jerk(v, a, gap, v_l, jl, self.config)

    def _clip(self, jerk: float, v: float, a: float) -> float:
        """Clip to the accelerations reachable in one step, then to the jerk limit."""
        jl = self._jl0 if self._jl_const else self.config.limits.jerk_limit_at(max(v, 0.0))
        return clip_jerk(jerk, a, jl, self.config)
