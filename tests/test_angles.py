"""estimators.angles: the one angle wrap (scalar njit and its NumPy form)."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from estimators.angles import wrap_angle, wrap_to_pi


def test_wrap_angle_hand_values():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == -math.pi  # [-pi, pi): +pi maps to -pi
    assert wrap_angle(-math.pi) == -math.pi
    assert math.isclose(wrap_angle(7.0), 7.0 - 2.0 * math.pi, abs_tol=1e-15)
    assert math.isclose(wrap_angle(-7.0), -7.0 + 2.0 * math.pi, abs_tol=1e-15)
    assert math.isclose(wrap_angle(3.5 * math.pi), -0.5 * math.pi, abs_tol=1e-14)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    k = (a - w) / (2.0 * math.pi)  # a whole number of turns was removed
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)


def test_array_form_equals_scalar_form():
    a = np.random.default_rng(0).uniform(-50.0, 50.0, 1000)
    np.testing.assert_array_equal(wrap_to_pi(a), [wrap_angle(v) for v in a])
