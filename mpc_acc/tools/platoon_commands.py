"""The ``mpc-acc platoon`` and ``mpc-acc string-stability`` commands: arguments and runs."""

from __future__ import annotations

import argparse
from typing import Any

from mpc_acc.io import dumps_json, write_csv

__all__ = ["add_platoon_arguments", "add_string_arguments", "run_platoon", "run_string_stability"]


def add_platoon_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``mpc-acc platoon``."""
    p.add_argument("file", help="scenario or platoon file (TOML), or the name of a shipped one")
    p.add_argument("--size", type=int, help="followers (default: the file's platoon.size, else 8)")
    p.add_argument("--controller", help="every follower's controller (default: the file's platoon.controller)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="write the time-space diagram, speeds and gaps of the string")
    p.add_argument("--csv", metavar="CSV", help="write position, speed, acceleration and gap of every vehicle")


def add_string_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``mpc-acc string-stability``."""
    from mpc_acc.tools.string_stability import DEFAULT_AMPLITUDE

    p.add_argument("file", nargs="?", help="scenario whose leader's initial speed is the equilibrium "
                   "(default: a leader at 20 m/s)")
    p.add_argument("--controller", help="every follower's controller (default: the file's, else mpc-qp)")
    p.add_argument("--periods", type=float, nargs="+", metavar="S",
                   help="periods of the leader's oscillation [s] (default: 24 log-spaced from 2 to 80 s)")
    p.add_argument("--amplitude", type=float, default=DEFAULT_AMPLITUDE,
                   help=f"speed amplitude of the leader [m/s] (default {DEFAULT_AMPLITUDE:g})")
    p.add_argument("--size", type=int, default=2, help="followers; the gain is that of the last pair (default 2)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="write the gain against the period")


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def run_platoon(args: argparse.Namespace) -> int:
    """Run ``mpc-acc platoon``; returns the exit status."""
    from mpc_acc.closedloop.platoon import load_platoon, simulate_platoon
    from mpc_acc.tools.string_plots import plot_platoon

    overrides = list(args.overrides)
    if args.size is not None:
        overrides.append(f"platoon.size={args.size}")
    if args.controller:
        overrides.append(f'platoon.controller="{args.controller}"')
    res = simulate_platoon(load_platoon(args.file, overrides))
    if args.csv:
        write_csv(args.csv, res.columns())
    if args.plot:
        plot_platoon(res, args.plot)
    out = res.to_dict()
    if args.json:
        print(dumps_json(out))
        return 0
    print(f"{out['scenario']}  platoon of {out['size']}  update={out['update']}  initial={out['initial']}  "
          f"steps={out['steps']}  dt={out['dt']:g} s")
    print("  veh  controller  coll  min_gap  min_tgap  max|a|  max|jerk|  rms_jerk  violations  speed_std")
    print(f"    0  {'leader':71s}{out['leader_speed_std']:9.3f}")
    for r in out["vehicles"]:
        print(f"  {r['index']:3d}  {r['controller']:10s}  {r['collisions']:4d}  {_fmt(r['min_gap']):>7s}  "
              f"{_fmt(r['min_time_gap']):>8s}  {_fmt(r['max_abs_accel']):>6s}  {_fmt(r['max_abs_jerk']):>9s}  "
              f"{_fmt(r['rms_jerk']):>8s}  {r['limit_violations']:10d}  {r['speed_std']:9.3f}")
    worst = out["string"]["max"]
    print("  string (max over pairs, behind / ahead): " + ", ".join(f"{k} {_fmt(v)}" for k, v in worst.items()))
    return 0


def run_string_stability(args: argparse.Namespace) -> int:
    """Run ``mpc-acc string-stability``; returns the exit status."""
    from mpc_acc.closedloop.platoon import load_platoon
    from mpc_acc.schema import apply_overrides
    from mpc_acc.tools.string_plots import plot_string_gain
    from mpc_acc.tools.string_stability import DEFAULT_PERIODS, default_scenario, default_scenario_data, sweep

    if args.file:
        sc = load_platoon(args.file, args.overrides).scenario
    else:
        from mpc_acc.closedloop.scenario import SCENARIO_SCHEMA, scenario_from_dict

        data = apply_overrides(default_scenario_data(), list(args.overrides), SCENARIO_SCHEMA)
        sc = scenario_from_dict(data, source="string-stability default" + (" (with --set)" if args.overrides
                                                                           else ""), name="string_stability")
        if not args.overrides:
            sc = default_scenario(sc.controller)
    controller = args.controller or sc.controller
    from mpc_acc.controllers import controller_names
    from mpc_acc.errors import InputError

    if controller not in controller_names():
        raise InputError(f"--controller {controller!r} unknown (allowed: {', '.join(controller_names())})")
    out = sweep(sc, controller, args.periods or DEFAULT_PERIODS, args.amplitude, args.size)
    if args.plot:
        plot_string_gain([out], args.plot, title=f"{sc.name}: {controller}, lag {sc.lag:g} s, "
                         f"amplitude {args.amplitude:g} m/s")
    if args.json:
        print(dumps_json(out))
        return 0
    print(f"{sc.name}  controller={controller}  speed={out['speed']:g} m/s  amplitude={out['amplitude']:g} m/s  "
          f"lag={out['lag']:g} s")
    analytic = out.get("analytic_gain")
    print("  period_s    gain" + ("   analytic" if analytic else ""))
    for k, (p, g) in enumerate(zip(out["periods_s"], out["gain"], strict=True)):
        print(f"  {p:8.3f}  {g:.4f}" + (f"   {analytic[k]:.4f}" if analytic else ""))
    print(f"  max gain {out['max_gain']:.4f} at {out['period_of_max_s']:.3g} s: "
          f"{'string stable' if out['string_stable'] else 'NOT string stable'} (tolerance {out['tolerance']:g})")
    return 0
