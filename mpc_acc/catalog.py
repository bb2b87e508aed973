"""The shipped problem files, installed with the package and addressable by name.

The repository's ``problems/`` folder is the source; the package reaches it as
``mpc_acc/problems`` (a link in a checkout, a copy in a wheel), so a name such
as ``leader_brake`` works in any directory, and a path still works::

    resolve("leader_brake")          # .../mpc_acc/problems/leader_brake.toml
    resolve("my/own.toml")           # Path("my/own.toml"), as given
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ShippedProblem", "approach_names", "resolve", "scenario_names", "shipped", "shipped_dir", "shipped_path"]


def shipped_dir() -> Path:
    """The folder of the shipped TOML files."""
    return Path(str(importlib.resources.files("mpc_acc").joinpath("problems")))


@dataclass(frozen=True)
class ShippedProblem:
    """One shipped problem file.

    Attributes
    ----------
    name : str
        The file's stem, by which it can be named (``leader_brake``).
    kind : {"approach", "scenario"}
        An approach problem (``mpc-acc solve``) or a closed-loop scenario (``mpc-acc simulate``).
    description : str
        The ``[problem] description`` line.
    path : Path
        Where it is installed.
    """

    name: str
    kind: str
    description: str
    path: Path


def _read(path: Path) -> ShippedProblem:
    import tomllib

    with path.open("rb") as fh:
        data = tomllib.load(fh)
    kind = "scenario" if ("simulation" in data or "controller" in data) else "approach"
    desc = str(data.get("problem", {}).get("description", ""))
    return ShippedProblem(name=path.stem, kind=kind, description=desc, path=path)


def shipped() -> list[ShippedProblem]:
    """Every shipped problem file, sorted by name."""
    return [_read(p) for p in sorted(shipped_dir().glob("*.toml"))]


def approach_names() -> list[str]:
    """Names of the shipped approach problems."""
    return [s.name for s in shipped() if s.kind == "approach"]


def scenario_names() -> list[str]:
    """Names of the shipped closed-loop scenarios."""
    return [s.name for s in shipped() if s.kind == "scenario"]


def shipped_path(name: str) -> Path:
    """The installed file of the shipped problem ``name`` (``.toml`` optional)."""
    return shipped_dir() / (name if name.endswith(".toml") else f"{name}.toml")


def resolve(file: str | Path) -> Path:
    """``file`` as a path: itself when it exists or names a folder, else the shipped problem of that name.

    A name that is neither leaves the path as given, so that the loader's
    "no such file" error names what the user typed.
    """
    p = Path(file)
    if p.exists() or len(p.parts) != 1:
        return p
    cand = shipped_path(p.name)
    return cand if cand.is_file() else p
