"""The generated roads: a straight single-lane road and a ring, built by SUMO's ``netconvert``.

Both are written as plain XML (nodes and edges) and converted once per run; the
edges carry an explicit ``length`` and the net has no internal junction lanes,
so a lane position is the distance along the road exactly (the ring is
``length`` long to the metre, whatever its polygon).
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

from mpc_acc.errors import InputError
from mpc_acc.sumo.backend import tool

__all__ = ["RING_EDGES", "ring_road", "straight_road"]

RING_EDGES = 4
"""Edges of the ring (a route must have at least two; four keep each arc gentle)."""
_ARC_POINTS = 16  # shape points per ring edge: only the drawing, the length is explicit


def _convert(folder: Path, name: str, nodes: str, edges: str) -> Path:
    nod, edg, net = folder / f"{name}.nod.xml", folder / f"{name}.edg.xml", folder / f"{name}.net.xml"
    nod.write_text(f"<nodes>\n{nodes}</nodes>\n", encoding="utf-8")
    edg.write_text(f"<edges>\n{edges}</edges>\n", encoding="utf-8")
    cmd = [tool("netconvert"), "--node-files", str(nod), "--edge-files", str(edg), "-o", str(net),
           "--no-internal-links", "--no-turnarounds", "--no-warnings", "--output.street-names", "false"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise InputError(f"netconvert failed on the {name} road: {done.stderr.strip().splitlines()[-1:]}")
    return net


def straight_road(folder: Path, length: float, speed: float) -> Path:
    """A straight single-lane road, edge ``road`` from x = 0 to ``length``.

    Parameters
    ----------
    folder : Path
        Where the files go.
    length : float
        Road length [m].
    speed : float
        Lane speed limit [m/s].

    Returns
    -------
    Path
        The ``.net.xml`` file.
    """
    nodes = f'  <node id="start" x="0" y="0"/>\n  <node id="end" x="{length!r}" y="0"/>\n'
    edges = f'  <edge id="road" from="start" to="end" numLanes="1" speed="{speed!r}" length="{length!r}"/>\n'
    return _convert(folder, "straight", nodes, edges)


def ring_road(folder: Path, length: float, speed: float) -> Path:
    """A single-lane ring of circumference ``length`` [m]: edges ``e0`` ... ``e3``, each a quarter.

    The arguments and the result are those of :func:`straight_road`; the ring is
    driven counter-clockwise.
    """
    radius = length / (2.0 * math.pi)

    def point(frac: float) -> str:
        ang = 2.0 * math.pi * frac
        return f"{radius * math.cos(ang):.4f},{radius * math.sin(ang):.4f}"

    n = RING_EDGES
    nodes = "".join(f'  <node id="n{i}" x="{point(i / n).split(",")[0]}" y="{point(i / n).split(",")[1]}" '
                    f'type="priority"/>\n' for i in range(n))
    edges = ""
    for i in range(n):
        shape = " ".join(point((i + m / _ARC_POINTS) / n) for m in range(_ARC_POINTS + 1))
        edges += (f'  <edge id="e{i}" from="n{i}" to="n{(i + 1) % n}" numLanes="1" speed="{speed!r}" '
                  f'length="{length / n!r}" shape="{shape}"/>\n')
    return _convert(folder, "ring", nodes, edges)
