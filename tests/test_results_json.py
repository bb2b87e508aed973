"""Every result type of the public API gives plain JSON through ``to_dict()``, consistent with the object."""

from __future__ import annotations

import json

import pytest

import mpc_acc as acc
from problems import PAPER, PAPER_TF


def _json(d):
    return json.loads(json.dumps(d, allow_nan=False))  # raises on NaN or a non-JSON value


def test_closed_form():
    cf = acc.solve_closed_form(PAPER)
    d = _json(cf.to_dict())
    assert d["tf"] == pytest.approx(PAPER_TF) and d["cost"] == cf.cost
    assert d["coefficients"] == [float(c) for c in cf.coeffs] and d["summary"]["min_accel"] < 0.0


def test_collocation():
    col = acc.solve_collocation(PAPER)
    d = _json(col.to_dict())
    assert d["success"] and d["tf"] == pytest.approx(PAPER_TF)
    assert d["settings"]["intervals"] == 40 and d["cost"] == pytest.approx(acc.solve_closed_form(PAPER).cost, rel=1e-8)


def test_simulation():
    res = acc.simulate(acc.load_scenario("leader_brake", ["simulation.duration=5"]))
    d = _json(res.to_dict())
    assert d["steps"] == res.t.size == 50 and d["metrics"]["min_gap"] == res.metrics["min_gap"]
    assert sum(d["solver"]["statuses"].values()) == 50
    assert all(type(k) is str for k in res.solver["statuses"])  # plain strings, not the status enum
