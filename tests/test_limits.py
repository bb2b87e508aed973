"""The jerk-limit table: the scalar fast branch must equal numpy's interpolation bit for bit."""

from __future__ import annotations

import math

import numpy as np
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
