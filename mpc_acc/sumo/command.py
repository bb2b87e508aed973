"""``mpc-acc sumo``: the arguments and the run, kept here so that ``mpc_acc.cli`` only wires them in.

Nothing here imports SUMO until a run starts: without the extra the command
prints one line saying how to install it and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys

from mpc_acc.io import dumps_json

__all__ = ["add_arguments", "run_from_args"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the arguments of ``mpc-acc sumo`` to ``p``."""
    p.add_argument("file", help="SUMO scenario file (TOML with a [sumo] section) or a shipped name: "
                                "straight_udds, straight_us06, straight_zalazone, ring")
    p.add_argument("--controller", help="registry name for the library's vehicles (default: the file's)")
    p.add_argument("--vehicles", nargs="+", metavar="ID_OR_VTYPE",
                   help="the vehicles the library drives, by id or vType (default: vType 'library')")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override a field of the file, e.g. sumo.control_every=1 (repeatable)")
    p.add_argument("--backend", choices=("libsumo", "traci"), help="default: the file's (libsumo)")
    p.add_argument("--gui", action="store_true", help="watch it in sumo-gui (TraCI)")
    p.add_argument("--json", action="store_true", help="print one JSON object: vehicles and totals")
    p.add_argument("--csv", metavar="CSV", help="write every vehicle at every step")
    p.add_argument("--plot", metavar="PNG", help="write the time-space diagram")


def run_from_args(args: argparse.Namespace) -> int:
    """Run ``mpc-acc sumo`` with parsed ``args``; returns the exit status."""
    from mpc_acc.sumo.backend import require
    from mpc_acc.sumo.scenario import load_sumo_scenario

    overrides = list(args.overrides)
    if args.controller:
        overrides.append(f"controller.name={args.controller}")
    if args.vehicles:
        overrides.append(f"sumo.controlled={','.join(args.vehicles)!r}")
    sc = load_sumo_scenario(args.file, overrides)
    backend = args.backend or ("traci" if args.gui else sc.backend)
    require(backend)  # the install hint before anything else is built

    from mpc_acc.sumo.bridge import run_sumo

    res = run_sumo(sc, backend=backend, gui=args.gui)
    if args.csv:
        res.write_csv(args.csv)
    if args.plot:
        from mpc_acc.sumo.plotting import plot_time_space

        plot_time_space(res, args.plot, loop_length=sc.ring_length if sc.road == "ring" else None)
    out = res.to_dict()
    if args.json:
        print(dumps_json(out))
        return 0
    tot = out["totals"]
    print(f"{sc.name}  backend={res.backend}  steps={res.steps}  dt={res.dt:g} s  vehicles={tot['vehicles']} "
          f"(library {tot['library_vehicles']})")
    print(f"  {'id':10s} {'controller':14s} {'collisions':>10s} {'min_gap':>8s} {'rms_jerk':>8s} "
          f"{'max|jerk|':>9s} {'violations':>10s} {'emerg':>5s}")
    for v in out["vehicles"]:
        def num(x: float | None) -> str:
            return "-" if x is None else f"{x:.3f}"

        viol = v["limit_violations"]["total"] if v["limit_violations"] else 0
        print(f"  {v['id']:10s} {v['controller']:14s} {v['collisions']:10d} {num(v['min_gap']):>8s} "
              f"{num(v['rms_jerk']):>8s} {num(v['max_abs_jerk']):>9s} {viol:10d} {v['emergency_brakes']:5d}")
    mean = "-" if tot["mean_speed"] is None else f"{tot['mean_speed']:.3f} m/s"
    var = "-" if tot["speed_variance"] is None else f"{tot['speed_variance']:.4f} m^2/s^2"
    print(f"  totals: collisions {tot['collisions']} (library {tot['library_collisions']}), emergency brakes "
          f"{tot['emergency_brakes']}, mean speed {mean}, speed variance {var}, throughput "
          f"{tot['throughput']:.0f} veh/h")
    tm = res.timing
    print(f"  loop: {tm['wall_s']:.2f} s; per step median {tm['step_us']:.0f} us: controllers "
          f"{tm['controller_us']:.0f}, SUMO step {tm['sumo_step_us']:.0f}, overhead {tm['overhead_us']:.0f} "
          f"({tm['overhead_per_vehicle_us']:.1f} per vehicle beyond SUMO's step)")
    sys.stdout.flush()
    return 0
