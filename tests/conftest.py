"""Shared fixtures: the shipped problems and the paper's case."""

from __future__ import annotations

from pathlib import Path

import pytest

from mpc_acc.approach.problem import Approach
from mpc_acc.limits import PROFILES

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


@pytest.fixture
def paper() -> Approach:
    """Hiraoka et al. (2005), Figs. 1-3, p = p*."""
    return Approach(v_f0=20.0, a_f0=0.0, gap0=200.0, v_l0=10.0, a_l0=0.0, P=6.0, tau_d=1.0,
                    p=2.367, limits=PROFILES["jis-d0801"], name="paper")


@pytest.fixture
def problems_dir() -> Path:
    return PROBLEMS
