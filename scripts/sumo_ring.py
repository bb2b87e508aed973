"""The Sugiyama ring in SUMO: all Krauss, 1 in 5 and all the library's, with time-space diagrams.

    python scripts/sumo_ring.py [--controller mpc-qp] [--every 0 5 1] [--duration S] [--out DIR]

Prints and writes (ring.md, ring.json) the speed variance, throughput, mean
speed, collisions and the wall time of each run, and one ring_every<N>.png each.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from mpc_acc.io import write_json
from mpc_acc.sumo.bridge import run_sumo
from mpc_acc.sumo.plotting import plot_time_space
from mpc_acc.sumo.scenario import load_sumo_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mpc-qp")
    ap.add_argument("--every", type=int, nargs="+", default=[0, 5, 1], help="sumo.control_every of each run")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="sumo_ring")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for every in args.every:
        overrides = [f"sumo.control_every={every}"]
        if args.duration:
            overrides.append(f"simulation.duration={args.duration}")
        sc = load_sumo_scenario("ring", overrides)
        t0 = time.perf_counter()
        res = run_sumo(sc, controller=args.controller)
        wall = time.perf_counter() - t0
        lib = [v for v in res.vehicles if v.library]
        share = "none" if every == 0 else ("all" if every == 1 else f"1 in {every}")
        tot = res.totals
        rows.append({"library": f"{share} ({len(lib)})", "controller": args.controller if lib else "-",
                     "speed_variance": tot["speed_variance"], "mean_speed": tot["mean_speed"],
                     "throughput": tot["throughput"], "collisions": tot["collisions"],
                     "library_collisions": tot["library_collisions"], "emergency_brakes": tot["emergency_brakes"],
                     "library_min_gap": min((v.metrics["min_gap"] for v in lib), default=None),
                     "wall_s": wall, "timing": res.timing})
        label = "all Krauss" if not lib else f"{share} {args.controller}" + ("" if every == 1 else ", the rest Krauss")
        plot_time_space(res, out / f"ring_every{every}.png", loop_length=sc.ring_length,
                        title=f"ring, 22 vehicles on {sc.ring_length:g} m: {label}")
    lines = ["| library vehicles | speed variance [m^2/s^2] | mean speed [m/s] | throughput [veh/h] | collisions "
             "(library) | emergency brakes | library min gap [m] | wall [s] |", "|" + " --- |" * 8]
    for r in rows:
        gap = "-" if r["library_min_gap"] is None else f"{r['library_min_gap']:.2f}"
        lines.append(f"| {r['library']} | {r['speed_variance']:.3f} | {r['mean_speed']:.3f} | {r['throughput']:.0f} "
                     f"| {r['collisions']} ({r['library_collisions']}) | {r['emergency_brakes']} | {gap} "
                     f"| {r['wall_s']:.1f} |")
    table = "\n".join(lines)
    (out / "ring.md").write_text(table + "\n", encoding="utf-8")
    write_json(out / "ring.json", rows)
    print(table)


if __name__ == "__main__":
    main()
