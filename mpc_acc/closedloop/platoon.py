"""Platoons: a string of followers behind one leader, each observing the vehicle ahead of it.

::

    pl = load_platoon("stop_and_go", ["platoon.size=8"])
    res = simulate_platoon(pl)
    [v.metrics["min_gap"] for v in res.vehicles], res.string["max"]

A platoon file is a scenario file (its ``[leader]`` is the head of the string,
its ``[follower]`` and ``leader.gap`` the first follower) with an optional
``[platoon]`` section::

    [platoon]
    size = 8                     # followers, 1-100
    controller = "mpc-qp"        # one registry name for all, or a list of `size` names
    update = "synchronous"       # or "sequential"
    initial = "equilibrium"      # or "file"

Update
------
``synchronous`` (the default): at every step all vehicles observe the vehicle
ahead at the same instant, then all move.  That is what real sensors do, the
result does not depend on the order in which the vehicles are stepped, and a
platoon of one is exactly :func:`~mpc_acc.closedloop.simulation.simulate`.
Because no vehicle looks backwards, the synchronous loop equals running the
followers one after the other behind the recorded run of the vehicle ahead,
which is how it is computed (the single-follower loop is reused unchanged).
``sequential``: vehicles move front to back within a step and each observes
the vehicle ahead after its move, one step into the future: the update of some
microscopic traffic simulators, with a one-step head start on real sensing;
the gaps recorded and judged are still the true ones at each instant.

Initial state
-------------
The first follower starts as the file says (``follower.speed``, ``follower.accel``,
``leader.gap``).  With ``initial = "equilibrium"`` every other follower starts
at the first follower's speed, at zero acceleration, at the gap its controller
settles at behind a vehicle at that constant speed (:func:`equilibrium_gap`);
with ``"file"`` at the first follower's speed, acceleration and gap.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mpc_acc.catalog import resolve, shipped_dir
from mpc_acc.closedloop.leaders import ConstantSpeedLeader, Leader, RecordedLeader
from mpc_acc.closedloop.metrics import compute_metrics
from mpc_acc.closedloop.result import SimResult, proper_headway
from mpc_acc.closedloop.scenario import SCENARIO_SCHEMA, Scenario, scenario_from_dict
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.closedloop.string_ratios import string_ratios
from mpc_acc.errors import InputError, ProblemError
from mpc_acc.schema import Field, apply_overrides, read_toml

__all__ = [
    "INITIAL_STATES",
    "PLATOON_SCHEMA",
    "UPDATES",
    "Platoon",
    "PlatoonResult",
    "equilibrium_gap",
    "load_platoon",
    "platoon_from_dict",
    "simulate_platoon",
]

UPDATES = ("synchronous", "sequential")
INITIAL_STATES = ("equilibrium", "file")
MAX_SIZE = 100
SETTLE_S = 120.0  # [s] run behind a constant-speed vehicle that finds a controller's equilibrium gap

PLATOON_SCHEMA: dict[str, Field] = {
    "size": Field("int", lo=1, hi=MAX_SIZE, default=8),
    "controller": Field("str", default=""),  # or a list of names: checked by platoon_from_dict
    "update": Field("str", choices=UPDATES, default="synchronous"),
    "initial": Field("str", choices=INITIAL_STATES, default="equilibrium"),
}
"""The fields of ``[platoon]``."""


@dataclass(frozen=True)
class Platoon:
    """A platoon run.

    Attributes
    ----------
    scenario : Scenario
        The head leader, the first follower's initial state, the run length,
        limits and controller settings.
    controllers : tuple of str
        Registry name of each follower's controller, front to back.
    update : {"synchronous", "sequential"}
        See the module docstring.
    initial : {"equilibrium", "file"}
        How the followers behind the first start.
    """

    scenario: Scenario
    controllers: tuple[str, ...]
    update: str = "synchronous"
    initial: str = "equilibrium"

    def __post_init__(self) -> None:
        if not 1 <= len(self.controllers) <= MAX_SIZE:
            raise ProblemError("platoon.size", len(self.controllers), f"an integer in [1, {MAX_SIZE}]")
        if self.update not in UPDATES:
            raise ProblemError("platoon.update", self.update, "one of " + ", ".join(UPDATES))
        if self.initial not in INITIAL_STATES:
            raise ProblemError("platoon.initial", self.initial, "one of " + ", ".join(INITIAL_STATES))

    @property
    def size(self) -> int:
        """Number of followers."""
        return len(self.controllers)


def _controllers(value: Any, size: int, default: str, source: str | None) -> tuple[str, ...]:
    from mpc_acc.controllers import controller_names

    known = controller_names()
    allowed = f"one of {', '.join(known)}, or a list of {size} of them"
    names = [value or default] * size if isinstance(value, str) else value
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ProblemError("platoon.controller", value, allowed, source, reason="expected a name or a list of names")
    if len(names) != size:
        raise ProblemError("platoon.controller", value, allowed, source,
                           reason=f"{len(names)} names for platoon.size = {size}")
    for n in names:
        if n not in known:
            raise ProblemError("platoon.controller", n, allowed, source, reason="unknown controller")
    return tuple(names)


def platoon_from_dict(data: Mapping[str, Any], source: str | None = None, name: str = "") -> Platoon:
    """Build a :class:`Platoon` from parsed TOML (a scenario with an optional ``[platoon]``)."""
    rest = {k: v for k, v in data.items() if k != "platoon"}
    sec = data.get("platoon", {})
    if not isinstance(sec, dict):
        raise InputError(f"{source}: 'platoon' must be a table [platoon], got {sec!r}")
    for key in sec:
        if key not in PLATOON_SCHEMA:
            raise InputError(f"{source}: unknown field platoon.{key} (known in [platoon]: {', '.join(PLATOON_SCHEMA)})")
    vals = {k: f.check(f"platoon.{k}", sec[k], source) if k in sec and k != "controller" else f.default
            for k, f in PLATOON_SCHEMA.items()}
    scenario = scenario_from_dict(rest, source=source, name=name)
    names = _controllers(sec.get("controller", ""), vals["size"], scenario.controller, source)
    if vals["update"] == "sequential" and hasattr(scenario.leader, "cut_in"):
        raise ProblemError("platoon.update", "sequential", "synchronous with a cut-in leader", source,
                           reason="a cut-in is not replayed one step ahead")
    return Platoon(scenario=scenario, controllers=names, update=vals["update"], initial=vals["initial"])


def load_platoon(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Platoon:
    """Load and validate a platoon (or plain scenario) file; ``overrides`` are ``section.field=value`` items.

    Parameters
    ----------
    path : str or Path
        A file, or the name of a shipped scenario or platoon (``mpc_acc/problems/platoons/``:
        ``zalazone_part1``, ``zalazone_part2``, ``zalazone_part4``).
    overrides : list of str
        ``--set`` items, ``platoon.size=20`` as well as any scenario field.

    Returns
    -------
    Platoon
        The run.
    """
    p = resolve(path)
    if not p.exists() and len(p.parts) == 1:  # a shipped platoon (problems/platoons/) by name
        cand = shipped_dir() / "platoons" / (p.name if p.suffix == ".toml" else f"{p.name}.toml")
        p = cand if cand.is_file() else p
    data = read_toml(p)
    data = apply_overrides(data, list(overrides), {**SCENARIO_SCHEMA, "platoon": PLATOON_SCHEMA})
    src = str(p) + (" (with --set)" if overrides else "")
    return platoon_from_dict(data, source=src, name=p.stem)


def equilibrium_gap(scenario: Scenario, controller: str, speed: float, settle_s: float = SETTLE_S) -> float:
    """The gap [m] at which ``controller`` settles behind a vehicle at the constant ``speed`` [m/s].

    Found by running the controller (with the scenario's settings) for
    ``settle_s`` from the proper headway S(speed, speed) of Eq. 12; a model
    content with any gap (GM) stays there.
    """
    s0 = float(proper_headway(scenario.config, np.array([speed]), np.array([speed]))[0])
    sc = replace(scenario, v0=speed, a0=0.0, gap0=s0, leader=ConstantSpeedLeader(speed), duration=settle_s)
    res = simulate(sc, controller, step_budget_s=None)
    return s0 if res.collision or res.gap.size == 0 else float(res.gap[-1])


class _AheadStates:
    """Position, speed, acceleration of the vehicle ahead of a follower, in that follower's frame."""

    def __init__(self, x: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        self.x, self.v, self.a = x, v, a


def _truncate(res: SimResult, n: int) -> SimResult:
    if res.t.size <= n:
        return res
    arrays = {k: getattr(res, k)[:n] for k in ("t", "x", "v", "a", "gap", "x_l", "v_l", "a_l", "jerk_cmd",
                                               "accel_cmd", "step_time")}
    return replace(res, **arrays, modes=res.modes[:n])


def _rejudge(res: SimResult, ahead: _AheadStates, n: int) -> SimResult:
    """A sequential run judged on the true gaps at each instant: truncated to ``n`` steps, metrics again."""
    res = _truncate(res, n)
    m = res.t.size
    sc = res.scenario
    gap = sc.gap0 + ahead.x[:m] - res.x
    hit = np.nonzero(gap <= 0.0)[0]
    collision_time = float(res.t[hit[0]]) if hit.size else None
    notes = [s for s in res.notes if not s.startswith("collision at")]
    if hit.size:
        m = int(hit[0])
        res = _truncate(res, m)
        gap = gap[:m]
        notes.append(f"collision at t = {collision_time:.3f} s: the run stopped there")
    res = replace(res, gap=gap, x_l=sc.gap0 + ahead.x[:m], v_l=ahead.v[:m], a_l=ahead.a[:m],
                  collision=collision_time is not None, collision_time=collision_time, notes=tuple(notes))
    metrics = compute_metrics(
        t=res.t, v=res.v, a=res.a, gap=res.gap, v_l=res.v_l, jerk_cmd=res.jerk_cmd, accel_cmd=res.accel_cmd,
        target_gap=res.target_gap(), collision=res.collision, limits=sc.limits, dt=sc.dt)
    return replace(res, metrics=metrics)


class _Shifted(Leader):
    """The head leader one step ahead (the sequential update)."""

    def __init__(self, inner: Leader, dt: float) -> None:
        self.inner, self.dt, self.name = inner, dt, f"{inner.name} (one step ahead)"

    def state(self, t: float) -> tuple[float, float, float]:
        return self.inner.state(t + self.dt)


def simulate_platoon(
    platoon: Platoon,
    progress: Callable[[int, int], None] | None = None,
    *,
    step_budget_s: float | Literal["default"] | None = "default",
) -> PlatoonResult:
    """Run a platoon in closed loop.

    Parameters
    ----------
    platoon : Platoon
        The run.
    progress : callable, optional
        Called as ``progress(step, steps)`` over all the followers' steps.
    step_budget_s : float, "default" or None, optional
        As for :func:`~mpc_acc.closedloop.simulation.simulate`.

    Returns
    -------
    PlatoonResult
        One :class:`SimResult` per follower and the string ratios.

    Notes
    -----
    A collision ends the run of the follower that collided and of every one
    behind it at that time; the vehicles ahead are not affected.
    """
    base = platoon.scenario
    dt, n, size = base.dt, base.steps, platoon.size
    seq = platoon.update == "sequential"
    total = n * size
    eq_cache: dict[tuple[str, float], float] = {}
    vehicles: list[SimResult] = []
    leader: Leader = _Shifted(base.leader, dt) if seq else base.leader
    t_grid = np.arange(n + size, dtype=float) * dt
    empty = np.zeros(0)
    ahead = _AheadStates(*base.leader.states(t_grid)) if seq else _AheadStates(empty, empty, empty)
    for i, name in enumerate(platoon.controllers):
        if i == 0 or platoon.initial == "file":
            v0, a0, gap0 = base.v0, base.a0, base.gap0
        else:
            key = (name, base.v0)
            if key not in eq_cache:
                eq_cache[key] = equilibrium_gap(base, name, base.v0)
            v0, a0, gap0 = base.v0, 0.0, eq_cache[key]
        steps = n + (size - 1 - i if seq else 0)
        if vehicles and vehicles[-1].t.size < n:  # the vehicle ahead collided: this run ends there too
            steps = vehicles[-1].t.size + (size - 1 - i if seq else 0)
            if steps == 0:
                steps = 1
        sc = replace(base, v0=v0, a0=a0, gap0=gap0, leader=leader, duration=steps * dt)
        offset = i * n

        def prog(k: int, _: int, offset: int = offset) -> None:
            if progress is not None and k <= n:
                progress(offset + k, total)

        res = simulate(sc, name, progress=prog if progress is not None else None, step_budget_s=step_budget_s)
        res = replace(res, scenario=replace(base, v0=v0, a0=a0, gap0=gap0))
        # The vehicle ahead of the next follower: this one, as recorded (its position in its own frame).
        full_x, full_v, full_a = res.x, res.v, res.a
        if seq:
            res = _rejudge(res, ahead, min(n, vehicles[-1].t.size) if vehicles else n)
            ahead = _AheadStates(full_x - full_x[0], full_v, full_a)
            leader = RecordedLeader(full_x, full_v, full_a, dt, shift=1)
        else:
            res = _truncate(res, n)
            leader = RecordedLeader(full_x, full_v, full_a, dt)
        vehicles.append(res)
        if progress is not None:
            progress(offset + n, total)
    return PlatoonResult(platoon=platoon, vehicles=tuple(vehicles))


@dataclass(frozen=True)
class PlatoonResult:
    """A platoon run: one :class:`SimResult` per follower, front to back.

    Attributes
    ----------
    platoon : Platoon
        What was run.
    vehicles : tuple of SimResult
        The followers; ``vehicles[i].v_l`` etc. is the vehicle ahead of follower ``i``
        (the head leader for ``i = 0``).
    """

    platoon: Platoon
    vehicles: tuple[SimResult, ...]

    @property
    def t(self) -> np.ndarray:
        """The time grid [s] of the longest run."""
        return max((r.t for r in self.vehicles), key=lambda x: x.size)

    def speeds(self) -> list[np.ndarray]:
        """Speed [m/s] of the head leader (first) and of each follower."""
        return [self.vehicles[0].v_l, *(r.v for r in self.vehicles)]

    def accels(self) -> list[np.ndarray]:
        """Acceleration [m/s^2] of the head leader (first) and of each follower."""
        return [self.vehicles[0].a_l, *(r.a for r in self.vehicles)]

    def positions(self) -> list[np.ndarray]:
        """Position [m] of the head leader (first) and of each follower, in one frame.

        The head leader starts at 0; the vehicles are points (the gaps are
        bumper to bumper), so follower ``i`` is its gap behind the vehicle ahead.
        """
        out = [self.vehicles[0].x_l - self.vehicles[0].x_l[0]] if self.vehicles[0].t.size else [np.zeros(0)]
        for r in self.vehicles:
            m = min(r.t.size, out[-1].size)
            out.append(out[-1][:m] - r.gap[:m])
        return out

    def spacing_errors(self) -> list[np.ndarray | None]:
        """Spacing error [m] of each vehicle: ``(gap - S) - (gap - S)(0)`` (None for the head leader)."""
        out: list[np.ndarray | None] = [None]
        for r in self.vehicles:
            e = r.gap - r.target_gap()
            out.append(e - e[0] if e.size else e)
        return out

    @property
    def string(self) -> dict[str, Any]:
        """The time-domain string ratios (:func:`~mpc_acc.closedloop.string_ratios.string_ratios`)."""
        return string_ratios(self.speeds(), self.accels(), self.spacing_errors())

    def speed_std(self) -> list[float]:
        """Standard deviation of the speed [m/s] of the head leader (first) and of each follower."""
        return [float(np.std(v)) if v.size else 0.0 for v in self.speeds()]

    def vehicle_rows(self) -> list[dict[str, Any]]:
        """One summary per follower (the ``vehicles`` of :meth:`to_dict`)."""
        rows = []
        for i, r in enumerate(self.vehicles, start=1):
            m = r.metrics
            rows.append({
                "index": i, "controller": r.controller, "collisions": m["collisions"],
                "collision_time": r.collision_time, "min_gap": m["min_gap"], "min_time_gap": m.get("min_time_gap"),
                "max_abs_accel": max(abs(m.get("min_accel", 0.0)), abs(m.get("max_accel", 0.0))),
                "max_abs_jerk": m.get("max_abs_jerk"), "rms_jerk": m.get("rms_jerk"),
                "limit_violations": m.get("limit_violations", {"total": 0}).get("total", 0),
                "speed_std": float(np.std(r.v)) if r.v.size else 0.0,
            })
        return rows

    def to_dict(self) -> dict[str, Any]:
        """The run's summary as plain JSON types (the object of ``mpc-acc platoon --json``).

        Returns
        -------
        dict
            ``scenario``, ``size``, ``update``, ``initial``, ``dt`` [s], ``steps``,
            ``collisions`` (followers that collided), ``leader_speed_std`` [m/s],
            ``vehicles`` (:meth:`vehicle_rows`) and ``string`` (:attr:`string`).
        """
        pl = self.platoon
        rows = self.vehicle_rows()
        return {
            "scenario": pl.scenario.name, "size": pl.size, "update": pl.update, "initial": pl.initial,
            "dt": pl.scenario.dt, "steps": pl.scenario.steps,
            "collisions": sum(r["collisions"] for r in rows), "leader_speed_std": self.speed_std()[0],
            "vehicles": rows, "string": self.string,
        }

    def columns(self) -> dict[str, np.ndarray]:
        """Named columns for CSV output: time, then position, speed, acceleration (and gap) of each vehicle.

        A run that stopped early (a collision) is padded with NaN.
        """
        t = self.t
        n = t.size

        def pad(x: np.ndarray) -> np.ndarray:
            out = np.full(n, np.nan)
            out[: x.size] = x[:n]
            return out

        cols: dict[str, np.ndarray] = {"t_s": t}
        for i, (x, v, a) in enumerate(zip(self.positions(), self.speeds(), self.accels(), strict=True)):
            cols[f"x{i}_m"], cols[f"v{i}_mps"], cols[f"a{i}_mps2"] = pad(x), pad(v), pad(a)
            if i:
                cols[f"gap{i}_m"] = pad(self.vehicles[i - 1].gap)
        return cols
