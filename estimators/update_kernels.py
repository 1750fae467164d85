"""The compiled Kalman measurement update (:func:`kf_update`, :func:`kf_update_unchecked`;
re-exported by :mod:`estimators.kernels`, whose docstring gives the shapes and the
method): the dense update of the library's :class:`~estimators.KalmanFilter`."""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernel_checks import (
    _FM,
    STATUS_GATED,
    STATUS_OK,
    STATUS_S_NOT_PD,
    STATUS_U_NONFINITE,
    STATUS_Z_NONFINITE,
    _add_sparse_product,
    _cholesky_lower,
    kf_health,
)


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_update(x, P, z, H, D, u, R, y, S, K, work, gate, joseph, symmetrize):
    """Measurement update in place; see the module docstring for shapes."""
    nis, status = kf_update_unchecked(x, P, z, H, D, u, R, y, S, K, work, gate, joseph,
                                      symmetrize)
    if status != STATUS_OK:
        return nis, status
    return nis, kf_health(x, P, work)


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_update_unchecked(x, P, z, H, D, u, R, y, S, K, work, gate, joseph, symmetrize):
    """:func:`kf_update` without the final :func:`kf_health` (``STATUS_OK`` when the
    update was applied): for a caller that checks the covariance itself. The steps:
    the innovation and its covariance (:func:`_innovation`), the NIS through the
    Cholesky factor L of S (:func:`whitened_nis`) and the gate, the gain
    (:func:`_gain`), then x <- x + K y and P from W = (I - K H) P
    (:func:`_covariance_update`)."""
    for r in range(z.shape[0]):
        if not math.isfinite(z[r]):
            return np.nan, STATUS_Z_NONFINITE
    for j in range(u.shape[0]):
        if not math.isfinite(u[j]):
            return np.nan, STATUS_U_NONFINITE
    HP = work[0]  # (l, n) block: H P
    L = work[1]  # (l, l) block: Cholesky factor of S
    Kt = work[2]  # (l, n) block: K' = S^-1 H P
    _innovation(x, P, z, H, D, u, R, y, S, HP)
    l = z.shape[0]
    for r in range(l):
        for c in range(r + 1):
            L[r, c] = S[r, c]
    if not _cholesky_lower(L, l):
        return np.nan, STATUS_S_NOT_PD
    nis = whitened_nis(L, y, Kt[0], l)
    if nis > gate:
        return nis, STATUS_GATED
    n = x.shape[0]
    _gain(HP, L, Kt, K, n, l)
    for i in range(n):  # x <- x + K y
        s = 0.0
        for r in range(l):
            s += K[i, r] * y[r]
        x[i] += s
    _covariance_update(P, K, HP, S, work[1], work[2], n, l, joseph, symmetrize)
    return nis, STATUS_OK


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _innovation(x, P, z, H, D, u, R, y, S, HP):
    """HP = H P (l, n), S = (H P) H' + R symmetrised (l, l) and y = z - H x - D u (l,)."""
    n, l, m = x.shape[0], z.shape[0], u.shape[0]
    HP[:l, :n] = 0.0
    _add_sparse_product(H, P, HP)
    for r in range(l):
        for c in range(r, l):
            s = 0.0
            for k in range(n):
                s += HP[r, k] * H[c, k]
            S[r, c] = s
            S[c, r] = s
    for r in range(l):
        for c in range(r, l):
            v = S[r, c] + 0.5 * (R[r, c] + R[c, r])
            S[r, c] = v
            S[c, r] = v
    for r in range(l):
        s = z[r]
        for k in range(n):
            s -= H[r, k] * x[k]
        for j in range(m):
            s -= D[r, j] * u[j]
        y[r] = s


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def whitened_nis(L, y, v, l):
    """NIS = |L^-1 y|^2 with L L' = S (the first ``l`` entries), the whitened innovation
    into ``v`` (``v`` may be ``y`` itself: forward substitution reads only the entries
    already whitened)."""
    nis = 0.0
    for r in range(l):
        s = y[r]
        for p in range(r):
            s -= L[r, p] * v[p]
        s /= L[r, r]
        v[r] = s
        nis += s * s
    return nis


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _gain(HP, L, Kt, K, n, l):
    """K' = S^-1 (H P) into ``Kt`` (its (l, n) block) by forward then backward
    substitution on the rows of HP, and its transpose K (n, l)."""
    for r in range(l):
        for j in range(n):
            Kt[r, j] = HP[r, j]
    for r in range(l):
        for p in range(r):
            c = L[r, p]
            for j in range(n):
                Kt[r, j] -= c * Kt[p, j]
        d = 1.0 / L[r, r]
        for j in range(n):
            Kt[r, j] *= d
    for r in range(l - 1, -1, -1):
        for p in range(r + 1, l):
            c = L[p, r]
            for j in range(n):
                Kt[r, j] -= c * Kt[p, j]
        d = 1.0 / L[r, r]
        for j in range(n):
            Kt[r, j] *= d
    for i in range(n):
        for r in range(l):
            K[i, r] = Kt[r, i]


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _covariance_update(P, K, HP, S, W, M, n, l, joseph, symmetrize):
    """P from W = (I - K H) P = P - K (H P): the Joseph form (``joseph``) or W itself,
    then mirrored (``symmetrize``, the simple form only). ``W`` and ``M`` are scratch
    (their (n, n) and (n, l) blocks)."""
    for i in range(n):
        for j in range(n):
            W[i, j] = P[i, j]
        for r in range(l):
            kr = K[i, r]
            if kr != 0.0:
                for j in range(n):
                    W[i, j] -= kr * HP[r, j]
    if joseph:
        # M = K R - W H'   (n, l). W H' = P H' - K H P H' = (H P)' - K (S - R) holds for
        # any K, so M = K S - (H P)': the residual of the gain equation K S = P H', which
        # is what makes the Joseph form first-order insensitive to errors in K.
        for i in range(n):
            for c in range(l):
                s = -HP[c, i]
                for r in range(l):
                    s += K[i, r] * S[r, c]
                M[i, c] = s
        # P = W + M K' = (I-KH) P (I-KH)' + K R K'; the exact result is symmetric, so
        # only the upper triangle is computed and then mirrored
        for i in range(n):
            for j in range(i, n):
                s = W[i, j]
                for c in range(l):
                    s += M[i, c] * K[j, c]
                P[i, j] = s
                P[j, i] = s
        return
    for i in range(n):
        for j in range(n):
            P[i, j] = W[i, j]
    if symmetrize:
        for i in range(n):
            for j in range(i + 1, n):
                a = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = a
                P[j, i] = a
