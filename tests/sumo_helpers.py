"""The SUMO tests need the ``sumo`` extra; without it they are skipped with the reason."""

from __future__ import annotations

import importlib.util

import pytest

HAVE_LIBSUMO = importlib.util.find_spec("libsumo") is not None
needs_sumo = pytest.mark.skipif(not HAVE_LIBSUMO, reason="the sumo extra is not installed: pip install 'mpc-acc[sumo]'")
