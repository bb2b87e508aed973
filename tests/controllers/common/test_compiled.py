"""Compiled functions called without numba's dispatch (controllers/common/compiled.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_acc.controllers.common.compiled import direct

numba = pytest.importorskip("numba")


def test_one_signature_gives_its_entry_point_with_the_same_results():
    @numba.njit
    def f(x, y):
        return math.sqrt(x) * y - x / 3.0

    assert direct(f) is f  # nothing compiled yet: the dispatcher (it compiles on the first call)
    f(2.0, 3.0)
    g = direct(f)
    assert g is not f and not isinstance(g, numba.core.registry.CPUDispatcher)
    for x, y in [(2.0, 3.0), (1e-300, -7.5), (0.0, math.inf), (4, 5)]:  # an int is unboxed as float64 too
        a, b = f(float(x), float(y)), g(x, y)
        assert a == b or (math.isnan(a) and math.isnan(b))
    assert math.isnan(g(-1.0, 1.0))  # sqrt of a negative: NaN in both (numba's error model is numpy's)


def test_an_array_kernel_and_several_signatures():
    @numba.njit
    def first_positive(x, n):
        for i in range(n):
            if x[i] > 0.0:
                return i
        return -1

    first_positive(np.zeros(3), 3)
    g = direct(first_positive)
    x = np.array([-1.0, -2.0, 0.5, 3.0])
    assert g(x, 4) == first_positive(x, 4) == 2
    first_positive(np.zeros(3, dtype=np.float32), 3)  # a second signature: no single code to call
    assert direct(first_positive) is first_positive


def test_a_python_function_is_returned_as_it_is():
    def h(x):
        return x

    assert direct(h) is h
