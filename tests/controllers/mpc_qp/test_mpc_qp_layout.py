"""mpc-qp's QP layout (controllers/mpc_qp/layout.py) and the banded system read from it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mpc_acc.controllers import ControllerConfig
from mpc_acc.controllers.mpc_qp import MpcQpController, layout
from mpc_acc.controllers.mpc_qp.banded_layout import banded_layout
from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind
from mpc_acc.limits import PROFILES


@pytest.mark.parametrize("N", [2, 5, 50])
def test_row_blocks_cover_every_row_once(N):
    lay = QpLayout(N, 1.05)
    seen = np.zeros(lay.m, dtype=int)
    for block in lay.blocks.values():
        seen[block.rows] += 1
        assert block.size == (3 if block.name == "init" else 3 * N if block.name == "dynamics" else N)
    np.testing.assert_array_equal(seen, 1)
    starts = [b.start for b in lay.blocks.values()]
    assert starts == sorted(starts) and starts[0] == 0
    assert lay.m == lay.A.shape[0] == 3 + 3 * N + 7 * N and lay.n == lay.A.shape[1] == 3 * (N + 1) + 3 * N
    # Every row of A has an entry (no empty block), and every column too.
    assert np.all(np.diff(lay.A.tocsr().indptr) > 0) and np.all(np.diff(lay.A.indptr) > 0)


def test_blocks_by_kind_and_structure():
    N = 6
    lay = QpLayout(N, 1.05)
    A = lay.A.tocsr()
    kinds = [b.kind for b in lay.blocks.values()]
    order = [RowKind.EQUALITY, RowKind.BOUND, RowKind.SOFT, RowKind.SLACK]
    assert [order.index(k) for k in kinds] == sorted(order.index(k) for k in kinds)
    slack_cols = np.arange(lay.isg, lay.n)
    for b in lay.blocks.values():
        rows = A[b.rows]
        touches_slack = np.isin(rows.indices, slack_cols)
        if b.kind == RowKind.BOUND:
            # One variable per row (it becomes a row of the banded system), never a slack.
            assert np.all(np.diff(rows.indptr) == 1) and not touches_slack.any(), b.name
        elif b.kind == RowKind.SOFT:
            assert all(np.isin(rows[i].indices, slack_cols).sum() == 1 for i in range(b.size)), b.name
        elif b.kind == RowKind.SLACK:
            assert np.all(np.diff(rows.indptr) == 1) and touches_slack.all(), b.name
        else:
            assert not touches_slack.any(), b.name
    assert [b.name for b in lay.bound_blocks] == ["accel", "v_min", "jerk"]
    np.testing.assert_array_equal(lay.bound_rows, np.arange(lay.blocks["accel"].start, lay.blocks["jerk"].stop))
    assert lay.kind_rows(RowKind.SOFT) == slice(lay.blocks["time_gap"].start, lay.blocks["v_set"].stop)
    # The planned time gap sits on the time-gap rows' speed entries.
    tg_rows = A[lay.rows("time_gap")].toarray()
    np.testing.assert_array_equal(tg_rows[:, [3 * k + 1 for k in range(1, N + 1)]], -1.05 * np.eye(N))


def test_default_bounds_follow_the_blocks():
    lay = QpLayout(4, 1.0)
    lb, ub = lay.default_bounds()
    assert np.all(lb[lay.rows("v_min")] == 0.0) and np.all(ub[lay.rows("v_min")] == math.inf)
    assert np.all(ub[lay.rows("time_gap")] == math.inf) and np.all(lb[lay.rows("v_set")] == -math.inf)
    assert np.all(lb[lay.kind_rows(RowKind.SLACK)] == 0.0) and np.all(ub[lay.kind_rows(RowKind.SLACK)] == math.inf)
    # The controller writes the set speed and a constant jerk limit once.
    cfg = ControllerConfig(limits=PROFILES["jis-d0801"], horizon=4, v_set=27.0)
    data = MpcQpController(cfg).data
    assert np.all(data.upper[lay.rows("v_set")] == 27.0)
    assert np.all(data.upper[lay.rows("jerk")] == 2.5) and np.all(data.lower[lay.rows("jerk")] == -2.5)


def test_shift_stays_inside_each_block():
    lay = QpLayout(7, 1.0)
    for b in lay.blocks.values():
        moved = lay.perm_y[b.rows]
        assert np.all((moved >= b.start) & (moved < b.stop)), b.name


@pytest.mark.parametrize("N", [3, 50])
def test_banded_system_holds_the_equality_and_bound_rows(N):
    lay = QpLayout(N, 1.05)
    plain, full = banded_layout(lay, False), banded_layout(lay, True)
    eq = np.arange(lay.kind_rows(RowKind.EQUALITY).start, lay.kind_rows(RowKind.EQUALITY).stop)
    np.testing.assert_array_equal(plain.rows, eq)
    np.testing.assert_array_equal(full.rows, np.sort(np.concatenate([eq, lay.bound_rows])))
    np.testing.assert_array_equal(full.bound_rows, lay.bound_rows)
    # States and jerks are unknowns, slacks are not; the bandwidth does not grow with N.
    np.testing.assert_array_equal(full.variables, np.arange(lay.isg))
    assert (plain.kl, plain.ku, full.kl, full.ku) == (4, 4, 7, 7)
    assert full.M == lay.isg + eq.size + lay.bound_rows.size


def test_a_new_bound_block_is_added_in_one_place(monkeypatch):
    # A bound block added to ROW_BLOCKS (here a second acceleration bound) gets its rows, its
    # default bounds, its warm-start shift and its place in the banded system from the spec.
    extra = dataclasses.replace(layout.ROW_BLOCKS[2], name="accel_2", lower=-1.0, upper=1.0)
    blocks = (*layout.ROW_BLOCKS[:3], extra, *layout.ROW_BLOCKS[3:])
    monkeypatch.setattr(layout, "ROW_BLOCKS", blocks)
    N = 5
    lay = QpLayout(N, 1.0)
    b = lay.blocks["accel_2"]
    assert b.start == lay.blocks["accel"].stop and lay.m == _shipped_rows(N) + N
    lb, ub = lay.default_bounds()
    assert np.all(lb[b.rows] == -1.0) and np.all(ub[b.rows] == 1.0)
    np.testing.assert_array_equal(lay.perm_y[b.start:b.stop - 1], np.arange(b.start + 1, b.stop))
    full = banded_layout(lay, True)
    assert set(range(b.start, b.stop)) <= set(full.rows.tolist()) and full.bound_rows.size == 4 * N
    assert (full.kl, full.ku) == (8, 8)  # one more multiplier per stage


def _shipped_rows(N: int) -> int:
    """Rows of the shipped layout."""
    return 3 + 3 * N + 7 * N


def test_controller_exposes_its_layout():
    ctrl = MpcQpController(ControllerConfig(horizon=12))
    assert ctrl.layout.N == 12 and ctrl.layout.m == _shipped_rows(12)
    assert ctrl.layout.describe()[0][:4] == ("init", "equality", 0, 3)
