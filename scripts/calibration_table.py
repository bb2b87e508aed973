"""The table of docs/calibration.md: every model on every follower of the OpenACC runs, with the default settings.

    python scripts/calibration_table.py /path/to/openacc [--out DIR] [--workers N] [--scheduler ADDRESS]

For each run and follower: ``mpc-acc fit RUN --follower K --model all --episodes``
(the same defaults everywhere), the calibration and validation spacing RMSE per
model, the wall time and simulations per model, and the episode fits; for the
human drivers (Vicolungo) a cross-validation (the parameters calibrated on one
driver run on every other driver's whole record) and the distribution of the
fitted p, tau_d and P against the paper's. Writes ``calibration.md`` (the tables)
and ``calibration.json`` (everything) in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mpc_acc.calibration.episode_fit import PAPER
from mpc_acc.calibration.executor import make_executor
from mpc_acc.calibration.models import model_names
from mpc_acc.calibration.readers import follower_pair, load_run
from mpc_acc.calibration.trajectory import CalibrationOptions, calibrate, validate
from mpc_acc.io import dumps_json
from mpc_acc.tools.fit import episode_report

RUNS = ("Vicolungo/JRC-VC_280219_part3.csv", "Casale/part3.csv", "ZalaZone/dynamic_part4.csv",
        "ZalaZone/dynamic_part1.csv", "ZalaZone/dynamic_part2.csv")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("openacc", type=Path, help="folder of the OpenACC runs (see its README.md)")
    ap.add_argument("--out", type=Path, default=Path("calibration_out"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--runs", nargs="*", default=list(RUNS), help="runs below OPENACC (default: all five)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    ex = make_executor(args.workers, args.scheduler)
    opt = CalibrationOptions()
    rows, episodes, human = [], {}, []
    for rel in args.runs:
        run = load_run(args.openacc / rel)
        for k in range(2, run.n_vehicles + 1):
            rec = follower_pair(run, k)
            eps, summary = episode_report([rec])
            episodes[rec.name] = {"episodes": eps, "summary": summary}
            row = {"run": rel, "follower": k, "driver": rec.driver, "duration_s": rec.duration, "models": {}}
            for m in model_names():  # one model at a time: its wall time is the figure of the acceptance
                t0 = time.perf_counter()
                (fit,) = calibrate(rec, [m], opt, ex)
                d = fit.to_dict()
                d["wall_s"] = time.perf_counter() - t0
                row["models"][m] = d
                print(f"{rec.name:36s} {m:8s} cal {fit.calibration['rmse_gap_m']:7.2f} m  val "
                      f"{fit.validation['rmse_gap_m']:7.2f} m  {d['simulations']:4d} sims {d['wall_s']:6.1f} s",
                      flush=True)
            rows.append(row)
            if rec.driver == "Human":
                human.append((rec, row))
    cross = []
    for rec_a, row_a in human:
        for rec_b, _ in human:
            if rec_b is rec_a:
                continue
            for m in model_names():
                g = validate(m, row_a["models"][m]["params"], rec_b)
                cross.append({"calibrated_on": rec_a.name, "validated_on": rec_b.name, "model": m, **g})
    out = {"rows": rows, "episodes": episodes, "cross_validation": cross, "paper": PAPER,
           "options": opt.__dict__}
    (args.out / "calibration.json").write_text(dumps_json(out) + "\n", encoding="utf-8")
    (args.out / "calibration.md").write_text(_markdown(out), encoding="utf-8")
    print(f"wrote {args.out / 'calibration.md'} and calibration.json")


def _markdown(out: dict) -> str:
    ms = model_names()
    lines = ["| run | follower | driver | " + " | ".join(f"{m} cal / val [m]" for m in ms) + " | best val |",
             "| --- | --- | --- | " + " | ".join("---" for _ in ms) + " | --- |"]
    for r in out["rows"]:
        cells = [f"{r['models'][m]['calibration']['rmse_gap_m']:.2f} / {r['models'][m]['validation']['rmse_gap_m']:.2f}"
                 for m in ms]
        best = min(ms, key=lambda m: r["models"][m]["validation"]["rmse_gap_m"])
        lines.append(f"| {r['run'].split('/')[-1]} | {r['follower']} | {r['driver']} | " + " | ".join(cells)
                     + f" | {best} |")
    lines += ["", "Median over followers (calibration / validation spacing RMSE, m):", ""]
    for m in ms:
        c = np.median([r["models"][m]["calibration"]["rmse_gap_m"] for r in out["rows"]])
        v = np.median([r["models"][m]["validation"]["rmse_gap_m"] for r in out["rows"]])
        w = max(r["models"][m]["wall_s"] for r in out["rows"])
        s = max(r["models"][m]["simulations"] for r in out["rows"])
        lines.append(f"- {m}: {c:.2f} / {v:.2f} (longest calibration {w:.1f} s, at most {s} simulations)")
    if out["cross_validation"]:
        lines += ["", "Cross-validation across the human drivers (median spacing RMSE over the whole record "
                      "of another driver, m):", ""]
        for m in ms:
            v = [c["rmse_gap_m"] for c in out["cross_validation"] if c["model"] == m]
            lines.append(f"- {m}: {np.median(v):.2f} (worst {max(v):.2f})")
    lines += ["", "Approach episodes (closed form, per follower): count, p median (IQR), tau_d and P of the split:", ""]
    for name, e in out["episodes"].items():
        s = e["summary"]
        q = s.get("p_quantiles")
        sp = s["headway_split"].get(name)
        qs = f"{q['median']:.2f} ({q['q25']:.2f}-{q['q75']:.2f})" if q else "-"
        sps = f"tau_d {sp['tau_d']:.3f} s, P {sp['P']:.2f} m ({sp['method']})" if sp else "-"
        lines.append(f"- {name}: {s['count']} episodes, p {qs}; {sps}; classes {json.dumps(s['p_classes'])}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
