"""The mpc-nlp controller: each step plans on the NLP built once, else falls back safely.

The step composes the package's parts with the laws' shared ones: the leader
memory (:class:`~mpc_acc.controllers.common.memory.LeaderMemory`) gives the
leader to plan on, the engagement rule
(:class:`~mpc_acc.controllers.common.engagement.Engagement`) the time left to
the arrival, the step data (:mod:`~mpc_acc.controllers.mpc_nlp.stepdata`)
the parameters, bounds and warm start of the NLP
(:mod:`~mpc_acc.controllers.mpc_nlp.transcription`), solved by IPOPT
(:mod:`~mpc_acc.controllers.mpc_nlp.status`).

Modes
-----
* leader in range (``"leader"`` or ``"held"``): ``"follow"``, the time-scaled
  approach or regulation to the target state.
* no leader (``"free"``): ``"cruise"`` towards ``v_set``; the engagement is reset.
* leader lost (``"lost"``: missing longer than ``hold_steps``, or held beyond
  the detection range): ``"cruise"`` towards ``min(v_set, v)``, so that it
  never speeds up towards a leader it cannot see.

The memory's odometry includes the commanded jerk (``odometer="jerk"``) and
never treats a long observation interval as a restart; the engagement needs
``dv > engage_dv`` also when replanning and drops a pending arrival inside the
target headway. Both are the memory's and the rule's parameters (see their
modules for how mpc-qp differs).

Fallback
--------
A warm-started IPOPT call that fails is retried once cold (counted in
:attr:`MpcNlpController.retries`, not a failure). If that also raises,
reports failure or returns a non-finite point, the command comes from (1) the
previous plan, evaluated one step on, when it is less than ``N`` steps old
and the follower is not inside the target headway, else (2) a bounded braking
law: jerk at the jerk limit towards ``a_min`` when the gap is below the
target headway, towards ``a = 0`` otherwise. Such steps set ``fallback=True``
and ``solver_ok=False`` and are counted in :attr:`MpcNlpController.failures`
and :attr:`MpcNlpController.fallbacks`. :meth:`MpcNlpController.step` never
raises for a solver problem and never returns NaN.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import braking_jerk, clip_jerk
from mpc_acc.controllers.common.engagement import Engagement
from mpc_acc.controllers.common.horizon import reaching_time
from mpc_acc.controllers.common.memory import LeaderMemory, LeaderStatus
from mpc_acc.controllers.mpc_nlp.options import MpcNlpOptions, NlpWeights
from mpc_acc.controllers.mpc_nlp.plan import Plan
from mpc_acc.controllers.mpc_nlp.status import NlpStatus, solve_warm_then_cold
from mpc_acc.controllers.mpc_nlp.stepdata import StepData
from mpc_acc.controllers.mpc_nlp.transcription import NlpTranscription
from mpc_acc.errors import ParameterError

__all__ = ["MpcNlpController"]

FloatArray = npt.NDArray[np.float64]


class MpcNlpController(Controller):
    """Minimum-jerk MPC with the exact Eq. 12 headway (CasADi + IPOPT).

    The NLP is built once; each :meth:`step` sets its parameters (initial
    state, leader prediction, stage lengths, per-stage weights and targets,
    ``v_set``, cruise/follow switch) and warm-starts IPOPT from the previous
    plan re-sampled on the new stage grid. See :mod:`mpc_acc.controllers.mpc_nlp`
    for the formulation and the time-scaled horizon, and this module for the
    modes and the fallback.

    Parameters
    ----------
    config : ControllerConfig
        ``dt``, ``horizon`` (N), limits, Eq. 12 parameters, ``p``, ``v_set``,
        ``detection_range``, ``arrival``; ``config.options`` holds the
        options of :class:`MpcNlpOptions` (unknown keys and values out of
        range raise :class:`~mpc_acc.errors.ParameterError`).

    Attributes
    ----------
    options : MpcNlpOptions
        The validated options.
    failures : int
        Steps on which the solver raised, failed or returned non-finite values.
    fallbacks : int
        Steps whose command came from a fallback.
    deadline_misses : int
        Steps whose solve ran out of the time budget (``step_budget``; not failures).
    retries : int
        Steps on which the warm-started solve failed and the cold retry was needed.
    last_plan : Plan or None
        The newest successful plan.
    """

    name = "mpc-nlp"
    Options: ClassVar[type[MpcNlpOptions]] = MpcNlpOptions

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self.options = MpcNlpOptions.from_mapping(config.options, owner=self.name)
        for name in ("d", "d_l"):
            val = getattr(config, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ParameterError(f"controller.{name} = {val!r} out of range (allowed: > 0 m/s^2)")
        self._nlp = NlpTranscription(config, self.options)
        self._data = StepData(self._nlp, config, self.options)
        o = self.options
        self._leader = LeaderMemory(o.hold_steps, config.detection_range, config.dt, odometer="jerk",
                                    restart_steps=math.inf, beyond_range=LeaderStatus.LOST)
        self._engagement = Engagement(config.p, o.t_arrival_max, o.engage_dv, replan=config.arrival == "replan",
                                      replan_dv=o.engage_dv, drop_inside=True)
        self.reset(Observation(t=0.0, v=0.0, a=0.0, gap=math.inf, v_l=0.0, a_l=0.0))

    @property
    def nlp(self) -> NlpTranscription:
        """The NLP and its IPOPT instances (built once)."""
        return self._nlp

    @property
    def weights(self) -> NlpWeights:
        """The cost weights (from :attr:`options`)."""
        return self.options.weights

    @property
    def t_arrival(self) -> float | None:
        """The planned arrival time of the engaged approach [s], or None."""
        return self._engagement.t_arrival

    # -- public API -------------------------------------------------------------
    def reset(self, obs: Observation) -> None:
        """Forget the previous run: engagement, plans, leader memory, counters."""
        self.failures = 0
        self.fallbacks = 0
        self.deadline_misses = 0
        self.retries = 0
        self.last_plan: Plan | None = None
        self._engagement.reset()
        self._plan_step = 0  # steps since last_plan was made
        self._last_jerk = 0.0  # commanded over the last step (the memory's odometry)
        self._leader.reset()

    def plan(self, obs: Observation, t_rem: float | None = None) -> Plan:
        """Build and solve the open-loop NLP for one observation (cold start).

        Does not change the controller's state. The remaining time to arrival
        is ``t_rem`` when given; otherwise it follows the controller's current
        engagement, or is computed as at engagement (``p L / dv``, 0 when no
        reaching time exists).

        Parameters
        ----------
        obs : Observation
            The observation; a leader beyond ``detection_range``, ``inf`` or NaN
            gives a cruise plan.
        t_rem : float, optional
            Remaining time to the planned arrival [s].

        Returns
        -------
        Plan
        """
        cfg = self.config
        mode = "follow" if obs.has_leader and obs.gap <= cfg.detection_range else "cruise"
        if t_rem is None:
            t_arr = self._engagement.t_arrival
            if mode != "follow":
                t_rem = 0.0
            elif t_arr is not None:
                t_rem = max(t_arr - obs.t, 0.0)
            else:
                L = obs.gap - cfg.headway(obs.v_l, obs.v_l)
                t_rem = reaching_time(obs.v - obs.v_l, L, cfg.p, self.options.t_arrival_max)
        return self._solve(obs, mode, max(float(t_rem), 0.0), self.config.v_set, warm=False)

    def step(self, obs: Observation) -> Command:
        """The jerk to hold over ``[obs.t, obs.t + dt]``; never raises for solver problems.

        With the default stage grid the first stage is exactly one control
        step, so the command is the plan's ``u_0`` (then clipped). With
        ``uniform_stages`` the first stage is ``h = T_h / N > dt``: the stage
        jerks are then the stage means of a smooth optimal jerk, and
        ``jerk_output == "interpolated"`` (default) reads the mean over
        ``[0, dt]`` as ``u_0 + (u_1 - u_0) (dt - h) / (2 h)`` (linear
        interpolation between stage midpoints, O(h^2)); ``"stage"`` holds
        ``u_0``, which applies the jerk of ``h / 2`` later (measured 0.14 m /
        0.031 m/s against the quintic at N = 50, versus 0.002 m / 0.0005 m/s).
        """
        cfg, o = self.config, self.options
        if not (math.isfinite(obs.v) and math.isfinite(obs.a) and math.isfinite(obs.t)):
            # Without the own state nothing can be planned: hold the acceleration. The odometry
            # still moves on; the leader is not classified (no step of the memory's count).
            self._leader.advance(obs, self._last_jerk)
            self.failures += 1
            return self._finish(obs, self._fallback_cmd(obs, None, NlpStatus.OWN_STATE_NOT_FINITE.value))

        leader, gap, v_l, a_l = self._leader.observe(obs, self._last_jerk)
        eng = self._engagement
        v_set = cfg.v_set
        eff = obs  # the observation to plan on
        t_rem = 0.0
        if leader is LeaderStatus.FREE:
            mode = "cruise"
            eng.reset()
        elif leader is LeaderStatus.LOST:
            mode = "cruise"
            eng.reset()
            v_set = min(cfg.v_set, max(obs.v, 0.0))  # cautious: never speed up blind
        else:
            mode = "follow"
            if leader is LeaderStatus.HELD:
                eff = Observation(t=obs.t, v=obs.v, a=obs.a, gap=gap, v_l=v_l, a_l=a_l, a_cmd=obs.a_cmd)
            t_rem = eng.update(obs.t, eff.v - eff.v_l, eff.gap - cfg.headway(eff.v_l, eff.v_l))
        plan = self._solve(eff, mode, t_rem, v_set, warm=self.last_plan is not None)
        if plan.retried:
            self.retries += 1
        info: dict[str, Any] = {
            "solve_time_s": plan.solve_time_s,
            "status": plan.status,
            "iterations": plan.iterations,
            "t_arrival": eng.t_arrival,
            "t_rem": t_rem,
            "h": plan.h,
            "leader": leader.value,
        }
        if not plan.success:
            if plan.status.startswith(NlpStatus.CPU_TIME.value):
                self.deadline_misses += 1  # out of the step's budget: not a solver failure
            else:
                self.failures += 1
            cmd = self._fallback_cmd(eff, info, plan.status)
            return self._finish(obs, cmd)
        self.last_plan = plan
        self._plan_step = 0
        u_plan = float(plan.jerk[0])
        h0 = float(plan.hs[0])
        if o.jerk_output == "interpolated" and plan.jerk.size > 1 and h0 > cfg.dt * (1.0 + 1e-9):
            u_plan += (float(plan.jerk[1]) - u_plan) * (cfg.dt - h0) / (2.0 * h0)
        u = self._clip(u_plan, obs)
        info["plan_jerk"] = float(plan.jerk[0])
        return self._finish(obs, Command(jerk=u, mode=mode, solver_ok=True, fallback=False, info=info))

    # -- internals --------------------------------------------------------------
    def _finish(self, obs: Observation, cmd: Command) -> Command:
        self._last_jerk = float(cmd.jerk) if cmd.jerk is not None else 0.0
        self._plan_step += 1
        return cmd

    def _jerk_limit(self, v: float) -> float:
        return self.config.limits.jerk_limit_at(max(v, 0.0))

    def _clip(self, u: float, obs: Observation) -> float:
        """Clip to what keeps a within limits over one step, then to the jerk limit.

        The jerk limit has the last word: an acceleration outside its limits is
        brought back at the largest admissible jerk.
        """
        a = obs.a if math.isfinite(obs.a) else 0.0
        v = obs.v if math.isfinite(obs.v) else 0.0
        return clip_jerk(u, a, self._jerk_limit(v), self.config)

    def _fallback_cmd(self, obs: Observation, info: dict[str, Any] | None, why: str) -> Command:
        self.fallbacks += 1
        info = dict(info or {})
        info.setdefault("solve_time_s", 0.0)
        info.setdefault("status", why)
        info.setdefault("iterations", -1)
        info.setdefault("t_arrival", self._engagement.t_arrival)
        plan = self.last_plan
        # The previous plan only while the follower is not inside the target headway: a plan
        # made before the leader braked keeps coasting into it (measured on leader_brake:
        # 42 fallback steps at zero jerk, then a collision).
        inside = obs.has_leader and math.isfinite(obs.v) and obs.gap < self.config.headway(obs.v, obs.v_l)
        if plan is not None and self._plan_step < self.config.horizon and math.isfinite(obs.t) and not inside:
            # The previous plan, one step further on (it was made _plan_step steps ago).
            u = plan.state_at(obs.t)[3]
            info["fallback_kind"] = "previous_plan"
        else:
            a = obs.a if math.isfinite(obs.a) else 0.0
            v = obs.v if math.isfinite(obs.v) else 0.0
            # Without a finite jerk limit mpc-nlp's braking law is unbounded (no_limit_jerk = inf;
            # the clip below then bounds it by the reachable accelerations only).
            gap = obs.gap if obs.has_leader else math.inf
            u = braking_jerk(v, a, gap, obs.v_l, self._jerk_limit(v), self.config, no_limit_jerk=math.inf)
            info["fallback_kind"] = "braking_law"
        u = self._clip(u, obs)
        return Command(jerk=u, mode="fallback", solver_ok=False, fallback=True, info=info)

    def _solve(self, obs: Observation, mode: str, t_rem: float, v_set: float, warm: bool) -> Plan:
        """Solve the NLP for one observation; ``warm`` starts from :attr:`last_plan`."""
        nlp, n = self._nlp, self.config.horizon
        nx = nlp.nx
        sp = self._data.params(obs, mode, t_rem, v_set)
        lbx, ubx = self._data.bounds(obs, sp.tk)
        prev = self.last_plan if warm else None
        w0 = self._data.initial_guess(obs, sp.tk, prev)
        args: dict[str, Any] = {"x0": w0, "p": sp.par, "lbx": lbx, "ubx": ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
        mult: dict[str, FloatArray] | None = None
        if prev is not None:
            m = prev.multipliers
            mult = {"lam_x0": m["lam_x"], "lam_g0": m["lam_g"]} if self.options.warm_multipliers else {}
        out = solve_warm_then_cold(nlp.solver_cold, nlp.solver_warm, args, nlp.nw, mult)
        wopt = out.w
        X = wopt[:nx].reshape(n + 1, 3).T if wopt.size >= nx else np.full((3, n + 1), np.nan)
        U = wopt[nx : nx + n] if wopt.size >= nx + n else np.full(n, np.nan)
        headway = nlp.headway(wopt, sp.par) if out.ok else np.full(n + 1, np.nan)
        return Plan(
            t=np.asarray(obs.t + sp.tk, dtype=float),
            gap=sp.x_l - X[0] if mode == "follow" else np.full(n + 1, np.inf),
            v=X[1].copy(),
            a=X[2].copy(),
            jerk=np.asarray(U, dtype=float).copy(),
            x=X[0].copy(),
            x_l=sp.x_l,
            v_l=sp.v_l,
            a_l=sp.a_l,
            headway=headway,
            h=float(sp.hs[-1]),
            hs=sp.hs,
            t_rem=t_rem,
            mode=mode,
            status=out.status,
            success=out.ok,
            iterations=out.iterations,
            solve_time_s=out.elapsed,
            objective=out.objective,
            retried=out.retried,
            multipliers=out.multipliers,
        )
