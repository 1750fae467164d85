"""Angle wrapping, written once for the whole project.

:func:`wrap_angle` is a numba ``njit`` scalar function, callable from Python and from
other compiled code; :func:`wrap_to_pi` is its NumPy form for arrays. Both compute
``((a + pi) mod 2 pi) - pi`` with Python's (floored) modulo, so they agree bit for bit
and map every finite angle into ``[-pi, pi)``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["TWO_PI", "wrap_angle", "wrap_to_pi"]

TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def wrap_angle(a):
    """Wrap the scalar angle ``a`` [rad] into ``[-pi, pi)``."""
    return (a + math.pi) % TWO_PI - math.pi


def wrap_to_pi(a):
    """Wrap angles (radians, scalar or array) into ``[-pi, pi)``: :func:`wrap_angle`'s
    arithmetic element-wise (NumPy's ``mod`` is Python's floored modulo)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi
