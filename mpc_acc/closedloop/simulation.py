"""The closed loop: leader, sensor, controller and follower plant, stepped at ``dt``.

::

    result = simulate(load_scenario("leader_brake"))
    result.metrics["min_gap"]

Each step reads as: the sensor observes, the controller commands, the plant
applies the command::

    obs = sensor.observe(t, plant.state, plant.commanded_accel)
    cmd = ctrl.step(sensor.report(obs))
    plant.apply(cmd, dt)

The ``accel_cmd`` column is what the plant received: its commanded
acceleration at the end of each step (:attr:`Follower.commanded_accel
<mpc_acc.closedloop.plant.Follower.commanded_accel>` before the step plus
jerk times ``dt``; the held value for an acceleration command).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from mpc_acc.closedloop.faults import SensorFaults
from mpc_acc.closedloop.heap import frozen_heap
from mpc_acc.closedloop.metrics import STEP_BUDGET_FRACTION, compute_metrics, solver_stats
from mpc_acc.closedloop.plant import Follower, FollowerState
from mpc_acc.closedloop.result import SimResult, proper_headway
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.sensor import Sensor
from mpc_acc.controllers import Controller, Observation, make_controller
from mpc_acc.errors import ParameterError, RunError

__all__ = ["SimResult", "simulate"]


def _step_budget(value: object, dt: float) -> float | None:
    """The step budget [s] that ``simulate(step_budget_s=value)`` means (checked before the run, not after it)."""
    if value is None:
        return None
    if isinstance(value, str) and value == "default":
        return STEP_BUDGET_FRACTION * dt
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise ParameterError(f"step_budget_s = {value!r} out of range (allowed: finite > 0, 'default' or None)")
    return float(value)


def _check_finite(t: float, state: FollowerState, obs: Observation) -> None:
    """Raise :class:`RunError` when the leader's or the follower's true state is not finite.

    A run on such a state has no meaning (a NaN gap is never <= 0, so not even a
    collision could be seen) and must not be reported as one.
    """
    leader = (obs.gap, obs.v_l, obs.a_l)
    follower = (state.x, state.v, state.a)
    if all(map(math.isfinite, leader + follower)):
        return
    who, (a, b, c), names = (
        ("leader", leader, ("gap", "speed", "accel")) if not all(map(math.isfinite, leader))
        else ("follower", follower, ("x", "speed", "accel")))
    raise RunError(f"the {who}'s state is not finite at t = {t:g} s ({names[0]} {a}, {names[1]} {b}, "
                   f"{names[2]} {c}): the run stops; check the {who}'s parameters")


def simulate(
    scenario: Scenario,
    controller: Controller | str | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    faults: SensorFaults | None = None,
    step_budget_s: float | Literal["default"] | None = "default",
) -> SimResult:
    """Run ``scenario`` in closed loop.

    Parameters
    ----------
    scenario : Scenario
        The run.
    controller : Controller or str, optional
        A controller instance or registry name (default: the scenario's).
    progress : callable, optional
        Called as ``progress(step, steps)``.
    faults : SensorFaults, optional
        Sensor faults injected into the controller's observations
        (:mod:`mpc_acc.closedloop.faults`); the recorded gap and the collision
        check stay true.  None by default.
    step_budget_s : float, "default" or None, optional
        Time budget of one controller step [s], finite and > 0: the steps whose
        wall time exceeded it are counted in ``solver["over_budget_steps"]`` and
        ``solver["over_budget_share"]``.  ``"default"``:
        :data:`~mpc_acc.closedloop.metrics.STEP_BUDGET_FRACTION` (20 %) of ``dt``;
        None: no budget (both counts 0).  It only counts: the run is the same.

    Returns
    -------
    SimResult
        The arrays, metrics and solver statistics of the run.

    Raises
    ------
    ParameterError
        If ``step_budget_s`` is not None, ``"default"`` or a finite number > 0.
    RunError
        If the leader's or the follower's true state becomes non-finite.

    Notes
    -----
    A run that ends in a collision includes the colliding sample (gap <= 0,
    jerk NaN, the last command): its metrics show ``min_gap <= 0``; the solver
    statistics count the controller's steps only.
    """
    budget = _step_budget(step_budget_s, scenario.dt)
    if controller is None or isinstance(controller, str):
        name = controller or scenario.controller
        ctrl = make_controller(name, scenario.config_for(name))
    else:
        ctrl = controller
    dt, n = scenario.dt, scenario.steps
    plant = Follower(FollowerState(0.0, scenario.v0, scenario.a0), tau=scenario.lag)
    sensor = Sensor(scenario.leader, scenario.gap0, faults=faults)
    # Python lists, turned into arrays once at the end: appending is cheaper per step than
    # writing into preallocated arrays, and the values are the same float64 either way.
    t_c: list[float] = []
    x_c: list[float] = []
    v_c: list[float] = []
    a_c: list[float] = []
    gap_c: list[float] = []
    xl_c: list[float] = []
    vl_c: list[float] = []
    al_c: list[float] = []
    jerk_c: list[float] = []
    acmd_c: list[float] = []
    st_c: list[float] = []
    idle_c: list[float] = []  # the controller's idle() after each step [s]
    cpu_c: list[float] = []  # the CPU time of each step (this thread's) [s]
    rate_c: list[float] = []  # the realised jerk: largest |a'| of each step while the car moved
    modes: list[str] = []
    leader_faults: dict[str, int] = {}  # steps the controller held or lost the leader
    statuses: dict[str, int] = {}  # solver status of each step, e.g. which path answered mpc-qp
    collision_time: float | None = None
    with frozen_heap():  # no full garbage collection inside a step (see closedloop.heap)
        for k in range(n):
            t = k * dt
            st = plant.state
            u0 = plant.commanded_accel
            obs = sensor.observe(t, st, u0)
            _check_finite(t, st, obs)
            if obs.gap <= 0.0:
                # The colliding sample is part of the run (its gap <= 0 is the run's min_gap); no
                # command follows it, the last one still applies.
                collision_time = t
                for col, val in ((t_c, t), (x_c, st.x), (v_c, st.v), (a_c, st.a), (gap_c, obs.gap),
                                 (xl_c, sensor.leader_x), (vl_c, obs.v_l), (al_c, obs.a_l), (jerk_c, math.nan),
                                 (acmd_c, acmd_c[-1] if acmd_c else st.a), (st_c, 0.0), (rate_c, math.nan)):
                    col.append(val)
                break
            if k == 0:
                ctrl.reset(sensor.detect(obs))  # a run starts with a working sensor: no fault at the reset
            seen = sensor.report(obs)
            c0 = time.thread_time()  # the step's CPU time too: a wall time far above it is the OS's
            t0 = time.perf_counter()
            cmd = ctrl.step(seen)
            elapsed = time.perf_counter() - t0
            cpu_c.append(time.thread_time() - c0)
            plant.apply(cmd, dt)
            # The command is out: the controller's work for later steps (controllers.base.Controller.idle).
            t1 = time.perf_counter()
            ctrl.idle(cmd)
            idle_c.append(time.perf_counter() - t1)
            jerk = cmd.jerk
            if jerk is not None:
                # What the plant received: its commanded acceleration at the end of the step (before
                # the standstill rule resets a negative one); without lag u0 is st.a.
                acmd = u0 + jerk * dt
            else:
                jerk, acmd = math.nan, float(cmd.accel)  # type: ignore[arg-type]
            rate_c.append(plant.accel_rate)
            t_c.append(t)
            x_c.append(st.x)
            v_c.append(st.v)
            a_c.append(st.a)
            gap_c.append(obs.gap)
            xl_c.append(sensor.leader_x)
            vl_c.append(obs.v_l)
            al_c.append(obs.a_l)
            jerk_c.append(jerk)
            acmd_c.append(acmd)
            st_c.append(elapsed)
            modes.append(cmd.mode)
            status = cmd.info.get("status")
            if isinstance(status, str):
                status = str(status)  # a status enum (str-valued) is counted under its plain string
                statuses[status] = statuses.get(status, 0) + 1
            held = cmd.info.get("leader")
            if held in ("held", "lost"):
                leader_faults[held] = leader_faults.get(held, 0) + 1
            if progress is not None:
                progress(k + 1, n)
    cols = {key: np.array(col, dtype=np.float64) for key, col in (
        ("t", t_c), ("x", x_c), ("v", v_c), ("a", a_c), ("gap", gap_c), ("x_l", xl_c), ("v_l", vl_c),
        ("a_l", al_c), ("jerk", jerk_c), ("acmd", acmd_c), ("st", st_c))}
    notes = list(scenario.notes)
    if collision_time is not None:
        notes.append(f"collision at t = {collision_time:.3f} s: the run stopped there")
    metrics = compute_metrics(
        t=cols["t"], v=cols["v"], a=cols["a"], gap=cols["gap"], v_l=cols["v_l"], jerk_cmd=cols["jerk"],
        accel_cmd=cols["acmd"], target_gap=proper_headway(scenario.config, cols["v"], cols["v_l"]),
        collision=collision_time is not None, limits=scenario.limits, dt=dt,
        accel_rate=np.array(rate_c, dtype=np.float64),
    )
    stats = solver_stats(cols["st"][: len(modes)], modes, ctrl, budget,  # the controller's steps
                         idle_time=np.array(idle_c, dtype=np.float64), cpu_time=np.array(cpu_c, dtype=np.float64))
    stats["leader_held_steps"] = leader_faults.get("held", 0)
    stats["leader_lost_steps"] = leader_faults.get("lost", 0)
    stats["statuses"] = dict(sorted(statuses.items()))
    if faults is not None:
        stats["sensor_faults"] = dict(sorted(faults.counts.items()))
    return SimResult(
        scenario=scenario, controller=getattr(ctrl, "name", str(controller)), t=cols["t"], x=cols["x"],
        v=cols["v"], a=cols["a"], gap=cols["gap"], x_l=cols["x_l"], v_l=cols["v_l"], a_l=cols["a_l"],
        jerk_cmd=cols["jerk"], accel_cmd=cols["acmd"], step_time=cols["st"], modes=tuple(modes),
        collision=collision_time is not None, collision_time=collision_time, metrics=metrics, solver=stats,
        notes=tuple(notes),
    )
