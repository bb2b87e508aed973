"""Replay the real OpenACC ZalaZONE platoons (issue 14, item 5) and print the speed-spread table.

A simulated platoon of the size of the real one drives behind the real leader
(the shipped trace) with each controller; the speed standard deviation of every
vehicle is printed beside that of the real commercial ACC cars of the same run,
read from the OpenACC files (``--data``). ``--plot`` writes the figure of
docs/platoons.md.

    python scripts/real_platoon.py --data /work/shared/data/openacc/ZalaZone --plot docs/figures/real_platoons.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from mpc_acc.closedloop.platoon import load_platoon, simulate_platoon
from mpc_acc.tools.plotting import _pyplot, save_figure

PARTS = (4, 1, 2)
CONTROLLERS = ("mpc-qp", "minjerk", "idm", "gm", "helly")


def real_speed_std(data: Path, part: int) -> list[float]:
    with (data / f"dynamic_part{part}.csv").open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = rows[5]
    cols = [i for i, h in enumerate(header) if h.startswith("Speed")]
    out = []
    for i in cols:
        v = np.array([float(r[i]) for r in rows[6:] if i < len(r) and r[i] != ""])
        out.append(float(np.std(v)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="the OpenACC ZalaZone folder (dynamic_part*.csv)")
    ap.add_argument("--plot", type=Path)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    args = ap.parse_args()
    table: dict[int, dict[str, list[float]]] = {}
    for part in PARTS:
        table[part] = {}
        if args.data:
            table[part]["real ACC"] = real_speed_std(args.data, part)
        for c in args.controllers:
            res = simulate_platoon(load_platoon(f"zalazone_part{part}", [f'platoon.controller="{c}"']))
            d = res.to_dict()
            coll = d["collisions"]
            viol = sum(v["limit_violations"] for v in d["vehicles"])
            table[part][c] = res.speed_std()
            print(f"part{part} {c}: collisions {coll}, violations {viol}, min gap "
                  f"{min(v['min_gap'] for v in d['vehicles']):.2f} m", flush=True)
    for part, rows in table.items():
        n = max(len(v) for v in rows.values())
        print(f"\ndynamic_part{part}: speed std [m/s], leader (0) to last car")
        print("| | " + " | ".join(str(i) for i in range(n)) + " | last / leader |")
        print("|---" * (n + 2) + "|")
        for name, vals in rows.items():
            print(f"| {name} | " + " | ".join(f"{x:.2f}" for x in vals) + f" | {vals[-1] / vals[0]:.2f} |")
    if args.plot:
        plt = _pyplot()
        fig, axes = plt.subplots(1, len(PARTS), figsize=(13, 4.2), sharey=False)
        for ax, (part, rows) in zip(axes, table.items(), strict=True):
            for name, vals in rows.items():
                style = "ko-" if name == "real ACC" else ".-"
                ax.plot(range(len(vals)), vals, style, label=name, lw=2 if name == "real ACC" else 1)
            ax.set_title(f"ZalaZONE dynamic_part{part}")
            ax.set_xlabel("vehicle (0: leader)")
            ax.grid(True, alpha=0.3)
        axes[0].set_ylabel("speed standard deviation [m/s]")
        axes[0].legend(fontsize=8)
        fig.suptitle("speed spread down the string: real commercial ACC cars (OpenACC) and simulated platoons")
        fig.tight_layout()
        save_figure(fig, args.plot)


if __name__ == "__main__":
    main()
