"""The ``mpc-acc`` command line.

Exit status: 0 success; 2 bad input or an output that cannot be written (a
one-line message, no traceback); 3 the solver did not converge, a
verification failed, ``simulate``'s controller failed on more than
:data:`~mpc_acc.closedloop.result.MAX_FAILURE_SHARE` (1 %) of its steps (the
result is still printed), or a run stopped on a non-finite state; 130
interrupted (SIGINT), 143 terminated (SIGTERM; output files are the previous
ones or complete). ``mpc-acc bench`` exits with 1 when a behaviour check
against do-mpc failed (the report is still written).

With ``--json`` stdout carries the JSON object only: anything else written to
it while the command runs (a solver library's own messages) goes to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import io
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from mpc_acc.errors import InputError, MpcAccError
from mpc_acc.io import check_output_path, dumps_json, write_csv

__all__ = ["build_parser", "main"]

EXIT_OK = 0
EXIT_INPUT = 2
EXIT_SOLVER = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM

_EPILOG = ("exit status: 0 success; 2 bad input or an output that cannot be written; 3 a solver that did "
           "not converge, a failed verification, simulate's controller failing on more than 1 % of its steps "
           "(the result is still printed), or a run stopped on a non-finite state; 130 interrupted; "
           "143 terminated")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, exit 2
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    p = _Parser(prog="mpc-acc", description="Minimum-jerk adaptive cruise control.", epilog=_EPILOG)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("solve", help="solve one approach problem")
    s.add_argument("file", help="problem file (TOML) or the name of a shipped one (mpc-acc list)")
    s.add_argument("--method", choices=("closed-form", "collocation"), default="closed-form")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override a field of the file (repeatable)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="PNG", help="write headway, speed, acceleration and jerk plots")
    s.add_argument("--csv", metavar="CSV", help="write the sampled trajectory")
    s.add_argument("--samples", type=int, default=601, help="samples on [0, tf] for CSV and plot")
    s.add_argument("--intervals", type=int, default=40, help="collocation intervals N")
    s.add_argument("--degree", type=int, default=3, help="collocation points per interval")
    s.add_argument("--scheme", choices=("legendre", "radau"), default="legendre")
    s.add_argument("--control", choices=("polynomial", "constant"), default="polynomial")
    s.add_argument("--free-tf", type=float, default=None, metavar="W",
                   help="collocation: minimise J + W tf over tf as well")

    v = sub.add_parser("verify", help="collocation against the closed form")
    v.add_argument("files", nargs="*", help="problem files or names (default: the shipped approach problems)")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    m = sub.add_parser("simulate", help="run a closed-loop scenario", epilog=(
        "exit status: 0 success; 2 bad input; 3 the controller's solver failed on more than 1 % of the steps "
        "(each failed step commands the certified fallback; the result is still printed) or the run stopped "
        "on a non-finite leader or follower state"))
    m.add_argument("file", help="scenario file (TOML) or the name of a shipped one (mpc-acc list)")
    m.add_argument("--controller", help="registry name (default: the file's [controller] name)")
    m.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.add_argument("--plot", metavar="PNG", help="write gap, speeds, acceleration, jerk and solve-time plots")
    m.add_argument("--csv", metavar="CSV", help="write the sampled run")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    from mpc_acc.tools.platoon_commands import add_platoon_arguments, add_string_arguments

    add_platoon_arguments(sub.add_parser("platoon", help="run a platoon: a string of followers behind one leader"))
    add_string_arguments(sub.add_parser(
        "string-stability", help="small-signal gain between consecutive vehicles against the period"))
    ls = sub.add_parser("list", help="the shipped problems and scenarios, the controllers and their options")
    ls.add_argument("--options", metavar="CONTROLLER", help="list the options of one controller")
    ls.add_argument("--json", action="store_true", help="print one JSON object")
    r = sub.add_parser("reproduce", help="regenerate the paper's figures and tables")
    r.add_argument("--out", default="reproduction", help="output folder (default: reproduction)")
    r.add_argument("--dt", type=float, default=0.01, help="step of the GM simulation [s]")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    from mpc_acc.tools.bench.runner import add_arguments as add_bench_arguments
    from mpc_acc.tools.fit import add_arguments as add_fit_arguments
    from mpc_acc.tools.sweep import add_arguments as add_sweep_arguments

    add_sweep_arguments(sub.add_parser(
        "sweep", help="run a scenario over a grid of its fields (local processes or a Dask cluster)",
        description="Run FILE at every point of the product of the --grid axes (each section.field=start:stop:count), "
                    "reproducibly (no MPC time budget), serially, on --workers N processes or on --scheduler ADDRESS."))
    add_fit_arguments(sub.add_parser(
        "fit", help="calibrate the driver models on real car-following data (OpenACC or a pair CSV)",
        description="Calibrate minjerk, GM, Helly and IDM in closed loop behind a recorded leader on the spacing "
                    "(calibration part, then validation part), and fit the closed form to each approach episode."))

    add_bench_arguments(sub.add_parser(
        "bench", help="time the controllers against do-mpc, after checking they agree with it",
        description="Time every controller against the do-mpc reference (exit status 1 if a behaviour "
                    "check failed); writes bench.md, bench.json and bench.png."))
    from mpc_acc.sumo.command import add_arguments as add_sumo_arguments

    add_sumo_arguments(sub.add_parser(
        "sumo", help="co-simulate in SUMO: the library's controllers drive SUMO vehicles (extra: sumo)"))
    return p


def _cmd_bench(args: argparse.Namespace) -> int:
    from mpc_acc.tools.bench.runner import run_from_args

    return run_from_args(args)


def _cmd_sumo(args: argparse.Namespace) -> int:
    from mpc_acc.sumo.command import run_from_args

    return run_from_args(args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from mpc_acc.tools.sweep import run_from_args

    return run_from_args(args)


def _cmd_fit(args: argparse.Namespace) -> int:
    from mpc_acc.tools.fit import run_from_args

    return run_from_args(args)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from mpc_acc.tools.reproduce import reproduce

    if not (1e-3 <= args.dt <= 0.1):
        raise InputError(f"--dt = {args.dt} out of range (allowed: [0.001, 0.1] s)")
    rep = reproduce(_output_dir(args.out), dt=args.dt)
    if args.json:
        print(dumps_json(rep))
    else:
        for path in rep["figures"] + rep["tables"]:
            print(f"wrote {path}")
    return EXIT_OK


def _progress_bar(enabled: bool, total: int) -> Any:
    """A tqdm bar when asked for, available and on a terminal; else None."""
    if not enabled or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="step", leave=False)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from mpc_acc.closedloop.result import MAX_FAILURE_SHARE
    from mpc_acc.closedloop.scenario import load_scenario
    from mpc_acc.closedloop.simulation import simulate
    from mpc_acc.tools.plotting import plot_run

    overrides = list(args.overrides)
    if args.controller:
        overrides.append(f"controller.name={args.controller}")
    sc = load_scenario(args.file, overrides)
    _check_outputs(args)
    bar = _progress_bar(not args.json and not args.no_progress and sc.steps > 300, sc.steps)

    def progress(k: int, n: int) -> None:
        if bar is not None:
            bar.update(1)

    try:
        res = simulate(sc, progress=progress if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    if args.csv is not None:
        write_csv(args.csv, res.columns())
    if args.plot is not None:
        plot_run([res], args.plot)
    summary = res.summary()
    if args.json:
        print(dumps_json(summary))
    else:
        m, sv = res.metrics, res.solver
        print(f"{sc.name}  controller={res.controller}  steps={summary['steps']}  dt={sc.dt:g} s")
        for note in res.notes:
            print(f"  note: {note}")
        for k in ("collisions", "min_gap", "min_time_gap", "min_time_gap_settled", "min_ttc", "min_accel",
                  "max_accel", "max_abs_jerk", "rms_jerk", "final_gap", "final_rel_speed", "time_to_settle"):
            val = m.get(k)
            print(f"  {k:22s} {'-' if val is None else _fmt(val)}")
        print(f"  limit violations       {m['limit_violations']['total']}")
        us = {k: sv[f"{k}_step_s"] * 1e6 for k in ("median", "p95", "p99", "max")}
        print(f"  solver: failures {sv['failures']}, fallbacks {sv['fallbacks']}, median step "
              f"{us['median']:.0f} us, p95 {us['p95']:.0f} us, p99 {us['p99']:.0f} us, max {us['max']:.0f} us")
        budget = sv["step_budget_s"]
        if budget is not None:
            print(f"  steps over the {budget * 1e3:.3g} ms budget: {sv['over_budget_steps']} of {sv['steps']}")
    if not res.solver_ok:
        print(f"mpc-acc: the solver failed on {res.solver['failures']} of {res.solver['steps']} steps (more than "
              f"{MAX_FAILURE_SHARE:.0%}; each commanded the certified fallback)", file=sys.stderr)
        return EXIT_SOLVER
    return EXIT_OK


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _cmd_solve(args: argparse.Namespace) -> int:
    from mpc_acc.approach.closed_form import solve_closed_form
    from mpc_acc.approach.collocation import CollocationSettings, solve_collocation
    from mpc_acc.approach.problem import load_approach
    from mpc_acc.approach.trajectory import limit_violations
    from mpc_acc.tools.plotting import plot_approach

    if not 2 <= args.samples <= 1_000_000:
        raise InputError(f"--samples = {args.samples} out of range (allowed: integer in [2, 1000000])")
    ap = load_approach(args.file, args.overrides)
    _check_outputs(args)
    out: dict[str, Any] = {"method": args.method, "problem": ap.name, "limits": ap.limits.name}
    if args.method == "closed-form":
        if args.free_tf is not None:
            raise InputError("--free-tf needs --method collocation")
        t0 = time.perf_counter()
        cf = solve_closed_form(ap, samples=args.samples)
        elapsed = time.perf_counter() - t0
        traj = cf.trajectory
        summary = cf.summary()
        out.update(status="ok", success=True, tf=cf.tf, cost=cf.cost, solve_time_s=elapsed)
        out["coefficients"] = cf.coeffs.tolist()
    else:
        settings = CollocationSettings(
            intervals=args.intervals, degree=args.degree, scheme=args.scheme, control=args.control,
            free_tf=args.free_tf is not None,
        )
        res = solve_collocation(ap, settings, weight=args.free_tf)
        traj = res.dense(np.union1d(np.linspace(0.0, res.tf, args.samples), res.t))
        summary = traj.summary()
        out.update(status=res.status, success=res.success, tf=res.tf, cost=res.cost,
                   solve_time_s=res.solve_time_s, iterations=res.iterations,
                   active_constraints=res.active_constraints, active_intervals=res.active,
                   settings={"intervals": settings.intervals, "degree": settings.degree,
                             "scheme": settings.scheme, "control": settings.control})
        if args.free_tf is not None:
            out["objective"] = res.objective
            out["weight"] = args.free_tf
    out["summary"] = summary
    viol = limit_violations(traj, ap.limits)
    out["limits_ok"] = viol.pop("ok")
    out["limit_excess"] = viol
    if args.csv is not None:
        write_csv(args.csv, traj.columns())
    if args.plot is not None:
        target = ap.target_state(out["tf"])
        xl, _, _ = ap.leader_state(out["tf"])
        plot_approach([(args.method, traj)], ap.limits, args.plot, target_gap=xl - target[0],
                      title=f"{ap.name}: {args.method}, tf = {out['tf']:.3g} s")
    if args.json:
        print(dumps_json(out))
    else:
        print(f"{ap.name}  method={args.method}  status={out['status']}  limits={ap.limits.name}")
        ms = out["solve_time_s"] * 1e3
        print(f"  tf = {_fmt(out['tf'])} s   J = {_fmt(out['cost'])} m^2/s^5   solve {ms:.3g} ms")
        for k, val in summary.items():
            print(f"  {k:16s} {_fmt(val)}")
        if args.method == "collocation":
            print(f"  active: {', '.join(out['active_constraints']) or 'none'}")
        print(f"  limits honoured: {'yes' if out['limits_ok'] else 'no'}")
    return EXIT_OK if out["success"] else EXIT_SOLVER


def _cmd_list(args: argparse.Namespace) -> int:
    from mpc_acc.catalog import shipped
    from mpc_acc.controllers import DESCRIPTIONS, controller_names, options_class

    if args.options:
        rows = options_class(args.options).describe()
        if args.json:
            print(dumps_json({"controller": args.options, "options": [
                {"name": n, "type": k, "default": d, "allowed": a, "doc": doc} for n, k, d, a, doc in rows]}))
        else:
            print(f"options of {args.options} (--set controller.options.NAME=VALUE, or [controller.options]):")
            for n, k, d, a, doc in rows:
                print(f"  {n:24s} {k:6s} default {d!r:10s} {a}: {doc}")
            if not rows:
                print("  (none)")
        return EXIT_OK
    problems = shipped()
    if args.json:
        print(dumps_json({
            "problems": [{"name": s.name, "kind": s.kind, "description": s.description} for s in problems],
            "controllers": [{"name": n, "description": DESCRIPTIONS.get(n, "")} for n in controller_names()]}))
        return EXIT_OK
    for kind, verb in (("approach", "mpc-acc solve NAME"), ("scenario", "mpc-acc simulate NAME")):
        print(f"{kind} problems ({verb}):")
        for s in problems:
            if s.kind == kind:
                print(f"  {s.name:22s} {s.description}")
    print("controllers (--controller NAME; options: mpc-acc list --options NAME):")
    for n in controller_names():
        print(f"  {n:22s} {DESCRIPTIONS.get(n, '')}")
    return EXIT_OK


def _cmd_verify(args: argparse.Namespace) -> int:
    from mpc_acc.approach.verify import verify

    rep = verify(args.files, args.overrides)
    if args.json:
        print(dumps_json(rep))
    else:
        for c in rep["cases"]:
            e = c["max_abs_err"]
            mark = "PASS" if c["passed"] else "FAIL"
            if c["limits_bind"]:
                print(f"{mark} {c['name']}: limits bind (active: {', '.join(c['active'])}); "
                      f"J = {c['cost_collocation']:.6g} >= unconstrained {c['cost_closed_form']:.6g}; "
                      f"worst excess {max(c['violations'].values()):.2g}")
            else:
                print(f"{mark} {c['name']}: max |err| x {e['x']:.2e} m, v {e['v']:.2e} m/s, "
                      f"a {e['a']:.2e} m/s^2, jerk {e['jerk']:.2e} m/s^3")
        conv = rep["convergence"]
        if conv:
            print(f"convergence, piecewise-constant jerk on {conv['case']}:")
            print("   N      err x       err v       err a     order x  order v  order a")
            for row in conv["rows"]:
                e = row["max_abs_err"]
                o = row.get("order") or {}
                ords = "  ".join(f"{o[k]:7.3f}" if o.get(k) is not None else "      -" for k in ("x", "v", "a"))
                print(f"{row['intervals']:5d}  {e['x']:.3e}  {e['v']:.3e}  {e['a']:.3e}  {ords}")
        print("passed" if rep["passed"] else "FAILED")
    return EXIT_OK if rep["passed"] else EXIT_SOLVER


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse a bad ``--csv`` or ``--plot`` path before the run, not after it."""
    for option in ("csv", "plot"):
        value = getattr(args, option, None)
        if value is not None:
            check_output_path(value, f"--{option}")


def _output_dir(value: str) -> str:
    """The ``reproduce --out`` folder, created; refused in one line when it cannot be."""
    from mpc_acc.errors import OutputError

    if value == "":
        raise OutputError("--out '': empty folder name (allowed: a folder)")
    try:
        os.makedirs(value, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"--out {value}: exists and is not a folder (allowed: a folder)") from None
    except OSError as exc:
        raise OutputError(f"--out {value}: cannot create the folder: {exc.strerror}") from None
    return value


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interruption so that every ``finally`` runs (atomic writes remove their temporaries)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


@contextlib.contextmanager
def _signals() -> Iterator[None]:
    """SIGTERM interrupts like SIGINT; SIGXFSZ is ignored, so a write beyond a file-size limit fails with EFBIG.

    The previous handlers come back afterwards (``main`` may run inside a test or
    a fuzzer). Handlers can only be set from the main thread; elsewhere nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    xfsz = getattr(signal, "SIGXFSZ", None)
    old_xfsz = signal.signal(xfsz, signal.SIG_IGN) if xfsz is not None else None
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if xfsz is not None:
            signal.signal(xfsz, old_xfsz)


def _flush_c_stdio() -> None:
    """Flush the C library's stdio buffers (a solver's printf waits there until the process ends)."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to ask
        pass


@contextlib.contextmanager
def _json_only_stdout(enabled: bool) -> Iterator[None]:
    """While a ``--json`` command runs, stdout carries nothing but what the command prints.

    Python's ``print`` is held back and written once the command ends; file
    descriptor 1, where C libraries (OSQP, IPOPT) write, goes to stderr meanwhile.
    """
    if not enabled:
        yield
        return
    real = sys.stdout
    held = io.StringIO()
    saved = -1
    try:
        real.flush()
        saved = os.dup(1)
        os.dup2(2, 1)
    except (OSError, ValueError):  # no fd 1 or 2 (a closed stdout): nothing to protect at the C level
        if saved >= 0:
            os.close(saved)
        saved = -1
    try:
        with contextlib.redirect_stdout(held):
            yield
    finally:
        _flush_c_stdio()
        if saved >= 0:
            os.dup2(saved, 1)
            os.close(saved)
        real.write(held.getvalue())
        real.flush()


def _cmd_platoon(args: argparse.Namespace) -> int:
    from mpc_acc.tools.platoon_commands import run_platoon

    return run_platoon(args)


def _cmd_string_stability(args: argparse.Namespace) -> int:
    from mpc_acc.tools.platoon_commands import run_string_stability

    return run_string_stability(args)


_COMMANDS = {"solve": _cmd_solve, "verify": _cmd_verify, "simulate": _cmd_simulate, "list": _cmd_list,
             "reproduce": _cmd_reproduce, "bench": _cmd_bench, "sumo": _cmd_sumo, "platoon": _cmd_platoon,
             "string-stability": _cmd_string_stability, "fit": _cmd_fit,
             "sweep": _cmd_sweep}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _signals(), _json_only_stdout(bool(getattr(args, "json", False))):
            return _COMMANDS[args.command](args)
    except InputError as exc:
        print(f"mpc-acc: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except MpcAccError as exc:
        print(f"mpc-acc: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except BrokenPipeError:
        # The reader went away (``mpc-acc list | head``): not an error of ours, and no traceback
        # when Python flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, _Terminated) else "interrupted"
        print(f"mpc-acc: {what}; output files are either the previous ones or complete", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, _Terminated) else EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
