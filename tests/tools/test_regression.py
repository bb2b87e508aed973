"""The refactoring guard: every shipped scenario with every controller against the recorded runs.

``tests/data/regression_10s.npz`` holds the first 10 s of each of the 59 runs of
:func:`mpc_acc.tools.regression.run_all`, recorded on the code of issue 12 (the
interior point became mpc-qp's last resort; the architecture move of issue 11
before it changed nothing); issue 13 appended to ``leader_brake/minjerk`` its
colliding sample (the run's first 96 samples unchanged); issue 14 changed mpc-qp's
``w_a`` and the minjerk driver; issue 12's compiled interior point moved the 6 runs
with interior-point steps by at most 6e-13 (rounding: the band LU sums in another
order), with every solve-path count equal; mpc-nlp's ``max_iter`` 100 -> 300 (issue
13) moved leader_brake/mpc-nlp and us06/mpc-nlp by at most 8e-13 (one step each
converges warm instead of after a cold retry); issue 12's Riccati factorisation of
the interior point's Newton system moved the 7 runs with interior-point steps by at
most 1.5e-13, every solve-path count equal; the banded path's fixing form moved 7 runs
by at most 1.6e-13, every count equal; its candidates compiled (numba's band LU and
solve instead of LAPACK's) moved 16 runs by at most 2.3e-14, and the soft banded
path's search compiled 6 runs by at most 5.8e-13, and the parametric maps built on
the fixing form's factors udds/mpc-qp by 2.7e-16, every count equal; the banded
paths' untangling of dependent active sets (issue 12) moved 3 mpc-qp runs of
leader_brake by at most 4.9e-9 (steps the interior point or OSQP answered to its
tolerance now answered exactly by the banded paths: decel5 23 -> 4 interior-point
steps, the default run 4 -> 3); the closed-form path compiled (its moments and jerk
summed stage by stage where numpy's dot products sum in BLAS's order) moved
closed_loop_approach and sine_leader's mpc-qp runs by at most 1.9e-14, every count
equal; the preparation of the next step between steps (issue 12, ``prepare``: each step
starts from the answer to its predicted QP) moved 16 mpc-qp runs, udds and us06 (also at
dt = 0.2) by at most 1.5e-7 (steps the interior point answered to its tolerance now
answered exactly: 2 -> 0, 1 -> 0 and 3 -> 1 interior-point steps), the others by at most
3e-10 (leader_brake at 5 m/s^2: 4 -> 2 interior-point steps) or rounding (5e-13), with
more parametric answers and fewer banded ones; the preparation's exact solve of the
active set a prepared interior-point answer shows changed no array, and only
leader_brake/decel5's counts (interior point 2 -> 1, soft banded 34 -> 2, banded 16 -> 49:
its emergency steps, whose commands the shield replaces); the parametric map of each
prepared banded answer built at once (``prepare_maps``: the next step, whose QP the
preparation predicted, is answered by it) moved 16 mpc-qp runs: udds by 6.8e-6, us06 by
4.0e-7, udds at dt = 0.2 by 1.6e-7, us06 at dt = 0.2 by 7.1e-8 (steps the banded paths
answered now answered by maps, each within the certificate's row tolerance of 1e-7: the
first jerks within 4e-6 of an exact solve, as the banded paths' are), the rest by at most
5.7e-14, with more parametric answers (udds 29 -> 75 of 100); the maps of the leader's stop
inside the horizon (``parametric.STOP + k``) moved leader_brake's mpc-qp runs (default, OSQP,
dt = 0.2) by at most 3.8e-14 (parametric answers 53 -> 83 of 100). Session 13 found that the
same code and versions round differently on another processor (an AMD EPYC: 16 mpc-qp runs
by up to 1.4e-13, every count equal; BLAS picks its kernels by processor), so the metadata
name the processor too, and the runs were recorded again on that machine with the code of
e62afcc (bit for bit what that commit gives there). Session 14's centred warm starts of the
interior point (``ipm_warm_centre``) moved 6 mpc-qp runs: udds by 5.0e-7, udds and us06 at
dt = 0.2 by 6.8e-8 (one answer each moved between the banded path and a map), us06 by
1.5e-10, leader_brake (also at dt = 0.2) by 4.4e-14: interior-point answers, each within
its tolerance, that the later exact paths start from. Session 15's arrival horizons
rounded to 1e-9 s (``data.T_QUANTUM``: the prepared step's grid is the one the step asks
for) moved 8 mpc-qp runs by at most 8.1e-11 (sine_leader; udds and us06 9.8e-13), every
count equal. Regenerate it only for an
intended change of behaviour, and say why in the commit::

    python scripts/regression.py --duration 10 --out tests/data/regression_10s.npz

With the same numpy, SciPy, OSQP and CasADi as the recording, on the same
processor, every array must be bit-identical and every solve-path count equal.
With other versions or on another processor the last bits of BLAS, LAPACK, OSQP
and IPOPT may differ; the arrays must then agree to 1e-6
(the solvers' own tolerances are 1e-7 and tighter) and no collision may appear
or vanish.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mpc_acc.tools.regression import ARRAYS, compare_runs, run_all

BASELINE = Path(__file__).parents[1] / "data" / "regression_10s.npz"


@pytest.fixture(scope="module")
def runs():
    with np.load(BASELINE) as f:
        old = {k: f[k] for k in f.files if k != "__meta__"}
        old_meta = json.loads(str(f["__meta__"]))
    new, new_meta = run_all(duration=10.0)
    return old, old_meta, new, new_meta


def test_same_runs(runs):
    _, old_meta, _, new_meta = runs
    assert sorted(old_meta["runs"]) == sorted(new_meta["runs"])


def test_bit_identical_or_within_solver_tolerance(runs):
    old, old_meta, new, new_meta = runs
    rep = compare_runs(old, old_meta, new, new_meta)
    if old_meta["versions"] == new_meta["versions"]:
        assert rep.ok, "\n".join(rep.lines)
    else:  # pragma: no cover - only on another set of library versions or another processor
        worst = max(rep.max_diff.values())
        assert worst < 1e-6, "\n".join(rep.lines)
        for key, m in old_meta["runs"].items():
            assert m["collision"] == new_meta["runs"][key]["collision"], key


def test_the_comparison_can_fail(runs):
    """A one-ulp change of one array and one changed count are both reported."""
    old, old_meta, _, _ = runs
    key = next(iter(old_meta["runs"]))
    changed = dict(old)
    arr = changed[f"{key}|gap"].copy()
    arr[-1] = np.nextafter(arr[-1], np.inf)
    changed[f"{key}|gap"] = arr
    meta = json.loads(json.dumps(old_meta))
    meta["runs"][key]["fallbacks"] = (meta["runs"][key]["fallbacks"] or 0) + 1
    rep = compare_runs(old, old_meta, changed, meta)
    assert not rep.ok and rep.identical == rep.total - 1 and rep.status_equal == rep.total - 1
    assert set(ARRAYS) >= {"gap", "v", "a", "jerk_cmd"}
