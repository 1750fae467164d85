"""Standalone state estimation: linear, extended and unscented Kalman filters.

Matrices and callables in, estimates out; no dependency on the rest of the
project. Familiar to filterpy users, with input validation, Joseph-form
updates, innovation gating, divergence recovery and a numba-compiled linear
core (:mod:`estimators.kernels`) that can be called from other compiled code.
"""

from . import kernels
from ._common import (
    CovarianceNotPositiveDefinite,
    FilterDivergedError,
    NoSteadyStateError,
    ResetEvent,
    gate_threshold,
)
from .angles import wrap_angle, wrap_to_pi
from .diagnostics import chi2_bounds, in_bounds, nees, nis
from .extended import ExtendedKalmanFilter, numerical_jacobian, wrap_angles
from .kalman import KalmanFilter
from .steady_state import (
    ObservabilityResult,
    SteadyState,
    observability,
    steady_state_gain,
    undetectable_modes,
)
from .unscented import UnscentedKalmanFilter, circular_mean, merwe_weights

__all__ = [
    "KalmanFilter",
    "ExtendedKalmanFilter",
    "UnscentedKalmanFilter",
    "steady_state_gain",
    "SteadyState",
    "observability",
    "ObservabilityResult",
    "undetectable_modes",
    "nees",
    "nis",
    "chi2_bounds",
    "in_bounds",
    "gate_threshold",
    "numerical_jacobian",
    "wrap_angle",
    "wrap_angles",
    "wrap_to_pi",
    "circular_mean",
    "merwe_weights",
    "CovarianceNotPositiveDefinite",
    "FilterDivergedError",
    "NoSteadyStateError",
    "ResetEvent",
    "kernels",
]
