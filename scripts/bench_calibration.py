"""Speed of the calibration: closed-form episode fits per second, and one whole-trajectory calibration.

    python scripts/bench_calibration.py [--repeats 7] [--calibration MODEL]

Episode fits: the approach episodes of the shipped OpenACC runs, repeated to
over 1,000, fitted at once; the median and p99 of the rate over the repeats.
With ``--calibration MODEL``: one calibration of that model on Vicolungo follower
3 (338 s, human), with its wall time and number of simulations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mpc_acc.calibration.episode_fit import fit_episodes
from mpc_acc.calibration.episodes import find_episodes
from mpc_acc.calibration.readers import follower_pair, load_run, run_names
from mpc_acc.calibration.trajectory import calibrate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calibration", default=None, metavar="MODEL")
    args = ap.parse_args()
    items = []
    for name in run_names():
        run = load_run(name)
        for k in range(2, run.n_vehicles + 1):
            rec = follower_pair(run, k)
            items += [(rec, e) for e in find_episodes(rec)]
    batch = items * -(-1000 // len(items))
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        fit_episodes(batch)
        rates.append(len(batch) / (time.perf_counter() - t0))
    # p99 of the time per batch is the slow tail: the 1st percentile of the rate
    print(f"episode fits: {len(batch)} episodes ({len(items)} distinct) per batch, {args.repeats} batches: "
          f"median {np.median(rates):.0f}/s, p99 (slowest) {np.percentile(rates, 1):.0f}/s")
    if args.calibration:
        rec = follower_pair(load_run("openacc_vicolungo"), 3)
        t0 = time.perf_counter()
        (fit,) = calibrate(rec, [args.calibration])
        print(f"calibration of {args.calibration} on {rec.name} ({rec.duration:.0f} s): "
              f"{time.perf_counter() - t0:.1f} s, {fit.simulations} simulations, "
              f"gap RMSE {fit.calibration['rmse_gap_m']:.2f} m calibration, {fit.validation['rmse_gap_m']:.2f} m "
              "validation")


if __name__ == "__main__":
    main()
