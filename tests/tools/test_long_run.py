"""The long-run check (scripts/long_run.py runs an hour) on a short piece of the joined cycles."""

from __future__ import annotations

import numpy as np

from mpc_acc.tools.long_run import back_to_back, long_run


def test_back_to_back_is_cut_to_length_and_starts_at_rest():
    tr = back_to_back(0.1, 30.0)
    assert tr.v.size == 301 and tr.v[0] == 0.0
    np.testing.assert_allclose(np.diff(tr.t), 0.1)


def test_short_long_run_reports_and_passes():
    rep = long_run(hours=0.005, controller="mpc-qp")  # 18 s, 180 steps
    assert rep.steps == 180 and rep.ok
    assert rep.uncounted_fallbacks == 0 and rep.metrics["collisions"] == 0
    assert len(rep.memory_bytes) >= 4 and rep.step_median_first_s > 0.0
    text = "\n".join(rep.lines())
    assert "simulated 18 s in 180 steps with mpc-qp" in text and "traced memory" in text
