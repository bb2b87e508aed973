"""approach/headway.py: the Eq. 12 headway, its three forms, for floats, arrays and CasADi symbols."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.approach.headway import Headway, target_headway
from mpc_acc.controllers import ControllerConfig

PARAMS = dict(v=st.floats(0.0, 50.0), v_l=st.floats(0.0, 50.0), P=st.floats(0.0, 10.0), tau=st.floats(0.1, 3.0),
              d=st.floats(1.0, 10.0), d_l=st.floats(1.0, 10.0))


@settings(max_examples=200, deadline=None)
@given(**PARAMS)
def test_headway_is_eq12_and_the_config_agrees(v, v_l, P, tau, d, d_l):
    cfg = ControllerConfig(P=P, tau_d=tau, d=d, d_l=d_l)
    want = P + tau * v + v * v / (2.0 * d) - v_l * v_l / (2.0 * d_l)
    assert target_headway(v, v_l, P, tau, d, d_l) == want == cfg.headway(v, v_l)
    hw = Headway.from_config(cfg)
    assert hw(v, v_l) == want
    assert hw.slope(v) == tau + v / d


@settings(max_examples=200, deadline=None)
@given(**PARAMS)
def test_the_other_forms_are_the_same_headway_up_to_rounding(v, v_l, P, tau, d, d_l):
    hw = Headway(P, tau, d, d_l)
    assert (hw.c_d, hw.c_dl, hw.quad) == (0.5 / d, 0.5 / d_l, 0.5 / d - 0.5 / d_l)
    # mpc-qp's target gap S(v_l, v_l) in Horner form, and mpc-nlp's graph form.
    assert hw.equilibrium(v_l) == P + v_l * (tau + v_l * (0.5 / d - 0.5 / d_l))
    assert hw.equilibrium(v_l) == pytest.approx(target_headway(v_l, v_l, P, tau, d, d_l), rel=1e-12, abs=1e-12)
    assert hw.polynomial(v, v_l) == P + tau * v + (0.5 / d) * v**2 - (0.5 / d_l) * v_l**2
    assert hw.polynomial(v, v_l) == pytest.approx(hw(v, v_l), rel=1e-12, abs=1e-12)


def test_hand_values():
    # The paper's defaults P = 6 m, tau_d = 1 s, d = d_l = 6 m/s^2: S(20, 10) = 6 + 20 + 400/12 - 100/12 = 51.
    hw = Headway(6.0, 1.0, 6.0, 6.0)
    assert hw(20.0, 10.0) == pytest.approx(51.0, rel=1e-15)
    assert hw.equilibrium(10.0) == 16.0  # d = d_l: the speed terms cancel, S = P + tau_d v_l
    assert Headway(6.0, 1.0, 4.0, 8.0).equilibrium(8.0) == pytest.approx(6.0 + 8.0 + 64.0 / 8.0 - 64.0 / 16.0)


def test_every_form_works_on_arrays():
    hw = Headway(6.0, 1.0, 5.0, 7.0)
    v, v_l = np.array([0.0, 10.0, 30.0]), np.array([5.0, 10.0, 20.0])
    want = np.array([hw(float(a), float(b)) for a, b in zip(v, v_l, strict=True)])
    np.testing.assert_array_equal(hw(v, v_l), want)
    np.testing.assert_array_equal(target_headway(v, v_l, 6.0, 1.0, 5.0, 7.0), want)
    np.testing.assert_allclose(hw.polynomial(v, v_l), want, rtol=1e-14)
    np.testing.assert_allclose(hw.equilibrium(v_l), [hw(float(b), float(b)) for b in v_l], rtol=1e-14)


def test_polynomial_form_builds_casadi_graphs():
    ca = pytest.importorskip("casadi")
    hw = Headway(6.0, 1.0, 5.0, 7.0)
    v, v_l = ca.SX.sym("v"), ca.SX.sym("v_l")
    f = ca.Function("S", [v, v_l], [hw.polynomial(v, v_l), target_headway(v, v_l, *hw.params)])
    poly, quotient = (float(z) for z in f(23.0, 17.0))
    assert poly == hw.polynomial(23.0, 17.0)
    assert quotient == hw(23.0, 17.0)
    # dS/dv of the graph is the slope.
    grad = ca.Function("dS", [v, v_l], [ca.jacobian(hw.polynomial(v, v_l), v)])
    assert float(grad(23.0, 17.0)) == pytest.approx(hw.slope(23.0), rel=1e-15)
