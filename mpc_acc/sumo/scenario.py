"""SUMO scenarios: a closed-loop scenario file with a ``[sumo]`` section.

The file is a scenario of :mod:`mpc_acc.closedloop.scenario` (the controller,
the driver, the limits, the run length and step) plus::

    [sumo]
    road = "straight"   # a generated single-lane road; the [leader] profile is replayed by its first vehicle
    road = "ring"       # a generated single-lane ring of ring_length m with `vehicles` vehicles
    road = "files"      # your own net, routes (and additional) files
    control_every = 5   # generated roads: every 5th vehicle is the library's (vType "library"), 1 all, 0 none
    controlled = "..."  # comma-separated vehicle ids or vType ids the library drives (default: "library")
    model = "Krauss"    # SUMO's car-following model for the others (vType "sumo")
    [sumo.vtype]        # their vType attributes: sigma, tau, accel, decel, sigmaStep, ...

SUMO's step length is ``simulation.dt``.  The shipped SUMO scenarios are
``straight_udds``, ``straight_us06``, ``straight_zalazone`` and ``ring`` (:func:`sumo_scenario_names`).
"""

from __future__ import annotations

import importlib.resources
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpc_acc.closedloop.leaders import CutInLeader, Leader
from mpc_acc.closedloop.scenario import SCENARIO_SCHEMA, Scenario, scenario_from_dict
from mpc_acc.errors import ProblemError
from mpc_acc.schema import Field, Schema, apply_overrides, read_toml, validate
from mpc_acc.sumo.backend import BACKENDS
from mpc_acc.sumo.network import RING_EDGES, ring_road, straight_road
from mpc_acc.sumo.routes import RouteSpec, VehicleSpec, write_routes

__all__ = ["LIBRARY_VTYPE", "ROADS", "SUMO_MODELS", "SUMO_SCHEMA", "SumoLayout", "SumoScenario",
           "load_sumo_scenario", "sumo_scenario_names"]

ROADS = ("straight", "ring", "files")
SUMO_MODELS = ("Krauss", "IDM", "EIDM", "ACC", "CACC")
"""SUMO car-following models a generated road's SUMO-driven vehicles may use."""
LIBRARY_VTYPE = "library"
"""vType of the generated roads' vehicles that the library drives."""
SUMO_VTYPE = "sumo"
TRACE_VTYPE = "trace"
LEADER_ID = "leader"
_START = 10.0  # [m] the last vehicle's back from the start of the straight road
_ROAD_MARGIN = 50.0  # [m] the straight road beyond the leader's last position

SUMO_FIELDS: dict[str, Field] = {
    "road": Field("str", choices=ROADS, default="straight"),
    "vehicles": Field("int", lo=1, hi=1000, default=1),
    "control_every": Field("int", lo=0, hi=1000, default=1),
    "controlled": Field("str", default=""),
    "model": Field("str", choices=SUMO_MODELS, default="Krauss"),
    "vtype": Field("table", default=None),
    "length": Field(lo=0.0, hi=50.0, lo_open=True, unit="m", default=5.0),
    "min_gap": Field(lo=0.0, hi=20.0, unit="m", default=2.5),
    "road_length": Field(lo=100.0, hi=1e6, unit="m", default=20_000.0),
    "ring_length": Field(lo=20.0, hi=1e5, unit="m", default=230.0),
    "speed_limit": Field(lo=1.0, hi=100.0, unit="m/s", default=40.0),
    "net": Field("str", default=""),
    "routes": Field("str", default=""),
    "additional": Field("str", default=""),
    "detector_edge": Field("str", default=""),
    "detector_pos": Field(lo=0.0, hi=1e6, unit="m", default=None),
    "warmup": Field(lo=0.0, hi=36_000.0, unit="s", default=0.0),
    "seed": Field("int", lo=0, hi=2**31 - 1, default=42),
    "collision_mingap_factor": Field(lo=0.0, hi=1.0, default=0.0),
    "backend": Field("str", choices=BACKENDS, default="libsumo"),
}
SUMO_SCHEMA: Schema = {**SCENARIO_SCHEMA, "sumo": SUMO_FIELDS}
"""The schema of a SUMO scenario file (``--set sumo.FIELD=value`` too)."""

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.:-]*$")


def _scenarios_dir() -> Path:
    return Path(str(importlib.resources.files("mpc_acc.sumo").joinpath("scenarios")))


def sumo_scenario_names() -> list[str]:
    """Names of the shipped SUMO scenarios (``mpc-acc sumo NAME``)."""
    return sorted(p.stem for p in _scenarios_dir().glob("*.toml"))


@dataclass(frozen=True)
class SumoLayout:
    """The files of one run and what the bridge needs to know about its vehicles.

    Attributes
    ----------
    net, routes : Path
        SUMO's network and route files.
    additional : Path or None
        An additional file.
    traces : dict
        Vehicle id -> the :class:`~mpc_acc.closedloop.leaders.Leader` it replays.
    initial_accel : dict
        Vehicle id -> its acceleration at departure [m/s^2] (absent: 0).
    edge_offsets : dict
        Edge id -> its start along the ring [m] (a ring only; empty otherwise).
    loop_length : float or None
        The ring's length [m].
    detector : tuple of (str, float) or None
        The point (edge, position [m]) whose crossings make the throughput; None: the
        middle of the first vehicle's first edge.
    """

    net: Path
    routes: Path
    additional: Path | None = None
    traces: dict[str, Leader] = field(default_factory=dict)
    initial_accel: dict[str, float] = field(default_factory=dict)
    edge_offsets: dict[str, float] = field(default_factory=dict)
    loop_length: float | None = None
    detector: tuple[str, float] | None = None


@dataclass(frozen=True)
class SumoScenario:
    """A SUMO co-simulation: the closed-loop scenario and its ``[sumo]`` section.

    Attributes
    ----------
    base : Scenario
        The controller settings, limits, step ``dt`` [s], duration [s], the leader and
        initial follower state of the straight road.
    road : {"straight", "ring", "files"}
        A generated road or the user's files.
    vehicles : int
        Followers behind the leader (straight) or vehicles on the ring.
    control_every : int
        Every n-th of them is the library's (1: all, 0: none).
    controlled : tuple of str
        Vehicle ids or vType ids the library drives.
    model : str
        SUMO's car-following model of the vehicles it drives (vType ``sumo``).
    vtype : dict
        Their further vType attributes.
    length, min_gap : float
        Vehicle length and SUMO ``minGap`` of every generated vehicle [m].
    road_length, ring_length : float
        Length of the straight road and of the ring [m].
    speed_limit : float
        Lane speed limit of the generated roads [m/s].
    net, routes, additional : Path or None
        The user's files (``road = "files"``).
    detector_edge : str
        Edge of the throughput point ("": the generated road's or the first route's).
    detector_pos : float or None
        Its position on the edge [m] (None: the middle).
    warmup : float
        Time excluded from the totals (speed variance, throughput) [s].
    seed : int
        SUMO's random seed.
    collision_mingap_factor : float
        SUMO's ``--collision.mingap-factor`` (0: physical contact only).
    backend : {"libsumo", "traci"}
        How to talk to SUMO.
    """

    name: str
    base: Scenario
    road: str = "straight"
    vehicles: int = 1
    control_every: int = 1
    controlled: tuple[str, ...] = (LIBRARY_VTYPE,)
    model: str = "Krauss"
    vtype: Mapping[str, Any] = field(default_factory=dict)
    length: float = 5.0
    min_gap: float = 2.5
    road_length: float = 20_000.0
    ring_length: float = 230.0
    speed_limit: float = 40.0
    net: Path | None = None
    routes: Path | None = None
    additional: Path | None = None
    detector_edge: str = ""
    detector_pos: float | None = None
    warmup: float = 0.0
    seed: int = 42
    collision_mingap_factor: float = 0.0
    backend: str = "libsumo"
    source: str | None = None

    @property
    def dt(self) -> float:
        """Control step and SUMO step length [s]."""
        return self.base.dt

    @property
    def steps(self) -> int:
        """Control steps of the run."""
        return self.base.steps

    def sumo_args(self, layout: SumoLayout) -> list[str]:
        """SUMO's command-line options for this run.

        Collisions are physical (``--collision.mingap-factor``, 0 by default: SUMO
        otherwise reports one below minGap), only warned about (a collider is
        neither removed nor teleported), and no jammed vehicle is teleported.
        """
        args = ["-n", str(layout.net), "-r", str(layout.routes), "--step-length", repr(self.dt),
                "--begin", "0", "--seed", str(self.seed), "--collision.mingap-factor",
                repr(self.collision_mingap_factor), "--collision.action", "warn", "--time-to-teleport", "-1",
                "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true"]
        if layout.additional is not None:
            args += ["-a", str(layout.additional)]
        return args

    def layout(self, folder: Path) -> SumoLayout:
        """Write the run's network and route files to ``folder`` (or point at the user's).

        Raises
        ------
        ProblemError
            If the road cannot hold the vehicles or the leader's run.
        SumoMissingError
            If ``netconvert`` is needed and missing.
        """
        if self.road == "files":
            if self.net is None or self.routes is None:
                raise ProblemError("sumo.net", None, "the net and routes files of road = 'files'", self.source)
            det = (self.detector_edge, self.detector_pos if self.detector_pos is not None else math.nan)
            return SumoLayout(net=self.net, routes=self.routes, additional=self.additional,
                              detector=det if self.detector_edge else None)
        if self.road == "ring":
            return self._ring(folder)
        return self._straight(folder)

    def _vtypes(self, *, with_trace: bool) -> dict[str, dict[str, object]]:
        common: dict[str, object] = {"carFollowModel": self.model, "length": self.length, "minGap": self.min_gap,
                                     "speedFactor": 1.0}
        out: dict[str, dict[str, object]] = {
            LIBRARY_VTYPE: {**common, "maxSpeed": 100.0},
            SUMO_VTYPE: {**common, **self.vtype},
        }
        if with_trace:
            out[TRACE_VTYPE] = {**common, "maxSpeed": 100.0}
        return out

    def _is_library(self, k: int) -> bool:
        return self.control_every > 0 and k % self.control_every == 0

    def _straight(self, folder: Path) -> SumoLayout:
        sc = self.base
        if isinstance(sc.leader, CutInLeader):
            raise ProblemError("leader.profile", "cut_in", "any profile but cut_in on a SUMO road", self.source,
                               reason="a vehicle cannot appear from nowhere on a SUMO road")
        pitch = sc.gap0 + self.length
        front = _START + self.length + self.vehicles * pitch
        travel = sc.leader.state(sc.duration)[0] - sc.leader.state(0.0)[0]
        need = front + travel + _ROAD_MARGIN
        if need > self.road_length:
            raise ProblemError("sumo.road_length", self.road_length, f">= {math.ceil(need):.0f} m for this leader",
                               self.source, reason="the leader would leave the road")
        net = straight_road(folder, self.road_length, self.speed_limit)
        vehicles = [VehicleSpec(LEADER_ID, TRACE_VTYPE, "r", front, float(sc.leader.state(0.0)[1]))]
        accel: dict[str, float] = {}
        for i in range(1, self.vehicles + 1):
            vid = f"f{i}"
            vtype = LIBRARY_VTYPE if self._is_library(i - 1) else SUMO_VTYPE
            vehicles.append(VehicleSpec(vid, vtype, "r", front - i * pitch, sc.v0))
            accel[vid] = sc.a0
        routes = write_routes(folder / "straight.rou.xml", self._vtypes(with_trace=True),
                              [RouteSpec("r", ("road",))], vehicles)
        det = (self.detector_edge or "road", self.detector_pos if self.detector_pos is not None
               else self.road_length / 2.0)
        return SumoLayout(net=net, routes=routes, traces={LEADER_ID: sc.leader}, initial_accel=accel, detector=det)

    def _ring(self, folder: Path) -> SumoLayout:
        n, ring = self.vehicles, self.ring_length
        pitch = ring / n
        if pitch <= self.length:
            raise ProblemError("sumo.vehicles", n, f"<= {math.floor(ring / self.length) - 1} on a {ring:g} m ring "
                               f"of {self.length:g} m vehicles", self.source)
        quarter = ring / RING_EDGES
        net = ring_road(folder, ring, self.speed_limit)
        edges = [f"e{i}" for i in range(RING_EDGES)]
        repeat = math.ceil(self.base.duration * self.speed_limit / ring) + 1
        routes = [RouteSpec(f"r{i}", tuple(edges[i:] + edges[:i]), repeat) for i in range(RING_EDGES)]
        vehicles = []
        for k in range(n):
            s = (k + 0.25) * pitch  # no front bumper exactly on a node
            e = min(int(s // quarter), RING_EDGES - 1)
            vtype = LIBRARY_VTYPE if self._is_library(k) else SUMO_VTYPE
            vehicles.append(VehicleSpec(f"v{k}", vtype, f"r{e}", s - e * quarter, self.base.v0))
        rou = write_routes(folder / "ring.rou.xml", self._vtypes(with_trace=False), routes, vehicles)
        det = (self.detector_edge or "e0", self.detector_pos if self.detector_pos is not None else quarter / 2.0)
        return SumoLayout(net=net, routes=rou, edge_offsets={e: i * quarter for i, e in enumerate(edges)},
                          loop_length=ring, detector=det)


def _vtype_table(table: Mapping[str, Any] | None, source: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, val in (table or {}).items():
        if not _NAME.match(key) or key in ("id", "carFollowModel"):
            raise ProblemError(f"sumo.vtype.{key}", val, "a SUMO vType attribute (carFollowModel is sumo.model)",
                               source, reason="not a vType attribute name here")
        if isinstance(val, bool) or not isinstance(val, int | float | str):
            raise ProblemError(f"sumo.vtype.{key}", val, "a number or a string", source)
        if isinstance(val, float) and not math.isfinite(val):
            raise ProblemError(f"sumo.vtype.{key}", val, "a finite number", source)
        out[key] = val
    return out


def _names(text: str, source: str | None) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    for n in names:
        if not _NAME.match(n):
            raise ProblemError("sumo.controlled", text, "comma-separated vehicle or vType ids", source)
    return names or (LIBRARY_VTYPE,)


def _resolve(file: str | Path) -> Path:
    p = Path(file)
    if p.exists() or len(p.parts) != 1:
        return p
    cand = _scenarios_dir() / (p.name if p.name.endswith(".toml") else f"{p.name}.toml")
    return cand if cand.is_file() else p


def load_sumo_scenario(file: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> SumoScenario:
    """Load and validate a SUMO scenario file, or a shipped one by name.

    Parameters
    ----------
    file : str or Path
        A TOML file with a ``[sumo]`` section, or the name of a shipped one
        (:func:`sumo_scenario_names`).
    overrides : sequence of str
        ``section.field=value`` items (``sumo.control_every=5``, ``controller.name=idm``).

    Returns
    -------
    SumoScenario
        The validated run.

    Raises
    ------
    ProblemError
        On a missing ``[sumo]`` section or any field out of range, naming the
        file, the field, the value and the allowed range.
    """
    path = _resolve(file)
    data = apply_overrides(read_toml(path), list(overrides), SUMO_SCHEMA)
    src = str(path) + (" (with --set)" if overrides else "")
    raw = data.pop("sumo", None)
    if not isinstance(raw, dict):
        raise ProblemError("sumo", raw, "a [sumo] section (road, vehicles, controlled, ...)", src)
    sumo = validate({"sumo": raw}, {"sumo": SUMO_FIELDS}, src)["sumo"]
    if sumo["road"] == "ring" and "leader" not in data:
        data["leader"] = {"profile": "constant", "gap": 1.0}  # unused on a ring: every vehicle follows another
    base = scenario_from_dict(data, source=src, name=path.stem)

    def near(name: str, key: str) -> Path | None:
        if not name:
            return None
        p = Path(name) if Path(name).is_absolute() else path.parent / name
        if not p.is_file():
            raise ProblemError(f"sumo.{key}", name, "an existing file (relative to the scenario file)", src)
        return p

    return SumoScenario(
        name=base.name, base=base, road=sumo["road"], vehicles=sumo["vehicles"],
        control_every=sumo["control_every"], controlled=_names(sumo["controlled"], src), model=sumo["model"],
        vtype=_vtype_table(sumo["vtype"], src), length=sumo["length"], min_gap=sumo["min_gap"],
        road_length=sumo["road_length"], ring_length=sumo["ring_length"], speed_limit=sumo["speed_limit"],
        net=near(sumo["net"], "net"), routes=near(sumo["routes"], "routes"),
        additional=near(sumo["additional"], "additional"), detector_edge=sumo["detector_edge"],
        detector_pos=sumo["detector_pos"], warmup=sumo["warmup"], seed=sumo["seed"],
        collision_mingap_factor=sumo["collision_mingap_factor"], backend=sumo["backend"], source=src,
    )
