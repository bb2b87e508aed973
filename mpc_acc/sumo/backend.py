"""Which SUMO to talk to: libsumo in this process (the default) or TraCI over a socket.

SUMO is an optional extra (``pip install 'mpc-acc[sumo]'``); nothing here imports
it before :func:`connect` or :func:`tool` is called, and a missing install is a
one-line :class:`SumoMissingError`.  Both back ends expose the same API
(``api.vehicle.getSpeed``, ``api.simulationStep()``), so the bridge is written
once.  libsumo is a singleton: one simulation per process at a time.  TraCI
runs the real ``sumo`` binary (``sumo-gui`` for ``gui=True``) as a server and
costs 10-30x more per call.
"""

from __future__ import annotations

import importlib
import itertools
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

from mpc_acc.errors import InputError

__all__ = ["BACKENDS", "INSTALL_HINT", "SumoMissingError", "check_loads", "connect", "require", "tool"]

BACKENDS = ("libsumo", "traci")
INSTALL_HINT = "pip install 'mpc-acc[sumo]'"
_labels = itertools.count()


class SumoMissingError(InputError):
    """SUMO (or one of its Python modules or tools) is not installed."""


def require(backend: str = "libsumo") -> Any:
    """Import and return the Python module of ``backend``.

    Parameters
    ----------
    backend : {"libsumo", "traci"}
        The SUMO interface.

    Returns
    -------
    module
        ``libsumo`` or ``traci``.

    Raises
    ------
    SumoMissingError
        If the module cannot be imported.
    InputError
        If ``backend`` is not one of :data:`BACKENDS`.
    """
    if backend not in BACKENDS:
        raise InputError(f"sumo backend = {backend!r} is out of range (allowed: one of {', '.join(BACKENDS)})")
    try:
        return importlib.import_module(backend)
    except ImportError:
        raise SumoMissingError(f"SUMO is not installed (no module {backend!r}): {INSTALL_HINT}") from None


def tool(name: str) -> str:
    """The path of a SUMO program (``sumo``, ``sumo-gui``, ``netconvert``).

    Looked up in the ``eclipse-sumo`` wheel first, then ``$SUMO_HOME/bin``, then ``PATH``.

    Raises
    ------
    SumoMissingError
        If it is nowhere.
    """
    homes: list[str] = []
    try:
        homes.append(str(importlib.import_module("sumo").SUMO_HOME))
    except (ImportError, AttributeError):
        pass
    if os.environ.get("SUMO_HOME"):
        homes.append(os.environ["SUMO_HOME"])
    for home in homes:
        path = Path(home) / "bin" / name
        if path.is_file():
            return str(path)
    found = shutil.which(name)
    if found is None:
        raise SumoMissingError(f"SUMO's {name} is not installed: {INSTALL_HINT}")
    return found


def connect(args: list[str], backend: str = "libsumo", gui: bool = False) -> Any:
    """Start SUMO with the command-line ``args`` and return its API object.

    Parameters
    ----------
    args : list of str
        SUMO options (``-n net.xml -r routes.xml --step-length 0.1 ...``).
    backend : {"libsumo", "traci"}
        In-process libsumo or a TraCI socket to the ``sumo`` binary.
    gui : bool
        Run ``sumo-gui`` (TraCI only: the libsumo wheel has no GUI).

    Returns
    -------
    object
        Has ``vehicle``, ``simulation``, ``simulationStep()`` and ``close()``.
    """
    if gui and backend != "traci":
        raise InputError("--gui needs the traci backend (--backend traci): libsumo has no GUI")
    module = require(backend)
    if backend == "libsumo":
        module.start(["sumo", *args])
        return module
    label = f"mpc-acc-{os.getpid()}-{next(_labels)}"
    binary = tool("sumo-gui" if gui else "sumo")
    module.start([binary, *args, *(["--start", "--quit-on-end"] if gui else [])], label=label)
    return module.getConnection(label)


def check_loads(args: list[str], source: str | None) -> None:
    """Load the files of ``args`` in a separate ``sumo`` process and stop at once.

    SUMO 1.28 crashes (a segmentation fault, in libsumo too: the whole Python process)
    on some malformed files, e.g. a truncated net; the user's own files are tried
    here first, where a crash is only an exit status.

    Raises
    ------
    InputError
        If SUMO does not load them, with its last message.
    """
    done = subprocess.run([tool("sumo"), *args, "--end", "0"], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        lines = [ln.strip() for ln in (done.stderr + done.stdout).splitlines() if ln.strip()]
        why = lines[-1] if lines else f"it crashed (exit status {done.returncode})"
        raise InputError(f"{source}: SUMO refused the scenario's files: {why}")
