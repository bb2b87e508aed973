"""Limit profiles: validation, and the jerk-limit table's scalar fast branch (numpy's interpolation bit for bit)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mpc_acc.limits import PROFILES


@given(v=st.floats(allow_nan=True, allow_infinity=True), name=st.sampled_from(sorted(PROFILES)))
def test_scalar_jerk_limit_is_numpys_interp(v, name):
    lim = PROFILES[name]
    want = np.interp(np.asarray(v), np.asarray(lim.jerk_speeds, dtype=float), np.asarray(lim.jerk_values, dtype=float))
    got = lim.jerk_limit(v)
    assert (got == want) or (math.isnan(got) and math.isnan(want))


def test_scalar_jerk_limit_at_the_table_knots_and_between():
    lim = PROFILES["iso-15622-2018"]  # 5, 4, 2.5 m/s^3 at 0, 5, 20 m/s
    for v, want in ((0.0, 5.0), (2.5, 4.5), (5.0, 4.0), (12.5, 3.25), (20.0, 2.5), (35.0, 2.5), (-1.0, 5.0)):
        assert lim.jerk_limit(v) == want
    np.testing.assert_array_equal(lim.jerk_limit(np.array([0.0, 12.5])), [5.0, 3.25])


@pytest.mark.parametrize(("field", "value"), [
    ("a_min", 0.5), ("a_max", -0.5), ("a_min", math.nan), ("a_max", math.nan),
    ("jerk_values", (0.0,)), ("jerk_values", (-1.0,)), ("time_gap", -0.1), ("time_gap", math.nan),
])
def test_inconsistent_profile_is_rejected(field, value):
    # a = 0 must be allowed (a_min <= 0 <= a_max), jerk limits positive, time gap >= 0.
    with pytest.raises(ValueError, match=field.split("_")[0]):
        replace(PROFILES["jis-d0801"], **{field: value})


def test_shipped_profiles_are_valid():
    for prof in PROFILES.values():
        assert replace(prof) == prof


@given(v=st.floats(allow_nan=True, allow_infinity=True), name=st.sampled_from(sorted(PROFILES)),
       as_numpy=st.booleans())
def test_jerk_limit_at_is_the_vectorised_limit(v, name, as_numpy):
    prof = PROFILES[name]
    x = np.float64(v) if as_numpy else v
    got = prof.jerk_limit_at(x)
    want = float(np.interp(v, prof.jerk_speeds, prof.jerk_values))
    assert type(got) is float
    assert (math.isnan(got) and math.isnan(want)) or got == want
