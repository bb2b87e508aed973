"""The closed loop: leader, follower plant and controller, stepped at ``dt``.

::

    result = simulate(load_scenario("problems/leader_brake.toml"))
    result.metrics["min_gap"]
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.closedloop.metrics import compute_metrics, solver_stats
from mpc_acc.closedloop.plant import Follower, FollowerState
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.controllers import Controller, Observation, make_controller

__all__ = ["SimResult", "simulate"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SimResult:
    """A closed-loop run, sampled at every control step.

    Attributes
    ----------
    scenario : Scenario
        What was run.
    controller : str
        Controller name.
    t, x, v, a : ndarray
        Time [s] and follower position, speed, acceleration at each step start.
    gap, x_l, v_l, a_l : ndarray
        Headway [m] and leader position, speed, acceleration.
    jerk_cmd : ndarray
        Commanded jerk over each step [m/s^3] (``nan`` for acceleration commands).
    accel_cmd : ndarray
        Commanded acceleration: for jerk commands, the acceleration the command
        reaches at the end of the step [m/s^2].
    step_time : ndarray
        Wall time of each controller step [s].
    modes : tuple of str
        Controller mode at each step.
    collision : bool
        Whether the gap reached zero (the run stops there).
    collision_time : float or None
        When it did [s].
    metrics : dict
        Safety and comfort metrics (:func:`mpc_acc.closedloop.metrics.compute_metrics`).
    solver : dict
        Solver statistics (:func:`~mpc_acc.closedloop.metrics.solver_stats`), the held/lost
        leader steps, and ``statuses``: how many steps reported each solver
        status (for mpc-qp the path that answered: ``"solved (closed form)"``,
        ``"solved (parametric KKT)"``, ``"solved (banded KKT)"``,
        ``"solved (cached KKT)"``, ``"solved"`` for OSQP).
    notes : tuple of str
        What the loader repaired, collisions, and similar remarks.
    """

    scenario: Scenario
    controller: str
    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    gap: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    jerk_cmd: FloatArray
    accel_cmd: FloatArray
    step_time: FloatArray
    modes: tuple[str, ...]
    collision: bool
    collision_time: float | None
    metrics: dict[str, Any] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def target_gap(self) -> FloatArray:
        """The proper headway S of Eq. 12 at each step [m]."""
        c = self.scenario.config
        return c.P + c.tau_d * self.v + self.v**2 / (2 * c.d) - self.v_l**2 / (2 * c.d_l)

    def columns(self) -> dict[str, FloatArray]:
        """Named columns for CSV output."""
        return {
            "t_s": self.t, "x_m": self.x, "v_mps": self.v, "a_mps2": self.a, "gap_m": self.gap,
            "target_gap_m": self.target_gap(), "x_leader_m": self.x_l, "v_leader_mps": self.v_l,
            "a_leader_mps2": self.a_l, "jerk_cmd_mps3": np.nan_to_num(self.jerk_cmd),
            "accel_cmd_mps2": self.accel_cmd, "step_time_s": self.step_time,
        }

    def summary(self) -> dict[str, Any]:
        """The JSON object of ``mpc-acc simulate --json``."""
        return {
            "scenario": self.scenario.name, "controller": self.controller, "steps": int(self.t.size),
            "dt": self.scenario.dt, "duration": float(self.t[-1] + self.scenario.dt) if self.t.size else 0.0,
            "collision": self.collision, "collision_time": self.collision_time,
            "metrics": self.metrics, "solver": self.solver, "notes": list(self.notes),
        }


def simulate(
    scenario: Scenario,
    controller: Controller | str | None = None,
    progress: Callable[[int, int], None] | None = None,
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
    """
    if controller is None or isinstance(controller, str):
        name = controller or scenario.controller
        ctrl = make_controller(name, scenario.config_for(name))
    else:
        ctrl = controller
    dt, n = scenario.dt, scenario.steps
    plant = Follower(FollowerState(0.0, scenario.v0, scenario.a0), tau=scenario.lag)
    leader = scenario.leader
    cut_in = getattr(leader, "cut_in", None)
    offset = scenario.gap0
    cols = {k: np.zeros(n) for k in ("t", "x", "v", "a", "gap", "x_l", "v_l", "a_l", "jerk", "acmd", "st")}
    modes: list[str] = []
    sensor_faults: dict[str, int] = {}
    statuses: dict[str, int] = {}  # solver status of each step, e.g. which path answered mpc-qp
    collision_time: float | None = None
    t_prev = -math.inf
    m = 0
    for k in range(n):
        t = k * dt
        xl, vl, al = leader.state(t)
        st = plant.state
        if cut_in is not None:
            jumped = cut_in(t_prev, t)
            if jumped is not None:
                offset += jumped - (offset + xl - st.x)
        gap = offset + xl - st.x
        if gap <= 0.0:
            collision_time = t
            break
        obs = Observation(t=t, v=st.v, a=st.a, gap=gap, v_l=vl, a_l=al)
        if k == 0:
            ctrl.reset(obs)
        t0 = time.perf_counter()
        cmd = ctrl.step(obs)
        elapsed = time.perf_counter() - t0
        if cmd.jerk is not None:
            plant.step_jerk(cmd.jerk, dt)
            jerk, acmd = cmd.jerk, st.a + cmd.jerk * dt
        else:
            acmd = float(cmd.accel)  # type: ignore[arg-type]
            plant.step_accel(acmd, dt)
            jerk = math.nan
        for key, val in (("t", t), ("x", st.x), ("v", st.v), ("a", st.a), ("gap", gap), ("x_l", offset + xl),
                         ("v_l", vl), ("a_l", al), ("jerk", jerk), ("acmd", acmd), ("st", elapsed)):
            cols[key][k] = val
        modes.append(cmd.mode)
        status = cmd.info.get("status")
        if isinstance(status, str):
            statuses[status] = statuses.get(status, 0) + 1
        sensor = cmd.info.get("leader")
        if sensor in ("held", "lost"):
            sensor_faults[sensor] = sensor_faults.get(sensor, 0) + 1
        t_prev = t
        m = k + 1
        if progress is not None:
            progress(m, n)
    cols = {key: arr[:m] for key, arr in cols.items()}
    notes = list(scenario.notes)
    if collision_time is not None:
        notes.append(f"collision at t = {collision_time:.3f} s: the run stopped there")
    res = SimResult(
        scenario=scenario, controller=getattr(ctrl, "name", str(controller)), t=cols["t"], x=cols["x"],
        v=cols["v"], a=cols["a"], gap=cols["gap"], x_l=cols["x_l"], v_l=cols["v_l"], a_l=cols["a_l"],
        jerk_cmd=cols["jerk"], accel_cmd=cols["acmd"], step_time=cols["st"], modes=tuple(modes),
        collision=collision_time is not None, collision_time=collision_time, notes=tuple(notes),
    )
    object.__setattr__(res, "metrics", compute_metrics(res))
    stats = solver_stats(res, ctrl)
    stats["leader_held_steps"] = sensor_faults.get("held", 0)
    stats["leader_lost_steps"] = sensor_faults.get("lost", 0)
    stats["statuses"] = dict(sorted(statuses.items()))
    object.__setattr__(res, "solver", stats)
    return res
