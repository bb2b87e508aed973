"""Fuzzing of the command line: mutated problem files, and the input and output classes of issue 13.

:func:`fuzz` mutates the shipped files. :func:`fuzz_classes` draws cases from
:data:`CLASSES`: extreme numbers in every numeric field, leader parameter and
controller option (through ``--set``, validated like a file); special, deep
and huge files; trace files with extreme times, speeds and sizes; output
paths that cannot be written; ``--json`` runs of every controller and
solver.  A case fails on any of :data:`PROBLEMS`: a traceback, a hang (past
its timeout), stdout that is not the JSON, NaN reported as success, a wrong
exit status, a refusal that is not one line, a RuntimeWarning on a run that
succeeded, a temporary file left behind.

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
import json
import os
import random
import sys
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "CLASSES",
    "PROBLEMS",
    "Case",
    "CaseOutcome",
    "EntryPoint",
    "FuzzOutcome",
    "Mutation",
    "cases",
    "fuzz",
    "fuzz_classes",
    "mutations",
    "run_case",
    "run_mutation",
]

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


# --------------------------------------------------------------------------------------------------
# The classes of issue 13: every case is one command line with the files it needs, run through the
# entry point in-process (stdout and stderr captured at the file-descriptor level too, a timeout, an
# address-space cap) or, for a file-size limit, as a subprocess.

CLASSES = ("numbers", "files", "traces", "outputs", "json")
"""The case classes, in the order :func:`cases` deals them out."""

PROBLEMS = ("traceback", "hang", "not JSON", "NaN as success", "exit status", "message", "warning", "temp left")
"""What a case can get wrong (:attr:`CaseOutcome.problem`; empty when it ended cleanly)."""

EXTREMES: tuple[float, ...] = (
    5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e-12, 1e-9, 1e-6, 1e-3, 0.0, -0.0, 0.5, 1.0, 7.0,
    99.0, 1e4, 1e6, 1e7, 1e15, 1e308, -1e308, 1.7976931348623157e308, -1.0, -1e-3,
)
"""Numbers around every range's ends: subnormal, tiny, huge, negative."""

CASE_TIMEOUT_S = 60.0
"""Wall time after which a case counts as a hang [s] (the longest legal case runs a few seconds)."""

_SPACE_MARGIN = 3 * 1024**3
"""Address space a case may add to the fuzzing process [bytes] (reading /dev/zero would take it all)."""

_FIFO, _DIR, _DEV_ZERO, _DEV_NULL = "<fifo>", "<dir>", "<dev-zero>", "<dev-null>"
_JSON_FINITE = ("min_gap", "final_gap", "min_accel", "max_accel", "max_abs_jerk", "rms_jerk")
"""Metrics a simulate --json of exit status 0 must report as numbers (a NaN run reports them as null)."""

# scenario per leader profile (the profile's own fields are fuzzed on it)
_PROFILE_SCENARIO = {"braking": "leader_brake", "stop_and_go": "stop_and_go", "sine": "sine_leader",
                     "cut_in": "cut_in", "trace": "udds", "constant": "closed_loop_approach"}
_PROFILE_FIELDS = {
    "braking": ("start", "decel", "final_speed"), "stop_and_go": ("cruise", "decel", "dwell", "go_accel"),
    "sine": ("amplitude", "period"), "cut_in": ("cut_in_time", "cut_in_gap", "new_speed", "accel"),
    "trace": ("trace_max_accel", "trace_max_decel"),
}


@dataclass(frozen=True)
class Case:
    """One command line of a class, with the files it needs.

    Attributes
    ----------
    kind : str
        Its class, one of :data:`CLASSES`.
    name : str
        What it tries.
    argv : tuple of str
        The arguments; ``{dir}`` stands for the case's own folder.
    files : tuple of (str, bytes or str)
        Files made in that folder first: bytes are written; ``"<fifo>"``,
        ``"<dir>"``, ``"<dev-zero>"`` and ``"<dev-null>"`` make a FIFO, a folder
        and links to ``/dev/zero`` and ``/dev/null`` (never the devices' own
        paths: code that renames onto a path replaces a link, not a device).
    fsize : int or None
        A file-size limit (RLIMIT_FSIZE) [bytes]; the case then runs as a subprocess.
    expect : tuple of int
        The exit statuses that are right for it.
    """

    kind: str
    name: str
    argv: tuple[str, ...]
    files: tuple[tuple[str, bytes | str], ...] = ()
    fsize: int | None = None
    expect: tuple[int, ...] = (0, 2, 3)


@dataclass(frozen=True)
class CaseOutcome:
    """What one case did: its exit status and the first problem found (``""``: none)."""

    case: Case
    status: int | None
    problem: str
    detail: str

    @property
    def clean(self) -> bool:
        """Whether the case ended without any of :data:`PROBLEMS`."""
        return not self.problem


def _short(extra: tuple[str, ...], rng: random.Random) -> tuple[str, ...]:
    """A short minjerk run (or mpc-qp at times): the cases test the inputs, not the controller."""
    ctrl = "mpc-qp" if rng.random() < 0.25 else "minjerk"
    return ("--controller", ctrl, "--set", f"simulation.duration={rng.choice((1, 5, 30))}", *extra)


def _number_case(rng: random.Random, i: int) -> Case:
    from mpc_acc.approach.problem import APPROACH_SCHEMA
    from mpc_acc.closedloop.scenario import SCENARIO_SCHEMA

    value = rng.choice(EXTREMES)
    text = repr(value) if rng.random() < 0.8 else f"{value:.17g}"
    pick = rng.random()
    if pick < 0.2:  # an approach problem
        sec = rng.choice([s for s in APPROACH_SCHEMA if s not in ("problem", "limits")])
        fld = rng.choice([f for f, spec in APPROACH_SCHEMA[sec].items() if spec.kind == "float"])
        base = rng.choice(("paper_approach", "accelerating_leader", "hard_approach"))
        return Case("numbers", f"{i}:solve {base} {sec}.{fld}={text}",
                    ("solve", base, "--set", f"{sec}.{fld}={text}", "--json"))
    if pick < 0.5:  # a leader profile's own field, on a scenario with that profile
        prof = rng.choice(list(_PROFILE_FIELDS))
        fld = rng.choice(_PROFILE_FIELDS[prof])
        base = _PROFILE_SCENARIO[prof]
        return Case("numbers", f"{i}:simulate {base} leader.{fld}={text}",
                    ("simulate", base, "--set", f"leader.{fld}={text}", *_short(("--json",), rng)))
    if pick < 0.8:  # any numeric field of a scenario
        sec = rng.choice([s for s, fs in SCENARIO_SCHEMA.items() if any(f.kind in ("float", "int")
                                                                         for f in fs.values())])
        fld = rng.choice([f for f, spec in SCENARIO_SCHEMA[sec].items() if spec.kind in ("float", "int")])
        base = rng.choice(list(_PROFILE_SCENARIO.values()))
        if sec == "simulation":  # the run's own length: no short cap on top
            extra: tuple[str, ...] = ("--controller", "minjerk", "--json")
        else:
            extra = _short(("--json",), rng)
        return Case("numbers", f"{i}:simulate {base} {sec}.{fld}={text}",
                    ("simulate", base, *extra, "--set", f"{sec}.{fld}={text}"))
    from mpc_acc.controllers import options_class  # a controller option

    ctrl = rng.choice(("mpc-qp", "mpc-qp", "minjerk", "gm", "helly", "idm"))
    rows = [r for r in options_class(ctrl).describe() if r[1] in ("float", "int")]
    opt = rng.choice(rows)[0]
    solver = ("--set", f"controller.solver={rng.choice(('ipm', 'osqp'))}") if ctrl == "mpc-qp" else ()
    return Case("numbers", f"{i}:simulate {ctrl} option {opt}={text}",
                ("simulate", "leader_brake", "--controller", ctrl, "--set", "simulation.duration=5", *solver,
                 "--set", f"controller.options.{opt}={text}", "--json"))


def _file_case(rng: random.Random, i: int) -> Case:
    depth = rng.choice((200, 999, 1000, 5000, 100_000))
    specials: list[tuple[str, bytes | str]] = [
        ("deep array", ("a = " + "[" * depth + "]" * depth + "\n").encode()),
        ("deep inline table", ("a = " + "{b = " * depth + "1" + "}" * depth + "\n").encode()),
        ("deep tables", ("[" + ".".join(["t"] * depth) + "]\n").encode()),
        ("fifo", _FIFO), ("/dev/zero", _DEV_ZERO), ("directory", _DIR),
        ("2 MB of comments", b"# x\n" * 500_000), ("1 MB value", b'x = "' + b"y" * 1_000_000 + b'"\n'),
        ("NUL bytes", b"\x00" * 4096), ("empty", b""), ("long key", b"a" * 100_000 + b" = 1\n"),
    ]
    what, content = rng.choice(specials)
    if rng.random() < 0.5:  # as the problem file
        cmd = rng.choice(("solve", "simulate"))
        extra = ("--json",) if rng.random() < 0.5 else ()
        return Case("files", f"{i}:{cmd} FILE = {what}", (cmd, "{dir}/input.toml", *extra),
                    (("input.toml", content),), expect=(2,))
    return Case("files", f"{i}:leader.trace = {what}",
                ("simulate", "udds", "--set", "leader.trace={dir}/input.toml", "--controller", "minjerk"),
                (("input.toml", content),), expect=(2,))


def _trace_case(rng: random.Random, i: int) -> Case:
    t_end = rng.choice(("1e7", "1e15", "1e308", "-1e308", "86400", "86401", "3.6e4", "inf", "nan", "1e-300"))
    v = rng.choice(("1", "70", "70.0001", "1e308", "-1e308", "inf", "nan", "5e-324", "250"))
    unit = rng.choice(("v", "speed_kph", "speed_mph"))
    kind = rng.randrange(4)
    if kind == 0:
        body = f"t,{unit}\n0,1\n{t_end},{v}\n"
    elif kind == 1:
        body = f"t,{unit}\n-1e308,{v}\n0,1\n{t_end},1\n"
    elif kind == 2:  # many rows
        rows = rng.choice((1000, 100_000, 1_000_002))
        body = f"t,{unit}\n" + "".join(f"{k},{v}\n" for k in range(rows))
    else:  # a long trace at a short step: the sample cap
        body = f"t,{unit}\n0,1\n{rng.choice(('3.6e4', '8.64e4', '1000'))},2\n"
    dt = rng.choice(("0.1", "0.01", "0.001"))
    return Case("traces", f"{i}:trace kind {kind} t_end {t_end} {unit} {v} dt {dt}",
                ("simulate", "udds", "--set", "leader.trace={dir}/trace.csv", "--set", f"simulation.dt={dt}",
                 "--set", "simulation.duration=2", "--controller", "minjerk", "--json"),
                (("trace.csv", body.encode()),))


def _output_case(rng: random.Random, i: int) -> Case:
    option = rng.choice(("--csv", "--plot"))
    targets: list[tuple[str, tuple[tuple[str, bytes | str], ...], tuple[int, ...]]] = [
        ("{dir}", (), (2,)), ("", (), (2,)), ("{dir}/out.x/", (), (2,)), ("/proc/mpc_acc_fuzz.csv", (), (2,)),
        ("/proc/self/status", (), (2,)), ("{dir}/" + "n" * 300, (), (2,)), ("{dir}/" + "n" * 250, (), (0,)),
        ("{dir}/missing/out.csv", (), (2,)), ("{dir}/afile/out.csv", (("afile", b"x"),), (2,)),
        # Devices through links of the case's own: code that renames onto the path then replaces the
        # link, never the device (a fuzzer run as root against such code must not replace /dev/null).
        ("{dir}/null", (("null", _DEV_NULL),), (2,)), ("{dir}/zero", (("zero", _DEV_ZERO),), (2,)),
        ("{dir}/fifo", (("fifo", _FIFO),), (2,)),
        ("{dir}/sub", (("sub", _DIR),), (2,)), ("{dir}/ok.out", (), (0,)),
        ("{dir}/old.out", (("old.out", b"previous\n"),), (0,)),
    ]
    target, files, expect = rng.choice(targets)
    fsize = None
    if rng.random() < 0.15:  # a file-size limit: the write fails with EFBIG
        target, files, expect, fsize = "{dir}/big.out", (), (2,), 2048
    if rng.random() < 0.1:
        return Case("outputs", f"{i}:reproduce --out {target[:40]}", ("reproduce", "--out", "{dir}/afile"),
                    (("afile", b"x"),), expect=(2,))
    cmd = rng.choice(("solve", "simulate"))
    if cmd == "solve":
        argv: tuple[str, ...] = ("solve", "paper_approach", option, target)
    else:
        argv = ("simulate", "closed_loop_approach", "--controller", "minjerk", "--set", "simulation.duration=3",
                option, target)
    return Case("outputs", f"{i}:{cmd} {option} {target[:40]!r}{' fsize' if fsize else ''}", argv, files,
                fsize=fsize, expect=expect)


def _json_case(rng: random.Random, i: int) -> Case:
    pick = rng.random()
    if pick < 0.1:
        return Case("json", f"{i}:list", ("list", "--json"), expect=(0,))
    if pick < 0.25:
        base = rng.choice(("paper_approach", "accelerating_leader", "hard_approach"))
        method = rng.choice(("closed-form", "collocation"))
        return Case("json", f"{i}:solve {base} {method}", ("solve", base, "--method", method, "--json"))
    base = rng.choice(("closed_loop_approach", "leader_brake", "stop_and_go", "sine_leader", "cut_in", "udds",
                       "us06", "real_trip"))
    ctrl = rng.choice(("mpc-qp", "mpc-qp", "mpc-qp", "mpc-nlp", "minjerk", "gm", "helly", "idm"))
    extra: list[str] = ["--set", f"simulation.duration={rng.choice((2, 5, 10))}"]
    if ctrl == "mpc-qp":
        extra += ["--set", f"controller.solver={rng.choice(('ipm', 'osqp', 'osqp-qpsolvers', 'clarabel'))}"]
        if rng.random() < 0.5:  # options that make the solvers work hard or fail
            opt, val = rng.choice((("max_iter", "1"), ("rho", "1e-6"), ("sigma", "1e3"), ("eps", "1"),
                                   ("banded", "false"), ("fast_path", "false"), ("step_budget", "0.001"),
                                   ("ipm_max_iter", "1")))
            extra += ["--set", f"controller.options.{opt}={val}"]
        extra += ["--set", f"controller.horizon={rng.choice((2, 5, 50, 200))}"]
    return Case("json", f"{i}:simulate {base} {ctrl} {' '.join(extra[1::2])}",
                ("simulate", base, "--controller", ctrl, *extra, "--json"))


_MAKERS: dict[str, Callable[[random.Random, int], Case]] = {
    "numbers": _number_case, "files": _file_case, "traces": _trace_case, "outputs": _output_case,
    "json": _json_case,
}


def cases(count: int, seed: int = 0, kinds: Sequence[str] = CLASSES) -> Iterator[Case]:
    """``count`` cases dealt out over ``kinds`` in turn (each drawn at random within its class).

    Parameters
    ----------
    count : int
        Number of cases.
    seed : int, optional
        Random seed: the same seed gives the same cases.
    kinds : sequence of str, optional
        The classes to draw from (:data:`CLASSES`).
    """
    rng = random.Random(seed)
    for i in range(count):
        yield _MAKERS[kinds[i % len(kinds)]](rng, i)


class _Timeout(BaseException):
    """A case ran past its time (a BaseException, so that no ``except Exception`` of the code under test hides it)."""


def _make_files(case: Case, folder: Path) -> None:
    for name, content in case.files:
        path = folder / name
        if content == _FIFO:
            os.mkfifo(path)
        elif content == _DIR:
            path.mkdir()
        elif content in (_DEV_ZERO, _DEV_NULL):
            path.symlink_to("/dev/zero" if content == _DEV_ZERO else "/dev/null")
        elif isinstance(content, bytes):
            path.write_bytes(content)


def _vm_size() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return None


@contextlib.contextmanager
def _bounded(timeout: float) -> Iterator[None]:
    """Raise :class:`_Timeout` after ``timeout`` s, and cap the address space a case may add."""
    import resource
    import signal

    def on_alarm(signum: int, frame: object) -> None:
        raise _Timeout

    old_alarm = signal.signal(signal.SIGALRM, on_alarm)
    old_as = resource.getrlimit(resource.RLIMIT_AS)
    vm = _vm_size()
    if vm is not None and old_as[0] == resource.RLIM_INFINITY:
        resource.setrlimit(resource.RLIMIT_AS, (vm + _SPACE_MARGIN, old_as[1]))
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old_alarm)
        resource.setrlimit(resource.RLIMIT_AS, old_as)


@contextlib.contextmanager
def _captured_fds() -> Iterator[tuple[io.StringIO, io.StringIO, list[str]]]:
    """Capture stdout and stderr at the Python and at the file-descriptor level (C libraries write there).

    Yields the Python-level buffers and a list that receives, on exit, the
    descriptor-level texts of fd 1 and fd 2.
    """
    import tempfile

    out, err = io.StringIO(), io.StringIO()
    fd_texts: list[str] = []
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = [os.dup(1), os.dup(2)]
    os.dup2(files[0].fileno(), 1)
    os.dup2(files[1].fileno(), 2)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            yield out, err, fd_texts
    finally:
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None).fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
        for fh in files:
            fh.seek(0)
            fd_texts.append(fh.read().decode("utf-8", "replace"))
            fh.close()


def _nan_as_success(case: Case, doc: Any) -> str:
    """What a status-0 JSON reports as a number that is not one (a NaN run prints null)."""
    if not isinstance(doc, dict):
        return ""
    if case.argv[0] == "simulate":
        metrics = doc.get("metrics", {})
        missing = [k for k in _JSON_FINITE if not isinstance(metrics.get(k), int | float)]
        if missing:
            return f"metrics {', '.join(missing)} not numbers"
        if doc.get("collision") and metrics["min_gap"] > 0.0:
            return f"collision with min_gap {metrics['min_gap']} > 0"
    if case.argv[0] == "solve":
        missing = [k for k in ("tf", "cost") if not isinstance(doc.get(k), int | float)]
        if missing:
            return f"{', '.join(missing)} not numbers"
    return ""


def _judge(case: Case, argv: list[str], status: int | None, stdout: str, stderr: str, warned: list[str],
           folder: Path) -> tuple[str, str]:
    """The first problem of a finished case and its detail."""
    if "Traceback" in stderr:
        return "traceback", stderr.strip().splitlines()[-1]
    if status not in case.expect:
        return "exit status", f"status {status}, expected {case.expect}: {stderr.strip()[:300]}"
    lines = stderr.strip().splitlines()
    if status == 2 and len(lines) != 1:
        return "message", f"{len(lines)} lines on stderr: {stderr.strip()[:300]}"
    if "--json" in argv and status in (0, 3) and (status == 0 or stdout.strip()):
        try:
            doc = json.loads(stdout)
        except ValueError:
            return "not JSON", stdout[:200]
        if status == 0 and (why := _nan_as_success(case, doc)):
            return "NaN as success", why
    if status == 0 and warned:
        return "warning", warned[0]
    left = sorted(p.name for p in folder.rglob(".*.tmp"))
    if left:
        return "temp left", ", ".join(left)
    return "", stderr.strip()[:200]


def run_case(case: Case, workdir: Path, main: EntryPoint, command: Sequence[str] = (),
             timeout: float = CASE_TIMEOUT_S) -> CaseOutcome:
    """Run one case; never raises.

    Parameters
    ----------
    case : Case
        The case.
    workdir : Path
        A folder of its own is made in it.
    main : callable
        The entry point, ``main(argv) -> status``.
    command : sequence of str, optional
        The command line of the same entry point as a program (``python -m
        mpc_acc.cli``), for the cases with a file-size limit; without it they
        are skipped (reported clean, status None).
    timeout : float, optional
        Wall time after which the case is a hang [s].
    """
    import subprocess
    import warnings

    folder = workdir / f"case{case.name.partition(':')[0]}"
    folder.mkdir(parents=True, exist_ok=True)
    _make_files(case, folder)
    argv = [a.replace("{dir}", str(folder)) for a in case.argv]
    if case.fsize is not None:
        if not command:
            return CaseOutcome(case, None, "", "skipped: no command for a subprocess")
        import resource

        limit = case.fsize

        def cap() -> None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

        try:
            proc = subprocess.run([*command, *argv], capture_output=True, text=True, timeout=timeout,
                                  preexec_fn=cap, check=False)
        except subprocess.TimeoutExpired:
            return CaseOutcome(case, None, "hang", f"more than {timeout:g} s")
        problem, detail = _judge(case, argv, proc.returncode, proc.stdout, proc.stderr, [], folder)
        return CaseOutcome(case, proc.returncode, problem, detail)
    status: int | None = None
    fd_texts: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            with _captured_fds() as (out, err, fd_texts), _bounded(timeout):
                try:
                    status = main(argv) or 0
                except SystemExit as exc:  # argparse
                    status = exc.code if isinstance(exc.code, int) else 2
        except _Timeout:
            return CaseOutcome(case, None, "hang", f"more than {timeout:g} s")
        except BaseException as exc:  # anything escaping the entry point is a traceback
            return CaseOutcome(case, None, "traceback", f"{type(exc).__name__}: {str(exc)[:300]}")
    warned = [f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught
              if issubclass(w.category, RuntimeWarning)]
    stdout = out.getvalue() + fd_texts[0]
    stderr = err.getvalue() + fd_texts[1]
    problem, detail = _judge(case, argv, status, stdout, stderr, warned, folder)
    return CaseOutcome(case, status, problem, detail)


def fuzz_classes(count: int, seed: int, workdir: Path, main: EntryPoint, command: Sequence[str] = (),
                 kinds: Sequence[str] = CLASSES, timeout: float = CASE_TIMEOUT_S) -> list[CaseOutcome]:
    """Run ``count`` cases of :func:`cases` through ``main``; see :func:`run_case`.

    Parameters
    ----------
    count : int
        Number of cases, dealt out over ``kinds``.
    seed : int
        Random seed.
    workdir : Path
        Where the cases' folders are made.
    main : callable
        The entry point (:func:`mpc_acc.cli.main`).
    command : sequence of str, optional
        The same entry point as a program, for the file-size-limit cases.
    kinds : sequence of str, optional
        The classes (:data:`CLASSES`).
    timeout : float, optional
        Per-case wall time before a case counts as a hang [s].

    Returns
    -------
    list of CaseOutcome
        One per case, in order.
    """
    return [run_case(c, workdir, main, command, timeout) for c in cases(count, seed, kinds)]
