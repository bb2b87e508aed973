"""The co-simulation loop: SUMO moves the traffic, the library drives its own vehicles.

Each step, for every vehicle on the road: the state (the library's plant for
its vehicles, SUMO for the others), the vehicle ahead and the gap from SUMO
(``getLeader`` measures from the follower's front plus its ``minGap``, so the
bumper-to-bumper gap is that plus ``minGap``); then every library controller
steps, its plant (:class:`~mpc_acc.closedloop.plant.Follower`, exact) advances,
and the new position is written back to SUMO::

    setSpeed(id, (odometer at departure + plant x - getDistance(id)) / dt)   # speed mode 0

SUMO's default Euler update moves a vehicle by its speed times the step, so
the vehicle lands where the plant is, to rounding (each step corrects the
previous one's): a lone follower reproduces :func:`~mpc_acc.closedloop.simulation.simulate`
to 1e-11 m.  SUMO's own speed of that vehicle is then the mean speed over the
step (what a SUMO vehicle behind it sees), while the observations of a library
vehicle ahead come from its plant.  A replayed leader (``trace:``) is written
back the same way from its profile.  Why not the alternatives: ``setSpeed`` of
the plant's end speed is the ballistic/trapezoidal update's mistake
(``j dt^3 / 12`` a step off a jerk-driven car), ``setAcceleration`` lasts one
step and SUMO keeps no acceleration for a jerk-commanded car (the bridge
carries it), ``getAcceleration`` is ``(v_k - v_{k-1}) / dt``, one step behind.

Vehicles departing at 0 appear after SUMO's first step; that step is the run's
t = 0.  SUMO's collisions (physical with ``collision_mingap_factor = 0``) are
counted per collider; emergency braking is the shield's emergency mode for the
library's vehicles and braking beyond the vType's ``decel`` for SUMO's.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mpc_acc.closedloop.heap import frozen_heap
from mpc_acc.closedloop.leaders import Leader
from mpc_acc.closedloop.metrics import compute_metrics, solver_stats
from mpc_acc.closedloop.plant import Follower, FollowerState
from mpc_acc.closedloop.result import proper_headway
from mpc_acc.controllers import Controller, make_controller
from mpc_acc.controllers.base import ControllerConfig, Observation
from mpc_acc.errors import InputError
from mpc_acc.sumo.backend import check_loads, connect, require
from mpc_acc.sumo.result import SumoResult, VehicleRun
from mpc_acc.sumo.scenario import SUMO_VTYPE, SumoLayout, SumoScenario

__all__ = ["run_sumo"]

LOOKAHEAD_FACTOR = 2.0
"""``getLeader`` looks this many controller detection ranges ahead (a controller cuts at its own range)."""
_NO_LEADER = (math.inf, math.nan, math.nan)


class _Vehicle:
    """One vehicle's driver (library, trace or SUMO) and its record."""

    def __init__(self, vid: str, vtype: str, label: str, k0: int, min_gap: float, decel: float) -> None:
        self.id, self.vtype, self.label, self.k0 = vid, vtype, label, k0
        self.min_gap, self.decel = min_gap, decel
        self.ctrl: Controller | None = None
        self.plant: Follower | None = None
        self.trace: Leader | None = None
        self.trace_x0 = 0.0
        self.odo0 = 0.0
        self.v = self.a = self.x = 0.0
        self.target = 0.0
        self.road = ""
        self.lane_pos = 0.0
        self.collisions = 0
        self.emergency = 0
        self.statuses: dict[str, int] = {}
        self.rows: list[tuple[float, ...]] = []  # t, x, v, a, gap, v_l, a_l, jerk, acmd, pos
        self.step_time: list[float] = []
        self.modes: list[str] = []

    @property
    def driven(self) -> bool:
        return self.plant is not None or self.trace is not None


class _Loop:
    def __init__(self, sc: SumoScenario, layout: SumoLayout, api: Any, controller: str,
                 config: ControllerConfig) -> None:
        self.sc, self.layout, self.api = sc, layout, api
        self.name, self.config = controller, config
        self.dt = sc.dt
        self.lookahead = LOOKAHEAD_FACTOR * config.detection_range
        self.active: dict[str, _Vehicle] = {}
        self.done: list[_Vehicle] = []
        self.pairs: set[tuple[str, str]] = set()
        self.collision_events = 0
        self.library_collisions = 0
        self.crossings = 0
        self.detector = layout.detector

    def _label(self, vtype: str) -> str:
        if vtype == SUMO_VTYPE and self.sc.road != "files":
            return f"sumo:{self.sc.model}"
        return f"sumo:{vtype}"

    def _add(self, vid: str, k: int) -> None:
        veh_api = self.api.vehicle
        vtype = veh_api.getTypeID(vid)
        veh = _Vehicle(vid, vtype, self._label(vtype), k, veh_api.getMinGap(vid), veh_api.getDecel(vid))
        veh.odo0 = veh_api.getDistance(vid)
        if self.detector is not None and not math.isfinite(self.detector[1]):  # the middle of its edge
            edge = self.detector[0]
            self.detector = (edge, self.api.lane.getLength(f"{edge}_0") / 2.0)
        elif self.detector is None:
            edge = veh_api.getRoadID(vid)
            self.detector = (edge, self.api.lane.getLength(f"{edge}_0") / 2.0)
        trace = self.layout.traces.get(vid)
        if trace is not None:
            veh.trace = trace
            veh.trace_x0 = trace.state(k * self.dt)[0]
            veh.label = f"trace:{getattr(trace, 'name', '') or type(trace).__name__}"
        elif vid in self.sc.controlled or vtype in self.sc.controlled:
            veh.ctrl = make_controller(self.name, self.config)
            veh.label = getattr(veh.ctrl, "name", self.name)
            state = FollowerState(0.0, veh_api.getSpeed(vid), self.layout.initial_accel.get(vid, 0.0))
            veh.plant = Follower(state, tau=self.sc.base.lag)
        if veh.driven:
            veh_api.setSpeedMode(vid, 0)  # no SUMO limit on what the bridge writes
        veh.road, veh.lane_pos = veh_api.getRoadID(vid), veh_api.getLanePosition(vid)
        self.active[vid] = veh

    def _remove(self, vid: str) -> None:
        veh = self.active.pop(vid, None)
        if veh is not None:
            self.done.append(veh)

    def _read_states(self, t: float) -> None:
        veh_api = self.api.vehicle
        for veh in self.active.values():
            if veh.plant is not None:
                st = veh.plant.state
                veh.x, veh.v, veh.a = st.x, st.v, st.a
            elif veh.trace is not None:
                x, veh.v, veh.a = veh.trace.state(t)
                veh.x = x - veh.trace_x0
            else:
                veh.x = veh_api.getDistance(veh.id) - veh.odo0
                veh.v, veh.a = veh_api.getSpeed(veh.id), veh_api.getAcceleration(veh.id)

    def _ahead(self, veh: _Vehicle) -> tuple[float, float, float]:
        veh_api = self.api.vehicle
        found = veh_api.getLeader(veh.id, self.lookahead)
        if not found or not found[0]:  # None (libsumo, no leader) or ("", -1)
            return _NO_LEADER
        lid, dist = found
        gap = dist + veh.min_gap  # getLeader measures from front + minGap
        other = self.active.get(lid)
        if other is not None:
            return gap, other.v, other.a
        return gap, veh_api.getSpeed(lid), veh_api.getAcceleration(lid)

    def _position(self, veh: _Vehicle) -> float:
        off = self.layout.edge_offsets.get(veh.road)
        return veh.x if off is None else off + veh.lane_pos

    def _count_crossing(self, veh: _Vehicle, road: str, pos: float) -> bool:
        edge, point = self.detector if self.detector is not None else ("", 0.0)
        was_before = veh.road == edge and veh.lane_pos < point
        return (was_before and (road != edge or pos >= point)) or (veh.road != edge and road == edge and pos >= point)

    def step(self, k: int) -> tuple[float, float]:
        """One step; returns the controllers' and SUMO's wall time [s]."""
        api, dt, t = self.api, self.dt, k * self.dt
        sim, veh_api = api.simulation, api.vehicle
        for vid in sim.getArrivedIDList():
            self._remove(vid)
        for vid in sim.getDepartedIDList():
            self._add(vid, k)
        self._read_states(t)
        t_ctrl = 0.0
        for veh in self.active.values():
            gap, v_l, a_l = self._ahead(veh)
            jerk, acmd, mode = math.nan, veh.a, "sumo"
            if veh.plant is not None and veh.ctrl is not None:
                obs = Observation(t=t, v=veh.v, a=veh.a, gap=gap, v_l=v_l, a_l=a_l)
                if not veh.rows:
                    veh.ctrl.reset(obs)
                t0 = time.perf_counter()
                cmd = veh.ctrl.step(obs)
                elapsed = time.perf_counter() - t0
                veh.plant.apply(cmd, dt)
                t1 = time.perf_counter()
                veh.ctrl.idle(cmd)  # its work for later steps, the command out (in t_ctrl, not step_time)
                t_ctrl += elapsed + time.perf_counter() - t1
                if cmd.jerk is not None:
                    jerk, acmd = cmd.jerk, veh.a + cmd.jerk * dt
                else:
                    acmd = float(cmd.accel)  # type: ignore[arg-type]
                mode = cmd.mode
                veh.step_time.append(elapsed)
                status = cmd.info.get("status")
                if isinstance(status, str):
                    veh.statuses[str(status)] = veh.statuses.get(str(status), 0) + 1
                veh.target = veh.odo0 + veh.plant.state.x
                veh.emergency += mode == "emergency"
            elif veh.trace is not None:
                veh.target = veh.odo0 + veh.trace.state(t + dt)[0] - veh.trace_x0
                mode = "trace"
            else:
                veh.emergency += -veh.a > veh.decel + 1e-9
            veh.modes.append(mode)
            veh.rows.append((t, veh.x, veh.v, veh.a, gap, v_l, a_l, jerk, acmd, self._position(veh)))
        for veh in self.active.values():
            if veh.driven:
                # a negative speed would hand the vehicle back to SUMO's model: a rounding error
                # below 0 at standstill is 0
                veh_api.setSpeed(veh.id, max((veh.target - veh_api.getDistance(veh.id)) / dt, 0.0))
        t0 = time.perf_counter()
        api.simulationStep()
        t_sim = time.perf_counter() - t0
        warm = t >= self.sc.warmup
        gone = set(sim.getArrivedIDList())
        for veh in self.active.values():
            if veh.id in gone:
                continue
            road, pos = veh_api.getRoadID(veh.id), veh_api.getLanePosition(veh.id)
            if warm and self._count_crossing(veh, road, pos):
                self.crossings += 1
            veh.road, veh.lane_pos = road, pos
        self._collisions()
        return t_ctrl, t_sim

    def _collisions(self) -> None:
        now = {(c.collider, c.victim) for c in self.api.simulation.getCollisions()}
        for collider, _victim in now - self.pairs:  # a new contact; a lasting one counts once
            self.collision_events += 1
            veh = self.active.get(collider)
            if veh is not None:
                veh.collisions += 1
                self.library_collisions += veh.plant is not None
        self.pairs = now

    def finish(self) -> list[VehicleRun]:
        runs = []
        limits = self.sc.base.limits
        for veh in [*self.done, *self.active.values()]:
            if not veh.rows:
                continue
            cols = np.array(veh.rows, dtype=np.float64).T
            t, x, v, a, gap, v_l, a_l, jerk, acmd, pos = cols
            metrics = compute_metrics(t=t, v=v, a=a, gap=gap, v_l=v_l, jerk_cmd=jerk, accel_cmd=acmd,
                                      target_gap=proper_headway(self.config, v, v_l),
                                      collision=veh.collisions > 0, limits=limits, dt=self.dt)
            metrics["collisions"] = veh.collisions
            solver: dict[str, Any] = {}
            if veh.ctrl is not None:
                solver = solver_stats(np.array(veh.step_time), veh.modes, veh.ctrl)
                solver["statuses"] = dict(sorted(veh.statuses.items()))
            runs.append(VehicleRun(
                id=veh.id, vtype=veh.vtype, controller=veh.label, t=t, x=x, v=v, a=a, gap=gap, v_l=v_l, a_l=a_l,
                jerk_cmd=jerk, accel_cmd=acmd, pos=pos, collisions=veh.collisions,
                emergency_brakes=int(veh.emergency), metrics=metrics, solver=solver))
        return runs

    def totals(self, runs: list[VehicleRun]) -> dict[str, Any]:
        speeds = [r.v[r.t >= self.sc.warmup] for r in runs if not r.controller.startswith("trace:")]
        pooled = np.concatenate(speeds) if speeds else np.zeros(0)
        span = self.sc.steps * self.dt - self.sc.warmup
        return {
            "collisions": self.collision_events,
            "library_collisions": self.library_collisions,
            "emergency_brakes": int(sum(r.emergency_brakes for r in runs)),
            "mean_speed": float(np.mean(pooled)) if pooled.size else None,
            "speed_variance": float(np.var(pooled)) if pooled.size else None,
            "throughput": self.crossings / span * 3600.0 if span > 0 else None,
            "detector": list(self.detector) if self.detector is not None else None,
            "vehicles": len(runs),
            "library_vehicles": sum(r.library for r in runs),
        }


def run_sumo(scenario: SumoScenario, controller: str | None = None, *, backend: str | None = None,
             gui: bool = False, progress: Callable[[int, int], None] | None = None,
             folder: str | Path | None = None) -> SumoResult:
    """Run a SUMO co-simulation.

    Parameters
    ----------
    scenario : SumoScenario
        The run (:func:`~mpc_acc.sumo.scenario.load_sumo_scenario`).
    controller : str, optional
        Registry name of the controller of the library's vehicles (default: the
        scenario's); each vehicle gets its own instance, shielded as usual.
    backend : {"libsumo", "traci"}, optional
        Default: the scenario's (``libsumo``).
    gui : bool
        Show ``sumo-gui`` (TraCI).
    progress : callable, optional
        Called as ``progress(step, steps)``.
    folder : str or Path, optional
        Where the generated network and routes go (default: a temporary folder).

    Returns
    -------
    SumoResult
        Every vehicle's record and metrics, the totals and the loop's timing.

    Raises
    ------
    SumoMissingError
        Without the ``sumo`` extra.
    InputError
        If SUMO refuses the scenario's files.
    """
    name = controller or scenario.base.controller
    config = scenario.base.config_for(name)
    backend = backend or ("traci" if gui else scenario.backend)
    module = require(backend)
    refused: tuple[type[BaseException], ...] = tuple(
        e for e in (getattr(module, "TraCIException", None), getattr(module, "FatalTraCIError", None))
        if isinstance(e, type) and issubclass(e, BaseException))
    with tempfile.TemporaryDirectory(prefix="mpc-acc-sumo-") as tmp:
        out = Path(folder) if folder is not None else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        layout = scenario.layout(out)
        if scenario.road == "files":  # generated roads are known to load
            check_loads(scenario.sumo_args(layout), scenario.source)
        try:
            api = connect(scenario.sumo_args(layout), backend, gui)
        except refused as exc:
            raise InputError(f"{scenario.source}: SUMO refused the scenario: {exc}") from None
        try:
            loop = _Loop(scenario, layout, api, name, config)
            wall0 = time.perf_counter()
            api.simulationStep()  # vehicles departing at 0 are on the road after it: the run's t = 0
            n = scenario.steps
            per_step = np.zeros((n, 4))  # wall, controllers, SUMO step, vehicles
            with frozen_heap():  # no full garbage collection inside a step (see closedloop.heap)
                for k in range(n):
                    t0 = time.perf_counter()
                    t_ctrl, t_sim = loop.step(k)
                    per_step[k] = (time.perf_counter() - t0, t_ctrl, t_sim, max(len(loop.active), 1))
                    if progress is not None:
                        progress(k + 1, n)
            wall = time.perf_counter() - wall0
        finally:
            api.close()
    runs = loop.finish()
    overhead = per_step[:, 0] - per_step[:, 1]
    timing = {
        "wall_s": wall,
        "step_us": float(np.median(per_step[:, 0]) * 1e6),
        "controller_us": float(np.median(per_step[:, 1]) * 1e6),
        "sumo_step_us": float(np.median(per_step[:, 2]) * 1e6),
        "overhead_us": float(np.median(overhead) * 1e6),
        "overhead_p99_us": float(np.percentile(overhead, 99) * 1e6),
        "overhead_per_vehicle_us": float(np.median((overhead - per_step[:, 2]) / per_step[:, 3]) * 1e6),
    }
    return SumoResult(name=scenario.name, backend=backend, dt=scenario.dt, steps=scenario.steps, vehicles=runs,
                      totals=loop.totals(runs), timing=timing)

