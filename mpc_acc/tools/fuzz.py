"""Mutation fuzzing of problem and scenario files through the command line.

Every mutation must end in success (exit 0, or 3 for a solver that reports
failure) or in a one-line error with exit status 2; a traceback (an exception
escaping the entry point) or any other status is a failure.

The entry point is a parameter (``main(argv) -> status``; the scripts pass
:func:`mpc_acc.cli.main`): the CLI sits above the tools layer and delegates to
it, so this module does not import it.
"""

from __future__ import annotations

import contextlib
import io
import random
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["EntryPoint", "FuzzOutcome", "Mutation", "fuzz", "mutations", "run_mutation"]

EntryPoint = Callable[[Sequence[str]], int | None]
"""A command-line entry point: ``main(argv)`` returns the exit status (``None`` for 0) or raises SystemExit."""

BAD_VALUES: tuple[Any, ...] = (
    "nan", "inf", "-inf", -1, 0, -1e308, 1e308, 1e12, -0.0, 3, '"text"', "true", "[1, 2]", "{ a = 1 }",
    '"none"', '"jis-d0801"', '"udds"', '"mpc-qp"', '""', "1979-05-27",
)


@dataclass(frozen=True)
class Mutation:
    """One mutated input: file bytes (or ``None`` to keep the original) and extra CLI arguments."""

    name: str
    base: str
    command: str
    content: bytes | None
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class FuzzOutcome:
    """What one mutation did."""

    mutation: Mutation
    status: int | None
    clean: bool
    error: str


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def _dump(data: dict[str, Any]) -> str:
    lines = []
    for sec, fields in data.items():
        if not isinstance(fields, dict):
            lines.append(f"{sec} = {fields}")
            continue
        lines.append(f"[{sec}]")
        for k, v in fields.items():
            lines.append(f"{k} = {v if isinstance(v, _Raw) else _toml_value(v)}")
    return "\n".join(lines) + "\n"


class _Raw(str):
    """A value written to TOML as-is."""


def mutations(files: list[Path], count: int, seed: int = 0) -> Iterator[Mutation]:
    """``count`` mutations of ``files`` (problem files use ``solve``, scenario files ``simulate``)."""
    rng = random.Random(seed)
    parsed = []
    for f in files:
        text = f.read_text(encoding="utf-8")
        data = tomllib.loads(text)
        cmd = "simulate" if "simulation" in data or "controller" in data else "solve"
        parsed.append((f, text, data, cmd))
    short = ("--set", "simulation.duration=1.0", "--controller", "minjerk")
    for i in range(count):
        f, text, data, cmd = parsed[rng.randrange(len(parsed))]
        base = f.name
        extra = short if cmd == "simulate" else ()
        kind = rng.randrange(11)
        sec = rng.choice(list(data))
        fields = data[sec]
        key = rng.choice(list(fields)) if isinstance(fields, dict) and fields else None
        mut = {s: dict(v) if isinstance(v, dict) else v for s, v in data.items()}
        if kind == 0 and key is not None:  # a bad value
            mut[sec][key] = _Raw(str(rng.choice(BAD_VALUES)))
            yield Mutation(f"{i}:value {sec}.{key}", base, cmd, _dump(mut).encode(), extra)
        elif kind == 1 and key is not None:  # missing key
            del mut[sec][key]
            yield Mutation(f"{i}:missing {sec}.{key}", base, cmd, _dump(mut).encode(), extra)
        elif kind == 2:  # extra key or section
            if rng.random() < 0.5:
                mut[sec][f"bogus_{i}"] = 1.0
            else:
                mut[f"bogus_{i}"] = {"x": 1}
            yield Mutation(f"{i}:extra", base, cmd, _dump(mut).encode(), extra)
        elif kind == 3:  # a whole section removed or replaced by a scalar
            if rng.random() < 0.5:
                del mut[sec]
            else:
                mut[sec] = _Raw("3")
            yield Mutation(f"{i}:section {sec}", base, cmd, _dump(mut).encode(), extra)
        elif kind == 4:  # truncated text
            cut = rng.randrange(len(text))
            yield Mutation(f"{i}:truncated at {cut}", base, cmd, text[:cut].encode(), extra)
        elif kind == 5:  # binary garbage
            yield Mutation(f"{i}:binary", base, cmd, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))),
                           extra)
        elif kind == 6:  # non-UTF-8
            yield Mutation(f"{i}:latin-1", base, cmd, (text + "\n# caf\u00e9\n").encode("latin-1"), extra)
        elif kind == 7:  # empty
            yield Mutation(f"{i}:empty", base, cmd, rng.choice([b"", b"   \n\n", b"\xef\xbb\xbf"]), extra)
        elif kind == 8:  # a bad --set override
            target = f"{sec}.{key}" if key else "driver.p"
            item = rng.choice([f"{target}={rng.choice(BAD_VALUES)}", "nosuch.field=1", f"{target}", "=1",
                               f"{sec}.bogus=2", "driver.p=", "limits.profile=iso-9999", "a.b.c=1",
                               "controller.name=pid", "controller.solver=gurobi", "leader.trace=/no/such.csv"])
            yield Mutation(f"{i}:--set {item}", base, cmd, None, ("--set", item, *extra))
        elif kind == 9:  # unknown names
            if cmd == "simulate":
                mut.setdefault("controller", {})["name"] = rng.choice(["pid", "", "MPC-QP", "mpc_qp"])
            else:
                mut.setdefault("limits", {})["profile"] = rng.choice(["iso", "", "JIS-D0801", "none "])
            yield Mutation(f"{i}:unknown name", base, cmd, _dump(mut).encode(), extra)
        else:  # line noise: a random character replaced
            pos = rng.randrange(len(text))
            noisy = text[:pos] + rng.choice("=[]\"'#\\\x00\u2028{}.,") + text[pos + 1 :]
            yield Mutation(f"{i}:noise at {pos}", base, cmd, noisy.encode(), extra)


def run_mutation(m: Mutation, workdir: Path, files: dict[str, Path], main: EntryPoint) -> FuzzOutcome:
    """Run one mutation through the entry point ``main``; never raises.

    Parameters
    ----------
    m : Mutation
        The mutation.
    workdir : Path
        Where the mutated file is written.
    files : dict
        File name -> path of the unmutated files (for mutations of the arguments only).
    main : callable
        The entry point, ``main(argv) -> status`` (:func:`mpc_acc.cli.main`).
    """
    entry = main
    if m.content is None:
        path = files[m.base]
    else:
        path = workdir / m.base
        path.write_bytes(m.content)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status: int | None = entry([m.command, str(path), *m.args, "--json"])
    except SystemExit as exc:  # argparse
        status = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:
        return FuzzOutcome(m, None, False, f"{type(exc).__name__}: {exc}")
    text = err.getvalue()
    clean = status in (0, 3) or (status == 2 and text.count("\n") == 1 and "Traceback" not in text)
    return FuzzOutcome(m, status, clean, text.strip())


def fuzz(files: list[Path], count: int, seed: int, workdir: Path, main: EntryPoint) -> list[FuzzOutcome]:
    """Run ``count`` mutations of ``files`` through ``main``; see :func:`run_mutation`.

    Parameters
    ----------
    files : list of Path
        Problem and scenario files to mutate.
    count : int
        Number of mutations.
    seed : int
        Random seed of :func:`mutations`.
    workdir : Path
        Where mutated files are written.
    main : callable
        The entry point, ``main(argv) -> status`` (:func:`mpc_acc.cli.main`: the CLI sits
        above the tools and passes itself in).
    """
    entry = main
    by_name = {f.name: f for f in files}
    return [run_mutation(m, workdir, by_name, entry) for m in mutations(files, count, seed)]
