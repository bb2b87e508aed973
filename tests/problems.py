"""The test problems, defined once and solved by every method (the closed form is the oracle).

``PAPER`` is Hiraoka et al. (2005), Figs. 1-3: a follower at 20 m/s, 200 m
behind a leader at 10 m/s, P = 6 m, tau_d = 1 s, p = p* ~= 2.367, so
tf = p L / dv = 43.5528 s (L = 200 - S = 184 m). ``ACCELERATING`` has nonzero
initial accelerations and d != d_l (the shipped ``accelerating_leader.toml``).
``PAPER_UNLIMITED`` and ``ACCELERATING`` are unconstrained (``limits = none``) so
that the quintic is the exact optimum of every method's problem.
"""

from __future__ import annotations

from dataclasses import replace

from mpc_acc import Approach, ControllerConfig, Observation, load_approach
from mpc_acc.limits import PROFILES

PAPER = Approach(v_f0=20.0, a_f0=0.0, gap0=200.0, v_l0=10.0, a_l0=0.0, P=6.0, tau_d=1.0, p=2.367, name="paper")
"""The paper's approach, Figs. 1-3, under the default JIS D 0801 limits (which it does not reach)."""

PAPER_UNLIMITED = replace(PAPER, limits=PROFILES["none"])
"""The same without limits: the quintic is then every transcription's exact optimum."""

PAPER_TF = 43.5528
"""Its reaching time [s]: p L / dv = 2.367 * 184 / 10 (Hiraoka et al. 2005)."""

ACCELERATING = replace(load_approach("accelerating_leader"), limits=PROFILES["none"])
"""Nonzero initial accelerations, an accelerating leader, d != d_l."""

APPROACHES = {"paper": PAPER_UNLIMITED, "accelerating": ACCELERATING}


def observation(ap: Approach) -> Observation:
    """The first observation of the approach ``ap`` at t = 0."""
    return Observation(t=0.0, v=ap.v_f0, a=ap.a_f0, gap=ap.gap0, v_l=ap.v_l0, a_l=ap.a_l0)


def controller_config(ap: Approach, horizon: int = 50, **kw: object) -> ControllerConfig:
    """Controller settings of the approach ``ap`` (its driver and limits; the leader always detected)."""
    return ControllerConfig(limits=ap.limits, P=ap.P, tau_d=ap.tau_d, d=ap.d, d_l=ap.d_l, p=ap.p,
                            detection_range=1e4, horizon=horizon, **kw)  # type: ignore[arg-type]
