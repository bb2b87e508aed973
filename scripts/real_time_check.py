"""The real-time runs of issue 12 in one or two source trees: step-time tails and closed-loop metrics.

    python scripts/real_time_check.py [--a OLD_TREE] [--b NEW_TREE] [--repeats 3] [--json OUT]
                                      [--b-set KEY=VALUE ...] [--replay K] [--quiet Q]

Runs shielded mpc-qp (the defaults, N = 50) on every shipped closed-loop scenario,
on us06 and wltc_3b at ``simulation.dt = 0.05`` and on leader_brake with
``leader.decel`` 4, 5, 8 and 10. Each run is a fresh process per tree; with two
trees the runs alternate A and B so that the machine's drift hits both alike.
Prints per run and tree the median (over repeats) of the run's median step, the
worst p99 and max over the repeats (with the CPU time of that worst step: far below
its wall time, the machine took the core away), the worst step plus the controller's idle()
after it ("+idle": its work for later steps once the command is out, e.g.
mpc-qp's parametric maps; a tree without it shows its max), the steps whose
step plus idle went over the budget (20 % of dt), the
deadline misses, and the closed-loop metrics (min gap, rms jerk, limit
violations, collisions) with their A/B differences. With ``--replay K`` each
run's observations are also fed K times to fresh controllers in the same
process, and the least time of each step over those replays gives a second
median, p99 and max (the best over the repeats): the same work per step with
most of a noisy machine's noise removed (6-10 us below the closed loop's
medians, whose steps start with the plant's work in the caches).

Each repeat also times a speed probe (a fixed pure-Python loop, after 0.3 s of
spinning the core up) just before and just after its closed loop. A repeat
is *quiet* when both probes took at most ``QUIET_RATIO`` (1.25) times the fastest
probe of the whole check and its median step at most ``MEDIAN_RATIO`` (1.15) times
the least median of the same run and tree (a slow phase between the probes); a
"quiet" line gives the median, p99 and max over the quiet repeats only (the
worst, and in brackets the median). ``--quiet Q``
runs more repeats (A and B alike, at most 3 Q in all) until every run has Q
quiet ones. On a shared host this machine has phases of seconds in which
everything, the probe too, runs up to 2x slower: a closed loop inside one
measures the host, not the controller.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

CHILD = r"""
import gc, inspect, json, sys, time
import numpy as np
from mpc_acc import load_scenario, simulate
from mpc_acc.catalog import shipped_path
from mpc_acc.controllers import make_controller
name, replays, extra = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
sc = load_scenario(shipped_path(name), ["controller.horizon=50", *extra])
ctrl = make_controller("mpc-qp", sc.config_for("mpc-qp"))
seen = []
step = ctrl.step
ctrl.step = lambda obs: (seen.append(obs), step(obs))[1]

def probe():
    # The machine's speed: the least time of a fixed pure-Python loop (~0.35 ms at full speed).
    best = 1e9
    for _ in range(10):
        t0 = time.perf_counter()
        x = 0.0
        for i in range(2000):
            x = max(x, i * 3.0)
        best = min(best, time.perf_counter() - t0)
    return best

t_spin = time.perf_counter() + 0.3
while time.perf_counter() < t_spin:  # a core just woken from idle runs slow for a while
    pass
probe_before = probe()
res = simulate(sc, ctrl)
probe_after = probe()
st = np.asarray(res.step_time)
s, m = res.solver, res.metrics
lv = m["limit_violations"]
replay = {}
if replays > 0 and seen:
    # The run's observations fed again to fresh controllers: the same work per step, so the
    # least time of each step over the replays is its cost with most of the machine's noise gone.
    T = np.full((replays, len(seen)), np.inf)
    first = None
    same = True
    for r in range(replays):
        c = make_controller("mpc-qp", sc.config_for("mpc-qp"))
        c.reset(seen[0])
        # idle(sent) since the preparation of the next step; idle() in older trees, none before.
        own = getattr(c, "idle", None)
        idle = (lambda sent: None) if own is None else own if inspect.signature(own).parameters \
            else (lambda sent: own())
        jerks = []
        gc.disable()
        try:
            for i, obs in enumerate(seen):
                t0 = time.perf_counter()
                cmd = c.step(obs)
                T[r, i] = time.perf_counter() - t0
                idle(cmd)
                jerks.append(cmd.jerk)
        finally:
            gc.enable()
        first = jerks if first is None else first
        same = same and jerks == first
    least = T.min(axis=0)
    replay = {"replay_median": float(np.median(least)), "replay_p99": float(np.percentile(least, 99)),
              "replay_max": float(least.max()), "replay_same": bool(same)}
print(json.dumps({**replay, "probe_before": probe_before, "probe_after": probe_after,
    "median": float(np.median(st)), "p99": float(np.percentile(st, 99)), "max": float(st.max()),
    "max_period": float(s.get("max_period_s", st.max())), "cpu_of_max": s.get("cpu_of_max_step_s"),
    "over_budget": int(s.get("over_budget_steps", 0)), "deadline_misses": int(s.get("deadline_misses", 0)),
    "fallbacks": int(s["fallbacks"]), "steps": int(st.size), "statuses": s.get("statuses", {}),
    "min_gap": float(m["min_gap"]), "rms_jerk": float(m["rms_jerk"]), "collisions": int(m["collisions"]),
    "violations": int(lv["commanded_accel"] + lv["commanded_jerk"] + lv["speed_negative"]),
}))
"""

SHIPPED = ("closed_loop_approach", "leader_brake", "stop_and_go", "sine_leader", "cut_in", "udds", "us06",
           "real_trip")
RUNS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    *((s, s, ()) for s in SHIPPED),
    ("us06 dt0.05", "us06", ("simulation.dt=0.05",)),
    ("wltc_3b dt0.05", "us06", ("leader.trace=wltc_3b", "simulation.dt=0.05")),
    *((f"leader_brake decel{d}", "leader_brake", (f"leader.decel={d}",)) for d in (4, 5, 8, 10)),
)


def _run(tree: str, scenario: str, extra: tuple[str, ...], replays: int = 0) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": os.path.abspath(tree), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", CHILD, scenario, str(replays), *extra], env=env,
                         capture_output=True, text=True, check=True, cwd=os.path.abspath(tree))
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


QUIET_RATIO = 1.25
"""A repeat is quiet when its speed probes, before and after the closed loop, took at most this
times the fastest probe of the whole check: this machine (a VM on a shared host) has phases of
seconds in which everything runs up to 2x slower, and a run inside one measures the host."""


def _fastest(got: dict[str, dict[str, list[dict[str, object]]]]) -> float | None:
    """The fastest speed probe of every repeat so far (None: trees without probes)."""
    ps = [float(r[k]) for tr in got.values() for rs in tr.values() for r in rs  # type: ignore[arg-type]
          for k in ("probe_before", "probe_after") if k in r]
    return min(ps) if ps else None


MEDIAN_RATIO = 1.15
"""... and its median step at most this times the least median of the same run and tree: a slow
phase that starts and ends between the two probes still lifts the median of the steps inside it."""


def _quiet(r: dict[str, object], ref: float | None, rs: list[dict[str, object]]) -> bool:
    """Whether the machine ran at full speed around this repeat of the repeats ``rs`` (:data:`QUIET_RATIO`)."""
    if ref is None or "probe_before" not in r:
        return False
    worst = max(float(r["probe_before"]), float(r["probe_after"]))  # type: ignore[arg-type]
    least = min(float(o["median"]) for o in rs)  # type: ignore[arg-type]
    return worst <= QUIET_RATIO * ref and float(r["median"]) <= MEDIAN_RATIO * least  # type: ignore[arg-type]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", default=None, help="the baseline tree (a checkout's root); none: only --b")
    ap.add_argument("--b", default=".", help="the tree to measure (default: this one)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", default="", help="comma-separated run labels (default: all)")
    ap.add_argument("--json", default=None, help="write every number here")
    ap.add_argument("--b-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override for tree B's runs only (repeatable), e.g. to compare an option")
    ap.add_argument("--replay", type=int, default=0, metavar="K",
                    help="also replay each run's observations K times to fresh controllers and report the "
                    "least time of each step (the same work per step: most of a noisy machine's noise gone)")
    ap.add_argument("--quiet", type=int, default=0, metavar="Q",
                    help="run each run again (at most 3 Q times in all) until Q of its repeats were quiet "
                    "(the machine's speed probe before and after it within QUIET_RATIO of the fastest seen)")
    args = ap.parse_args()
    trees = {"B": args.b} if args.a is None else {"A": args.a, "B": args.b}
    only = set(filter(None, args.only.split(",")))
    runs = [r for r in RUNS if not only or r[0] in only]
    got: dict[str, dict[str, list[dict[str, object]]]] = {label: {t: [] for t in trees} for label, _, _ in runs}

    def one(label: str, scn: str, extra: tuple[str, ...], t: str) -> None:
        more = tuple(args.b_set) if t == "B" else ()
        got[label][t].append(_run(trees[t], scn, (*extra, *more), args.replay))

    for _ in range(args.repeats):
        for label, scn, extra in runs:
            for t in trees:
                one(label, scn, extra, t)
    for _ in range(3 * args.quiet):  # more repeats where too few were quiet, A and B alike
        ref = _fastest(got)
        short = [(label, scn, extra) for label, scn, extra in runs
                 if min(sum(_quiet(r, ref, got[label][t]) for r in got[label][t]) for t in trees) < args.quiet]
        if not short or len(got[short[0][0]]["B"]) >= 3 * args.quiet:
            break
        for label, scn, extra in short:
            for t in trees:
                one(label, scn, extra, t)
    ref = _fastest(got)
    print(f"{'run':24s} tree {'median us':>9s} {'p99 us':>8s} {'max us':>8s} {'cpu@max':>8s} {'+idle us':>8s} "
          f"{'>budget':>7s} {'deadl.':>6s} {'min_gap':>9s} {'rms_jerk':>9s} {'viol':>4s} {'coll':>4s}")
    for label, _, _ in runs:
        for t in trees:
            rs = got[label][t]
            med = float(np.median([float(r["median"]) for r in rs])) * 1e6  # type: ignore[arg-type]
            p99 = max(float(r["p99"]) for r in rs) * 1e6  # type: ignore[arg-type]
            worst = max(rs, key=lambda r: float(r["max"]))  # type: ignore[arg-type]
            mx = float(worst["max"]) * 1e6  # type: ignore[arg-type]
            # The CPU time of that step (a tree without it: blank): far below its wall time, the
            # machine took the core away, not the controller's work.
            cm = worst.get("cpu_of_max")
            cpu = f"{float(cm) * 1e6:8.0f}" if cm is not None else f"{'':8s}"  # type: ignore[arg-type]
            mp = max(float(r.get("max_period", r["max"])) for r in rs) * 1e6  # type: ignore[arg-type]
            r0 = rs[0]
            print(f"{label:24s} {t:4s} {med:9.1f} {p99:8.0f} {mx:8.0f} {cpu} {mp:8.0f} "
                  f"{max(int(r['over_budget']) for r in rs):7d} "  # type: ignore[call-overload]
                  f"{max(int(r['deadline_misses']) for r in rs):6d} {float(r0['min_gap']):9.4f} "  # type: ignore[call-overload,arg-type]
                  f"{float(r0['rms_jerk']):9.4f} {r0['violations']!s:>4s} {r0['collisions']!s:>4s}")  # type: ignore[arg-type]
            qs = [r for r in rs if _quiet(r, ref, rs)]
            if qs:
                print(f"{'':24s} {t:4s} quiet {len(qs)} of {len(rs)}: median "
                      f"{float(np.median([float(r['median']) for r in qs])) * 1e6:.1f} "  # type: ignore[arg-type]
                      f"p99 {max(float(r['p99']) for r in qs) * 1e6:.0f} "  # type: ignore[arg-type]
                      f"(median {float(np.median([float(r['p99']) for r in qs])) * 1e6:.0f}) "  # type: ignore[arg-type]
                      f"max {max(float(r['max']) for r in qs) * 1e6:.0f} "  # type: ignore[arg-type]
                      f"(median {float(np.median([float(r['max']) for r in qs])) * 1e6:.0f}) us")  # type: ignore[arg-type]
            elif ref is not None:
                print(f"{'':24s} {t:4s} quiet 0 of {len(rs)}")
            if "replay_median" in r0:
                rmed = min(float(r["replay_median"]) for r in rs) * 1e6  # type: ignore[arg-type]
                rp99 = min(float(r["replay_p99"]) for r in rs) * 1e6  # type: ignore[arg-type]
                rmax = min(float(r["replay_max"]) for r in rs) * 1e6  # type: ignore[arg-type]
                same = all(bool(r["replay_same"]) for r in rs)
                print(f"{'':24s} {t:4s} replayed: median {rmed:.1f} p99 {rp99:.0f} max {rmax:.0f} us"
                      f"{'' if same else ' (the replays commanded other jerks: timing-dependent paths)'}")
        if len(trees) == 2:
            a, b = got[label]["A"][0], got[label]["B"][0]
            d = {k: abs(float(b[k]) - float(a[k])) for k in ("min_gap", "rms_jerk")}  # type: ignore[arg-type]
            print(f"{'':24s} |B-A| min_gap {d['min_gap']:.2e} rms_jerk {d['rms_jerk']:.2e} "
                  f"violations {a['violations']}->{b['violations']} collisions {a['collisions']}->{b['collisions']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(got, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
