"""SUMO's ACC, CACC, IDM and Krauss against the library's controllers behind the same replayed leader.

    python scripts/sumo_compare.py [--scenario straight_udds] [--duration S] [--out DIR]

Prints the Markdown table of docs/sumo.md and writes it with a JSON copy.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mpc_acc.io import write_json
from mpc_acc.sumo.compare import LIBRARY_CONTROLLERS, compare_models, markdown_table
from mpc_acc.sumo.scenario import load_sumo_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="straight_udds")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the scenario's)")
    ap.add_argument("--controllers", nargs="+", default=list(LIBRARY_CONTROLLERS))
    ap.add_argument("--out", default="sumo_compare")
    args = ap.parse_args()
    overrides = [f"simulation.duration={args.duration}"] if args.duration else []
    sc = load_sumo_scenario(args.scenario, overrides)
    rows = compare_models(sc, controllers=args.controllers)
    table = markdown_table(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sumo_compare.md").write_text(f"{sc.name}, {sc.base.duration:g} s\n\n{table}\n", encoding="utf-8")
    write_json(out / "sumo_compare.json", rows)
    print(table)
    for r in rows:
        print(f"  {r['follower']}: {r['params']}")


if __name__ == "__main__":
    main()
