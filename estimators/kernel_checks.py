"""The status codes of the compiled Kalman filter kernels (:mod:`estimators.kernels`, which
re-exports everything here) and the pieces that the predict, the update and their callers
share: the sparse row product, the Cholesky factor, the covariance health test, the cheap
diagonal test and the divergence reset."""

from __future__ import annotations

import math

import numba
import numpy as np

_FM = False  # IEEE semantics: the same bits whether compiled now or loaded from the cache

STATUS_OK = 0
STATUS_GATED = -1
STATUS_X_NONFINITE = 1
STATUS_P_NONFINITE = 2
STATUS_P_NOT_PSD = 3
STATUS_S_NOT_PD = 4
STATUS_Z_NONFINITE = 5
STATUS_U_NONFINITE = 6

STATUS_TEXT = {
    STATUS_OK: "ok",
    STATUS_GATED: "measurement gated (NIS above threshold)",
    STATUS_X_NONFINITE: "state estimate is not finite",
    STATUS_P_NONFINITE: "covariance is not finite",
    STATUS_P_NOT_PSD: "covariance is not positive semi-definite",
    STATUS_S_NOT_PD: "innovation covariance S is not positive definite",
    STATUS_Z_NONFINITE: "measurement z is not finite",
    STATUS_U_NONFINITE: "input u is not finite",
}


def make_work(n: int, l: int = 0) -> np.ndarray:
    """Allocate the ``(3, w, w)`` scratch buffer, ``w = max(n, l)``."""
    w = max(n, l)
    return np.zeros((3, w, w))


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _add_sparse_product(A, B, out):
    """out += A B (A (r, k), B (k, c), out (r, c)), row by row over the non-zeros of A
    only: the products H P and F P of the update and the predict, whose H and F are
    mostly zeros. Each out[i, j] sums its terms in increasing k."""
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _cholesky_lower(A, k):
    """In-place lower Cholesky factor of ``A[:k, :k]``; False if not PD."""
    for j in range(k):
        s = A[j, j]
        for p in range(j):
            s -= A[j, p] * A[j, p]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, k):
            t = A[i, j]
            for p in range(j):
                t -= A[i, p] * A[j, p]
            A[i, j] = t / d
    return True


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_health(x, P, work):
    """Return a status code for the state ``x`` and covariance ``P``."""
    return covariance_health(x, P, work[2])


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_reset(x, P, x_good, x_initial, P0_reset):
    """Divergence recovery in place: ``x`` <- the last good estimate (its non-finite
    entries from ``x_initial``), ``P`` <- ``P0_reset``."""
    n = x.shape[0]
    for i in range(n):
        x[i] = x_good[i] if math.isfinite(x_good[i]) else x_initial[i]
        for j in range(n):
            P[i, j] = P0_reset[i, j]


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def covariance_health(x, P, A):
    """:func:`kf_health` with the ``(n, n)`` scratch ``A`` for the Cholesky test."""
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return STATUS_X_NONFINITE
    dmax = 0.0
    for i in range(n):
        for j in range(n):
            if not math.isfinite(P[i, j]):
                return STATUS_P_NONFINITE
        if abs(P[i, i]) > dmax:
            dmax = abs(P[i, i])
    jitter = 1e-9 * dmax + 1e-300
    for i in range(n):
        for j in range(i + 1):
            A[i, j] = P[i, j]
        A[i, i] += jitter
    if not _cholesky_lower(A, n):
        return STATUS_P_NOT_PSD
    return STATUS_OK


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_diag_ok(P):
    """True if every diagonal entry of ``P`` is >= 0 (not NaN): the cheap part of
    :func:`kf_health`, for a caller that runs the full check later."""
    for i in range(P.shape[0]):
        if not P[i, i] >= 0.0:
            return False
    return True
