"""common/commands.py: the clip and the braking law, each law's parameterisation against hand values."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.controllers import ControllerConfig
from mpc_acc.controllers.common.commands import (
    FALLBACK_DECEL,
    FALLBACK_JERK,
    brake_jerk,
    braking_jerk,
    clip_jerk,
)
from mpc_acc.limits import PROFILES

CFG = ControllerConfig(dt=0.1)  # JIS D 0801: a in [-3, 2] m/s^2
LIM = CFG.limits
FREE = replace(CFG, limits=PROFILES["none"])


def test_brake_jerk_reaches_the_target_without_overshoot():
    assert brake_jerk(0.0, -3.0, 5.0, 0.1) == -5.0  # at the jerk limit
    assert brake_jerk(-2.8, -3.0, 5.0, 0.1) == pytest.approx(-2.0)  # the last partial step
    assert brake_jerk(1.0, 0.0, 5.0, 0.1) == -5.0
    assert brake_jerk(0.0, -3.0, math.inf, 0.1) == pytest.approx(-30.0)  # unbounded: one step


def test_braking_law_inside_and_outside_the_headway():
    S = CFG.headway(20.0, 15.0)
    jl = 1.5
    inside = braking_jerk(20.0, 0.0, S - 1.0, 15.0, jl, CFG)
    outside = braking_jerk(20.0, -1.0, S + 1.0, 15.0, jl, CFG)
    assert inside == brake_jerk(0.0, LIM.a_min, jl, 0.1) == -jl  # towards a_min
    assert outside == brake_jerk(-1.0, 0.0, jl, 0.1) == jl  # towards a = 0
    assert braking_jerk(20.0, -1.0, math.inf, math.nan, jl, CFG) == jl  # no leader: towards 0


def test_the_shield_brakes_whatever_the_gap():
    # inside_only=False: towards a_min even far outside the headway, and without a leader.
    for gap, v_l in ((500.0, 15.0), (math.inf, math.nan), (math.nan, math.nan)):
        assert braking_jerk(20.0, 0.0, gap, v_l, 1.5, CFG, inside_only=False) == -1.5


def test_without_finite_limits_the_fallback_values_or_none():
    S = FREE.headway(20.0, 15.0)
    # a_min = -inf: the target is FALLBACK_DECEL; jerk limit inf: FALLBACK_JERK (mpc-qp, do-mpc) ...
    assert braking_jerk(20.0, 0.0, S - 1.0, 15.0, math.inf, FREE) == -FALLBACK_JERK
    assert braking_jerk(20.0, FALLBACK_DECEL + 0.2, S - 1.0, 15.0, math.inf, FREE) == pytest.approx(-2.0)
    # ... or unbounded (mpc-nlp: no_limit_jerk = inf): a_min in one step.
    u = braking_jerk(20.0, 0.0, S - 1.0, 15.0, math.inf, FREE, no_limit_jerk=math.inf)
    assert u == FALLBACK_DECEL / 0.1


@settings(max_examples=300, deadline=None)
@given(j=st.floats(-50.0, 50.0), a=st.floats(-6.0, 4.0), jl=st.floats(0.1, 10.0))
def test_clip_is_the_band_where_it_exists_and_the_jerk_limit_has_the_last_word(j, a, jl):
    u = clip_jerk(j, a, jl, CFG)
    lo_r, hi_r = (LIM.a_min - a) / 0.1, (LIM.a_max - a) / 0.1
    lo, hi = max(-jl, lo_r), min(jl, hi_r)
    if lo <= hi:
        assert u == min(max(j, lo), hi)
    else:  # a already outside its limits, farther than one step at jl: back at the jerk limit
        assert u == (jl if lo_r > jl else -jl)
    assert clip_jerk(math.nan, a, jl, CFG) == clip_jerk(0.0, a, jl, CFG)
