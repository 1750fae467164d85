"""Numba-compiled, allocation-free Kalman filter kernels.

These are the compiled core of :class:`estimators.KalmanFilter`. They are
public so that a caller with its own ``@numba.njit`` loop (an environment step,
a Monte Carlo batch) can call them without any Python overhead. They do **no
shape checking**: pass C-contiguous float64 arrays of the documented shapes,
or use the :class:`~estimators.KalmanFilter` class, which validates its inputs
and owns correctly sized buffers (``kf.x``, ``kf.P``, ``kf.work`` ...).

Shapes: ``n`` states, ``m`` inputs, ``l`` measurements in this update,
``w = max(n, l)``.

``kf_predict(x, P, F, B, u, GQGt, work) -> status``
    In place: ``x <- F x + B u``, ``P <- F P F' + GQGt`` (upper triangle
    computed, mirrored, so ``P`` stays exactly symmetric). ``x (n,)``,
    ``P (n,n)``, ``F (n,n)``, ``B (n,m)``, ``u (m,)``, ``GQGt (n,n)`` (the
    precomputed ``G Q G'``), ``work (3,w,w)`` scratch. Use ``m = 0`` arrays
    (``B`` of shape ``(n,0)``, ``u`` of shape ``(0,)``) when there is no input.

``kf_update(x, P, z, H, D, u, R, y, S, K, work, gate, joseph, symmetrize)
-> (nis, status)``
    In place measurement update with innovation ``y = z - H x - D u``,
    ``S = H P H' + R``, ``K = P H' S^-1``, ``x <- x + K y`` and either the
    Joseph form ``P <- (I-KH) P (I-KH)' + K R K'`` (``joseph=True``) or the
    simple form ``P <- (I-KH) P``. Outputs ``y (l,)``, ``S (l,l)``, ``K (n,l)``
    are written (``K`` only when the update is applied). ``gate`` is the NIS
    threshold (``np.inf`` disables gating): when ``nis = y' S^-1 y > gate``
    nothing in ``x``/``P`` changes and ``status = STATUS_GATED``.

``kf_reset(x, P, x_good, x_initial, P0_reset)``
    Divergence recovery in place (the one used by every filter's reset mode).

``kf_health(x, P, work) -> status`` (``covariance_health(x, P, A)``: scratch ``A (n,n)``)
    ``STATUS_OK``, or the first problem found: non-finite state, non-finite
    covariance, covariance not positive semi-definite (a Cholesky
    factorisation of ``P + 1e-9 max(diag P) I`` fails).

``kf_predict_block2(x, P, F, B, u, GQGt, work, blk) -> status`` and
``kf_update_unchecked(...)`` (same arguments as ``kf_update``)
    The same steps without the final ``kf_health`` (for a caller that runs it once
    after several calls); ``kf_predict_block2`` takes an ``F`` whose non-zeros lie in
    blocks of at most two states (``blk`` from :func:`block2_layout`) and costs
    ``O(n^2)``, with results bit for bit equal to ``kf_predict``'s. ``kf_diag_ok(P)``
    is the cheap per-call check (every diagonal >= 0).

Status codes (module constants): ``STATUS_OK=0``, ``STATUS_GATED=-1``,
``STATUS_X_NONFINITE=1``, ``STATUS_P_NONFINITE=2``, ``STATUS_P_NOT_PSD=3``,
``STATUS_S_NOT_PD=4``, ``STATUS_Z_NONFINITE=5``, ``STATUS_U_NONFINITE=6``.
Codes 5 and 6 are returned before anything is modified; codes 1-3 are
returned after the step (the caller decides how to recover); code 4 leaves
``x``/``P`` untouched.

The matrix products are written as explicit loops that exploit the low rank of
``K H``: ``(I-KH) P = P - K (H P)`` and ``(I-KH) P (I-KH)' = W - (W H') K'``
with ``W = (I-KH) P``, about ``4 n^2 l`` multiply-adds instead of ``2 n^3``.

The predicts are here; the status codes, the health check, the reset and the Cholesky
factor in :mod:`estimators.kernel_checks`, the update in :mod:`estimators.update_kernels`.
Import them from this module (it re-exports both).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernel_checks import (  # noqa: F401  (re-exported: the library's public kernels)
    _FM,
    STATUS_GATED,
    STATUS_OK,
    STATUS_P_NONFINITE,
    STATUS_P_NOT_PSD,
    STATUS_S_NOT_PD,
    STATUS_TEXT,
    STATUS_U_NONFINITE,
    STATUS_X_NONFINITE,
    STATUS_Z_NONFINITE,
    _add_sparse_product,
    _cholesky_lower,
    covariance_health,
    kf_diag_ok,
    kf_health,
    kf_reset,
    make_work,
)
from .update_kernels import kf_update, kf_update_unchecked, whitened_nis  # noqa: F401  (re-exported)

__all__ = [
    "kf_predict",
    "kf_update",
    "kf_health",
    "covariance_health",
    "kf_reset",
    "kf_predict_block2",
    "kf_update_unchecked",
    "whitened_nis",
    "kf_diag_ok",
    "block2_layout",
    "make_work",
    "STATUS_TEXT",
]


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _state_predict(x, F, B, u, work):
    """x <- F x + B u in place (through work[0, 0]); False if u is not finite."""
    n = x.shape[0]
    m = u.shape[0]
    for j in range(m):
        if not math.isfinite(u[j]):
            return False
    xn = work[0, 0]
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += F[i, k] * x[k]
        for j in range(m):
            s += B[i, j] * u[j]
        xn[i] = s
    for i in range(n):
        x[i] = xn[i]
    return True


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_predict(x, P, F, B, u, GQGt, work):
    """Time update in place; see the module docstring for shapes."""
    n = x.shape[0]
    if not _state_predict(x, F, B, u, work):
        return STATUS_U_NONFINITE
    # W = F P   (i-k-j loop order: inner loop contiguous)
    W = work[1]
    W[:n, :n] = 0.0
    _add_sparse_product(F, P, W)
    nnz = 0
    for i in range(n):
        for k in range(n):
            if F[i, k] != 0.0:
                nnz += 1
    if 2 * nnz < n * n:
        # sparse F (block structure of sampled mechanical models): P = F W' + GQG',
        # rows accumulated over the non-zeros of F only, then symmetrised
        Wt = work[2]
        for i in range(n):
            for j in range(n):
                Wt[j, i] = W[i, j]
        P[:, :] = GQGt
        _add_sparse_product(F, Wt, P)
        for i in range(n):
            for j in range(i + 1, n):
                a = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = a
                P[j, i] = a
    else:
        # dense F: P = W F' + GQG', upper triangle computed and mirrored
        for i in range(n):
            for j in range(i, n):
                s = GQGt[i, j]
                for k in range(n):
                    s += W[i, k] * F[j, k]
                P[i, j] = s
                P[j, i] = s
    return kf_health(x, P, work)


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_predict_block2(x, P, F, B, u, GQGt, work, blk):
    """:func:`kf_predict` for an ``F`` whose non-zeros lie in blocks of at most two
    states (``blk[i]``: the block of row ``i``, ascending, ``-1`` padded; see
    :func:`block2_layout`), without the final :func:`kf_health`: ``O(n^2)`` instead of
    ``O(n^3)``. The operations, and their order, are those of :func:`kf_predict`'s
    sparse branch, so ``x`` and ``P`` come out bit for bit the same."""
    n = x.shape[0]
    if not _state_predict(x, F, B, u, work):
        return STATUS_U_NONFINITE
    W = work[1]
    for i in range(n):
        a, b = blk[i, 0], blk[i, 1]
        fa = F[i, a]
        fb = F[i, b] if b >= 0 else 0.0
        for j in range(n):
            s = 0.0
            if fa != 0.0:
                s += fa * P[a, j]
            if fb != 0.0:
                s += fb * P[b, j]
            W[i, j] = s
    for i in range(n):
        a, b = blk[i, 0], blk[i, 1]
        fa = F[i, a]
        fb = F[i, b] if b >= 0 else 0.0
        for j in range(n):
            s = GQGt[i, j]
            if fa != 0.0:
                s += fa * W[j, a]
            if fb != 0.0:
                s += fb * W[j, b]
            P[i, j] = s
    for i in range(n):
        for j in range(i + 1, n):
            a = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = a
            P[j, i] = a
    return STATUS_OK


def block2_layout(matrices) -> np.ndarray | None:
    """``blk (n, 2)`` for :func:`kf_predict_block2` if the union of the non-zero patterns
    of ``matrices`` (each ``(n, n)``) splits the states into blocks of at most two
    (and :func:`kf_predict` would take its sparse branch for every one), else None."""
    mats = [np.asarray(F) for F in matrices]
    if not mats:
        return None
    n = mats[0].shape[0]
    pattern = np.zeros((n, n), bool)
    for F in mats:
        if 2 * np.count_nonzero(F) >= n * n:
            return None
        pattern |= F != 0
    pattern |= pattern.T
    blk = np.full((n, 2), -1, np.int64)
    for i in range(n):
        cols = sorted(set(np.flatnonzero(pattern[i]).tolist()) | {i})
        if len(cols) > 2:
            return None
        for c in cols:  # the partner's block must be the same pair
            if sorted(set(np.flatnonzero(pattern[c]).tolist()) | {c}) != cols:
                return None
        blk[i, :len(cols)] = cols
    return blk
