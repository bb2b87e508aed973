"""Shared fixtures: the shipped problems and the paper's case."""

from __future__ import annotations

from pathlib import Path

import pytest

from mpc_acc.approach.problem import Approach
from mpc_acc.catalog import shipped_dir
from problems import PAPER


@pytest.fixture
def paper() -> Approach:
    """Hiraoka et al. (2005), Figs. 1-3, p = p* (``tests/problems.py``)."""
    return PAPER


@pytest.fixture
def problems_dir() -> Path:
    """The shipped problem files, as installed with the package."""
    return shipped_dir()
