"""Reproduction of Hiraoka et al. (2005): Figs. 1-3 and 6-8, and a table beside the paper's numbers.

Figs. 1-3 are the closed form on the paper's case for p = 1.5, 1.667, 2.367, 3.0.

Figs. 6-8 start both models from the driving-simulator state at t = 9.225 s:
leader at 7.5 m/s, headway 47.141 m. The follower's speed then is not stated;
it is inferred from what is. Drivers started at 20 m/s, 150 m behind the
leader, and until 9.225 s only "engine brake and running resistance" acted: a
small, roughly constant deceleration. The gap closed by 150 - 47.141 =
102.859 m in 9.225 s, so the mean relative speed was 11.150 m/s and the mean
follower speed 18.650 m/s. A constant deceleration from 20 m/s with that mean
is a0 = 2 (20 - 18.650) / 9.225 = 0.2927 m/s^2, which leaves the follower at
v0 = 20 - 0.2927 * 9.225 = 17.300 m/s, decelerating at 0.2927 m/s^2.

The GM final headway follows from an invariant when the delay is zero:
``dv/ds = c v / s^l`` gives ``ln v + c s^(1-l) / (l - 1) = const`` along the
run, so ``s_final`` is known in closed form (:func:`gm_final_gap_no_delay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from mpc_acc.approach.closed_form import P_MONOTONE, P_STAR, solve_closed_form
from mpc_acc.approach.problem import Approach
from mpc_acc.closedloop.leaders import ConstantSpeedLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import SimResult, simulate
from mpc_acc.controllers import ControllerConfig
from mpc_acc.controllers.drivers.gm import GMController, GMParams
from mpc_acc.io import atomic_write
from mpc_acc.limits import PROFILES

__all__ = [
    "PAPER_P_VALUES",
    "SIMULATOR",
    "SimulatorCase",
    "gm_final_gap_no_delay",
    "infer_simulator_speed",
    "reproduce",
    "run_gm",
]

PAPER_P_VALUES = (1.5, 1.667, 2.367, 3.0)
PAPER_GM_FINAL_GAP = 12.899  # [m] Hiraoka et al. (2005), driving-simulator section
PAPER_TARGET_GAP = 16.0  # [m] Figs. 1-3


@dataclass(frozen=True)
class SimulatorCase:
    """What the paper states of the driving-simulator run (SI units)."""

    v_start: float = 20.0  # [m/s] follower speed at t = 0
    gap_start: float = 150.0  # [m] headway at t = 0
    v_l: float = 7.5  # [m/s] leader speed, constant
    t_brake: float = 9.225  # [s] deceleration begins
    gap_brake: float = 47.141  # [m] headway then
    p: float = 2.367
    P: float = 6.0  # [m]
    tau_d: float = 0.249  # [s]


SIMULATOR = SimulatorCase()


def infer_simulator_speed(case: SimulatorCase = SIMULATOR) -> tuple[float, float]:
    """Follower speed and acceleration at ``t_brake`` under a constant coasting deceleration.

    Returns ``(v0, a0)`` with ``a0 < 0``; see the module docstring.
    """
    mean_rel = (case.gap_start - case.gap_brake) / case.t_brake
    mean_v = case.v_l + mean_rel
    decel = 2.0 * (case.v_start - mean_v) / case.t_brake
    return case.v_start - decel * case.t_brake, -decel


def gm_final_gap_no_delay(p: GMParams, v0: float, gap0: float, v_l: float) -> float:
    """Final headway of the undelayed GM model (m = 1, l != 1) behind a constant-speed leader.

    From ``ln v + c s^(1-l) / (l-1) = const`` with the final speed ``v_l``.
    """
    if p.m != 1.0 or p.l == 1.0:
        raise ValueError("the closed form needs m = 1 and l != 1")
    k = p.c / (p.l - 1.0)
    rhs = math.log(v0 / v_l) / k + gap0 ** (1.0 - p.l)
    return float(rhs ** (1.0 / (1.0 - p.l)))


def run_gm(p: GMParams, v0: float, a0: float, case: SimulatorCase = SIMULATOR, dt: float = 0.01,
           duration: float = 60.0) -> SimResult:
    """The GM model from the simulator state, closed loop against the constant-speed leader."""
    cfg = ControllerConfig(dt=dt, limits=PROFILES["none"], options=p.to_dict())
    sc = Scenario(name="simulator_gm", v0=v0, a0=a0, gap0=case.gap_brake, leader=ConstantSpeedLeader(case.v_l),
                  duration=duration, dt=dt, limits=PROFILES["none"], controller="gm", config=cfg)
    return simulate(sc, GMController(cfg))


def _curve_row(label: str, cf: Any, target_gap: float, p: float | None) -> dict[str, Any]:
    s = cf.summary()
    tr = cf.trajectory
    return {
        "curve": label,
        "p": p,
        "tf_s": cf.tf,
        "t_peak_decel_s": s["t_min_accel"],
        "peak_decel_mps2": s["min_accel"],
        "max_accel_mps2": s["max_accel"],
        "final_headway_m": s["final_gap"],
        "target_headway_m": target_gap,
        "monotone_speed": bool(np.all(np.diff(tr.v) <= 1e-12)),
    }


def _figures(out: Path, curves: list[tuple[str, np.ndarray, dict[str, np.ndarray]]],
             targets: dict[str, float | None], stem: str, numbers: tuple[int, int, int]) -> list[Path]:
    from mpc_acc.tools.plotting import _pyplot, save_figure

    plt = _pyplot()
    paths = []
    for key, ylabel, num in (("gap", "Headway distance [m]", numbers[0]), ("v", "Velocity [m/s]", numbers[1]),
                             ("a", "Longitudinal acceleration [m/s$^2$]", numbers[2])):
        fig, ax = plt.subplots(figsize=(7, 4))
        for label, t, data in curves:
            ax.plot(t, data[key], label=label)
        tgt = targets.get(key)
        if tgt is not None:
            ax.axhline(tgt, color="k", ls=":", lw=1, label=f"target {tgt:g}")
        ax.set_xlabel("Time [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(f"Fig. {num}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(save_figure(fig, out / f"fig{num}_{stem}_{key}.png"))
    return paths


def reproduce(out: str | Path = "reproduction", dt: float = 0.01) -> dict[str, Any]:
    """Regenerate Figs. 1-3 and 6-8 and write ``reproduction.md`` and ``reproduction.csv`` to ``out``.

    Returns the rows of the table and the paths written.
    """
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    paper = Approach(v_f0=20.0, a_f0=0.0, gap0=200.0, v_l0=10.0, a_l0=0.0, P=6.0, tau_d=1.0, p=P_STAR,
                     limits=PROFILES["none"], name="paper")
    curves = []
    for p in PAPER_P_VALUES:
        cf = solve_closed_form(replace(paper, p=p), t=np.arange(0.0, 60.0 + 1e-9, 0.05))
        cf_exact = solve_closed_form(replace(paper, p=p), samples=20001)
        rows.append(_curve_row(f"Figs. 1-3, p = {p}", cf_exact, PAPER_TARGET_GAP, p))
        tr = cf.trajectory
        # After tf the follower keeps the target state behind the constant-speed leader.
        after = tr.t > cf.tf
        gap = np.where(after, PAPER_TARGET_GAP, tr.gap)
        v = np.where(after, paper.v_l0, tr.v)
        a = np.where(after, 0.0, tr.a)
        curves.append((f"p={p}", tr.t, {"gap": gap, "v": v, "a": a}))
    targets: dict[str, float | None] = {"gap": PAPER_TARGET_GAP, "v": paper.v_l0, "a": 0.0}
    paths = _figures(out_dir, curves, targets, "closed_form", (1, 2, 3))

    case = SIMULATOR
    v0, a0 = infer_simulator_speed(case)
    sim_ap = Approach(v_f0=v0, a_f0=a0, gap0=case.gap_brake, v_l0=case.v_l, a_l0=0.0, P=case.P, tau_d=case.tau_d,
                      p=case.p, limits=PROFILES["none"], name="simulator")
    t_after = np.arange(0.0, 30.0 - case.t_brake + 1e-9, dt)
    mj = solve_closed_form(sim_ap, t=t_after)
    mj_gap = np.where(t_after > mj.tf, case.P + case.tau_d * case.v_l, mj.trajectory.gap)
    mj_v = np.where(t_after > mj.tf, case.v_l, mj.trajectory.v)
    mj_a = np.where(t_after > mj.tf, 0.0, mj.trajectory.a)
    rows.append(_curve_row("Figs. 6-8, minimum-jerk", solve_closed_form(sim_ap, samples=20001),
                           case.P + case.tau_d * case.v_l, case.p))
    gm_p = GMParams(tau_d=case.tau_d)
    gm = run_gm(gm_p, v0, a0, case, dt=dt, duration=90.0)
    gm0 = run_gm(replace(gm_p, tau_d=0.0), v0, a0, case, dt=dt, duration=90.0)
    for label, r in (("Figs. 6-8, GM (tau_d = 0.249 s)", gm), ("GM, no delay", gm0)):
        m = r.metrics
        rows.append({
            "curve": label, "p": None, "tf_s": m["time_to_settle"], "t_peak_decel_s": float(r.t[np.argmin(r.a)]),
            "peak_decel_mps2": m["min_accel"], "max_accel_mps2": m["max_accel"], "final_headway_m": m["final_gap"],
            "target_headway_m": None, "monotone_speed": bool(np.all(np.diff(r.v) <= 1e-12)),
        })
    closed = gm_final_gap_no_delay(gm_p, v0, case.gap_brake, case.v_l)

    def v0_for(target: float, tau: float) -> float:
        def f(v: float) -> float:
            return run_gm(replace(gm_p, tau_d=tau), v, a0, case, dt=dt, duration=90.0).metrics["final_gap"] - target
        return float(brentq(f, 15.0, 19.5, xtol=1e-4))

    v0_delay = v0_for(PAPER_GM_FINAL_GAP, case.tau_d)
    v0_nodelay_exact = float(brentq(lambda v: gm_final_gap_no_delay(gm_p, v, case.gap_brake, case.v_l)
                                    - PAPER_GM_FINAL_GAP, 15.0, 19.5, xtol=1e-10))
    # Pre-braking coast (0 .. 9.225 s) and the two models after it.
    t_pre = np.arange(0.0, case.t_brake, dt)
    pre_v = case.v_start + a0 * t_pre
    pre_gap = case.gap_start + (case.v_l - case.v_start) * t_pre - 0.5 * a0 * t_pre**2
    k = t_after.size
    sim_curves = [
        ("Minimum-jerk model", np.concatenate([t_pre, case.t_brake + t_after]),
         {"gap": np.concatenate([pre_gap, mj_gap]), "v": np.concatenate([pre_v, mj_v]),
          "a": np.concatenate([np.full_like(t_pre, a0), mj_a])}),
        ("GM model", np.concatenate([t_pre, case.t_brake + gm.t[:k]]),
         {"gap": np.concatenate([pre_gap, gm.gap[:k]]), "v": np.concatenate([pre_v, gm.v[:k]]),
          "a": np.concatenate([np.full_like(t_pre, a0), gm.a[:k]])}),
    ]
    paths += _figures(out_dir, sim_curves, {"gap": None, "v": case.v_l, "a": 0.0}, "simulator", (6, 7, 8))

    mono = {r["p"]: r["monotone_speed"] for r in rows[:4]}
    notes = {
        "inferred_v0_mps": v0,
        "inferred_a0_mps2": a0,
        "gm_final_gap_closed_form_no_delay_m": closed,
        "gm_v0_for_paper_gap_with_delay_mps": v0_delay,
        "gm_v0_for_paper_gap_no_delay_mps": v0_nodelay_exact,
        "p_star": P_STAR,
        "p_monotone": P_MONOTONE,
        "monotone_by_p": mono,
    }
    write_csv_rows(out_dir / "reproduction.csv", rows)
    md = _markdown(rows, notes, dt)
    atomic_write(out_dir / "reproduction.md", lambda fh: fh.write(md))
    return {"rows": rows, "notes": notes, "figures": [str(p) for p in paths],
            "tables": [str(out_dir / "reproduction.md"), str(out_dir / "reproduction.csv")]}


def write_csv_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    """Rows of mixed types as CSV (atomic)."""
    import csv

    keys = list(rows[0])

    def writer(fh: Any) -> None:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if r[k] is None else f"{r[k]:.6g}" if isinstance(r[k], float) else r[k] for k in keys})

    atomic_write(path, writer)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _markdown(rows: list[dict[str, Any]], notes: dict[str, Any], dt: float) -> str:
    paper_says = {
        0: "accelerates slightly, then the largest peak deceleration; reaches soonest",
        1: "monotone (p in [5/3, 5/2])",
        2: "monotone, smaller peak deceleration than p = 1.667 (p* = 2.367)",
        3: "accelerates a little just before the target",
        4: "target headway P + tau_d v_l = 7.87 m",
        5: f"final headway {PAPER_GM_FINAL_GAP} m, about a car length more than minimum jerk",
        6: "-",
    }
    lines = [
        "# Reproduction of Hiraoka et al. (2005)",
        "",
        "Generated by `mpc-acc reproduce`. Closed form for Figs. 1-3 and the minimum-jerk model; the GM model",
        f"is integrated in closed loop at dt = {dt:g} s (acceleration held over each step).",
        "",
        "| curve | tf [s] | t peak decel [s] | peak decel [m/s^2] | max accel [m/s^2] | final headway [m] "
        "| monotone | the paper |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, r in enumerate(rows):
        lines.append(
            f"| {r['curve']} | {_fmt(r['tf_s'])} | {_fmt(r['t_peak_decel_s'])} | {_fmt(r['peak_decel_mps2'])} "
            f"| {_fmt(r['max_accel_mps2'])} | {_fmt(r['final_headway_m'])} | {_fmt(r['monotone_speed'])} "
            f"| {paper_says.get(i, '-')} |"
        )
    n = notes
    lines += [
        "",
        "For the GM rows, tf is the time to settle (|gap - S| and |dv| within tolerance).",
        "",
        "## The paper's statements",
        "",
        f"- Target headway 16 m: final headways above are {', '.join(_fmt(r['final_headway_m']) for r in rows[:4])} m.",
        f"- Monotone range p in [5/3, 5/2]: monotone by p: {n['monotone_by_p']}.",
        f"- p* = 2(6 - sqrt 6)/3 = {n['p_star']:.6f} (the paper: 2.367).",
        "",
        "## The driving-simulator state",
        "",
        "The follower's speed at t = 9.225 s is not stated. The drivers coasted from 20 m/s, 150 m behind the",
        "leader at 7.5 m/s, with engine braking and running resistance only, to a headway of 47.141 m at",
        "9.225 s. The gap closed 102.859 m in 9.225 s: a mean relative speed of 11.150 m/s. A constant",
        f"coasting deceleration then gives v0 = {n['inferred_v0_mps']:.3f} m/s and"
        f" a0 = {n['inferred_a0_mps2']:.4f} m/s^2, the initial state of both models here.",
        "",
        "## GM final headway against the paper's 12.899 m",
        "",
        f"- Closed loop with the reaction delay 0.249 s (the minimum-jerk model's; the paper gives none for GM):"
        f" {_fmt(rows[5]['final_headway_m'])} m.",
        f"- Without delay: {_fmt(rows[6]['final_headway_m'])} m in closed loop; the invariant"
        f" ln v + c s^(1-l)/(l-1) = const gives {n['gm_final_gap_closed_form_no_delay_m']:.4f} m exactly, the gap"
        " to the simulation being the O(dt) error of holding the acceleration over a step.",
        "- The difference from 12.899 m comes from the unstated initial speed (and the delay, which the paper does"
        " not give for GM). The initial speed that reproduces 12.899 m is"
        f" {n['gm_v0_for_paper_gap_no_delay_mps']:.3f} m/s without delay and"
        f" {n['gm_v0_for_paper_gap_with_delay_mps']:.3f} m/s with tau_d = 0.249 s, against the inferred"
        f" {n['inferred_v0_mps']:.3f} m/s. No parameter was tuned to hit the paper's number.",
        "",
    ]
    return "\n".join(lines)
