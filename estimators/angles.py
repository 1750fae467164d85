"""Angle wrapping, written once for the library and its compiled callers."""

from __future__ import annotations

import math

import numba

_TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def wrap_angle(a):
    """``a`` wrapped into [-pi, pi): (a + pi) mod 2 pi - pi (a scalar; callable from Python
    and from numba code)."""
    return (a + math.pi) % _TWO_PI - math.pi
