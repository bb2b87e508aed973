"""SUMO route files for the generated roads: vehicle types, routes and the vehicles with their start."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

__all__ = ["RouteSpec", "VehicleSpec", "write_routes"]


@dataclass(frozen=True)
class RouteSpec:
    """A route: its edges, driven ``repeat`` more times (a ring)."""

    id: str
    edges: tuple[str, ...]
    repeat: int = 0


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle departing at t = 0.

    Attributes
    ----------
    id, vtype, route : str
        Its id, vehicle type and route.
    pos : float
        Departure position of the front bumper on the route's first edge [m].
    speed : float
        Departure speed [m/s].
    """

    id: str
    vtype: str
    route: str
    pos: float
    speed: float


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(float(value))  # shortest exact text of the double (np.float64 too)
    return str(value)


def _attrs(items: Mapping[str, object]) -> str:
    return " ".join(f"{k}={quoteattr(_text(v))}" for k, v in items.items())


def write_routes(path: Path, vtypes: Mapping[str, Mapping[str, object]], routes: Sequence[RouteSpec],
                 vehicles: Sequence[VehicleSpec]) -> Path:
    """Write a route file.

    Every vehicle departs at 0 exactly where it is told (``insertionChecks="none"``:
    the scenario, not SUMO's insertion rules, sets the initial gaps).

    Parameters
    ----------
    path : Path
        The ``.rou.xml`` file to write.
    vtypes : mapping
        Type id -> SUMO vType attributes (``carFollowModel``, ``length``, ...).
    routes : sequence of RouteSpec
        The routes.
    vehicles : sequence of VehicleSpec
        The vehicles, in the order SUMO inserts them.

    Returns
    -------
    Path
        ``path``.
    """
    lines = ["<routes>"]
    lines += [f"  <vType {_attrs({'id': vid, **attrs})}/>" for vid, attrs in vtypes.items()]
    for r in routes:
        rep = {"repeat": r.repeat} if r.repeat else {}
        lines.append(f"  <route {_attrs({'id': r.id, 'edges': ' '.join(r.edges), **rep})}/>")
    for v in vehicles:
        lines.append(f"  <vehicle {_attrs({'id': v.id, 'type': v.vtype, 'route': v.route, 'depart': '0'})} "
                     f"{_attrs({'departPos': v.pos, 'departSpeed': v.speed, 'insertionChecks': 'none'})}/>")
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
