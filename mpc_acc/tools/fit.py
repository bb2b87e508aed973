"""``mpc-acc fit``: calibrate the driver models on one follower of a real run, and fit its approach episodes.

::

    mpc-acc fit openacc_vicolungo --follower 3 --model all --episodes --json
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from mpc_acc.approach.closed_form import P_STAR
from mpc_acc.calibration.episode_fit import fit_episodes
from mpc_acc.calibration.episodes import EpisodeOptions, find_episodes
from mpc_acc.calibration.executor import make_executor
from mpc_acc.calibration.models import model_names
from mpc_acc.calibration.readers import follower_pair, load_run, run_names
from mpc_acc.calibration.records import PairRecord
from mpc_acc.calibration.smoothing import WINDOW_S
from mpc_acc.calibration.trajectory import CalibrationOptions, ModelFit, calibrate
from mpc_acc.errors import ProblemError
from mpc_acc.io import dumps_json, write_csv

__all__ = ["add_arguments", "episode_report", "fit_record", "run_from_args"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mpc-acc fit``."""
    p.add_argument("data", help="an OpenACC CSV, a leader-follower pair CSV or a shipped run: "
                                + ", ".join(run_names()))
    p.add_argument("--follower", type=int, default=2, metavar="K",
                   help="vehicle K behind vehicle K-1, gap IVS(K-1) (default 2, the first follower)")
    p.add_argument("--model", choices=(*model_names(), "all"), default="all", help="model(s) to calibrate")
    p.add_argument("--episodes", action="store_true", help="also fit the closed form to each approach episode")
    p.add_argument("--d-free", action="store_true", help="episodes: fit d as well (default d = d_l)")
    p.add_argument("--split", type=float, default=0.6, metavar="F",
                   help="share of the record used to calibrate, the rest validates (default 0.6)")
    p.add_argument("--smooth", type=float, default=WINDOW_S, metavar="S",
                   help=f"Savitzky-Golay window of the accelerations [s] (default {WINDOW_S:g})")
    p.add_argument("--seed", type=int, default=0, help="first seed of the optimiser's starts (default 0)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="run the starts on N local processes")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run the starts on a Dask cluster")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="observed and simulated gap, speed and acceleration")
    p.add_argument("--csv", metavar="CSV", help="observed and simulated time series")


def episode_report(recs: list[PairRecord], *, d_free: bool = False,
                   options: EpisodeOptions | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The episode fits of the records (JSON), and a summary: count, p quantiles and classes, headway splits."""
    items = [(r, e) for r in recs for e in find_episodes(r, options)]
    fits, splits = fit_episodes(items, d_free=d_free)
    ps = np.array([f.params["p"] for f in fits if f.params["p"] is not None], dtype=float)
    classes = {c: sum(f.p_class == c for f in fits) for c in ("below", "monotone", "above", "undefined")}
    summary: dict[str, Any] = {"count": len(fits), "p_classes": classes, "p_star": P_STAR,
                               "headway_split": {k: v.to_dict() for k, v in splits.items()}}
    if ps.size:
        summary["p_quantiles"] = dict(zip(("q25", "median", "q75"), np.quantile(ps, [0.25, 0.5, 0.75]).tolist(),
                                          strict=True))
    return [f.to_dict() for f in fits], summary


def fit_record(rec: PairRecord, models: list[str], options: CalibrationOptions, *, episodes: bool = False,
               d_free: bool = False, executor: Any = None) -> dict[str, Any]:
    """Calibrate ``models`` on ``rec`` (and fit its episodes): the JSON of ``mpc-acc fit``, and the fits."""
    out: dict[str, Any] = {"record": {"name": rec.name, "source": rec.source, "follower": rec.follower,
                                      "driver": rec.driver, "duration_s": rec.duration, "smooth_s": rec.window_s,
                                      "repairs": list(rec.repairs)}}
    ep = None
    if episodes:
        ep = episode_report([rec], d_free=d_free)
        if not ep[0]:
            o = EpisodeOptions()
            raise ProblemError("--episodes", f"no approach episode in {rec.name}",
                               f"a closing speed of at least {o.dv_peak:g} m/s shed to {o.dv_end:g} m/s within "
                               f"{o.min_duration:g}-{o.max_duration:g} s", source=rec.source, reason="nothing to fit")
    fits = calibrate(rec, models, options, executor)
    objs = []
    for f in fits:
        d = f.to_dict()
        if ep is not None and (f.model == "minjerk" or len(fits) == 1):
            d["episodes"], d["episode_summary"] = ep
        objs.append(d)
    out["models"] = objs
    out["_fits"] = fits
    return out


def _columns(rec: PairRecord, fits: list[ModelFit]) -> dict[str, Any]:
    cols: dict[str, Any] = {"t": rec.t, "gap_obs": rec.gap, "v_obs": rec.v, "a_obs": rec.a, "v_l": rec.v_l}
    for f in fits:
        for key, attr in (("gap", "gap"), ("v", "v"), ("a", "a")):
            cols[f"{key}_{f.model}"] = np.concatenate([getattr(f.cal_run, attr)[:-1], getattr(f.val_run, attr)])
    return cols


def run_from_args(args: argparse.Namespace) -> int:
    """``mpc-acc fit``; returns the exit status."""
    opt = CalibrationOptions(split=args.split, seed=args.seed)
    run = load_run(args.data)
    rec = follower_pair(run, args.follower, args.smooth)
    models = model_names() if args.model == "all" else [args.model]
    ex = make_executor(args.workers, args.scheduler)
    t0 = time.perf_counter()
    try:
        out = fit_record(rec, models, opt, episodes=args.episodes, d_free=args.d_free, executor=ex)
    finally:
        close = getattr(ex, "close", None)
        if close is not None:
            close()
    elapsed = time.perf_counter() - t0
    fits: list[ModelFit] = out.pop("_fits")
    if args.csv:
        write_csv(args.csv, _columns(rec, fits))
    if args.plot:
        from mpc_acc.tools.fit_plot import plot_fit

        plot_fit(rec, fits, args.plot)
    if args.json:
        print(dumps_json({**out["models"][0], "record": out["record"]} if args.model != "all" else out))
        return 0
    print(f"{rec.name}  driver={rec.driver}  {rec.duration:.1f} s  split at {fits[0].split_s:.1f} s  "
          f"({elapsed:.1f} s, {sum(f.simulations for f in fits)} simulations)")
    for note in rec.repairs:
        print(f"  note: {note}")
    for f, d in zip(fits, out["models"], strict=True):
        c, v = f.calibration, f.validation
        ps = ", ".join(f"{k}={x:.4g}" for k, x in f.params.items())
        print(f"  {f.model:8s} gap RMSE {c['rmse_gap_m']:6.2f} m calibration, {v['rmse_gap_m']:6.2f} m validation; "
              f"speed {c['rmse_speed_mps']:.2f} / {v['rmse_speed_mps']:.2f} m/s; {ps}")
        if "episodes" in d:
            s = d["episode_summary"]
            q = s.get("p_quantiles", {})
            print(f"  episodes: {s['count']}, p median {q.get('median', float('nan')):.3g} "
                  f"(IQR {q.get('q25', float('nan')):.3g}-{q.get('q75', float('nan')):.3g}; p* = {P_STAR:.3f}); "
                  + ", ".join(f"{k} {n}" for k, n in s["p_classes"].items()))
    return 0
