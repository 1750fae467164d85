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
"""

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

__all__ = [
    "kf_predict",
    "kf_update",
    "kf_health",
    "covariance_health",
    "kf_reset",
    "kf_predict_block2",
    "kf_update_unchecked",
    "kf_diag_ok",
    "block2_layout",
    "make_work",
    "STATUS_TEXT",
]


def make_work(n: int, l: int = 0) -> np.ndarray:
    """Allocate the ``(3, w, w)`` scratch buffer, ``w = max(n, l)``."""
    w = max(n, l)
    return np.zeros((3, w, w))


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
    for i in range(n):
        for j in range(n):
            W[i, j] = 0.0
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    W[i, j] += f * P[k, j]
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
        for i in range(n):
            for j in range(n):
                P[i, j] = GQGt[i, j]
            for k in range(n):
                f = F[i, k]
                if f != 0.0:
                    for j in range(n):
                        P[i, j] += f * Wt[k, j]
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


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def kf_diag_ok(P):
    """True if every diagonal entry of ``P`` is >= 0 (not NaN): the cheap part of
    :func:`kf_health`, for a caller that runs the full check later."""
    for i in range(P.shape[0]):
        if not P[i, i] >= 0.0:
            return False
    return True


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
    update was applied): for a caller that checks the covariance itself."""
    n = x.shape[0]
    l = z.shape[0]
    m = u.shape[0]
    for r in range(l):
        if not math.isfinite(z[r]):
            return np.nan, STATUS_Z_NONFINITE
    for j in range(m):
        if not math.isfinite(u[j]):
            return np.nan, STATUS_U_NONFINITE
    HP = work[0]  # (l, n) block: H P
    L = work[1]  # (l, l) block: Cholesky factor of S
    Kt = work[2]  # (l, n) block: K' = S^-1 H P
    for r in range(l):
        for j in range(n):
            HP[r, j] = 0.0
        for k in range(n):
            h = H[r, k]
            if h != 0.0:
                for j in range(n):
                    HP[r, j] += h * P[k, j]
    # S = (H P) H' + R, symmetrised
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
    # innovation y = z - H x - D u
    for r in range(l):
        s = z[r]
        for k in range(n):
            s -= H[r, k] * x[k]
        for j in range(m):
            s -= D[r, j] * u[j]
        y[r] = s
    for r in range(l):
        for c in range(r + 1):
            L[r, c] = S[r, c]
    if not _cholesky_lower(L, l):
        return np.nan, STATUS_S_NOT_PD
    # NIS = |L^-1 y|^2
    v = Kt[0]
    nis = 0.0
    for r in range(l):
        s = y[r]
        for p in range(r):
            s -= L[r, p] * v[p]
        s /= L[r, r]
        v[r] = s
        nis += s * s
    if nis > gate:
        return nis, STATUS_GATED
    # K' = S^-1 (H P): forward then backward substitution on the rows of HP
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
    # x <- x + K y
    for i in range(n):
        s = 0.0
        for r in range(l):
            s += K[i, r] * y[r]
        x[i] += s
    # W = (I - K H) P = P - K (H P)   (stored in work[1]; L is no longer needed)
    W = work[1]
    for i in range(n):
        for j in range(n):
            W[i, j] = P[i, j]
        for r in range(l):
            kr = K[i, r]
            if kr != 0.0:
                for j in range(n):
                    W[i, j] -= kr * HP[r, j]
    if joseph:
        # M = K R - W H'   (n, l), stored in work[2] (K' is no longer needed).
        # W H' = P H' - K H P H' = (H P)' - K (S - R) holds for any K, so
        # M = K S - (H P)': the residual of the gain equation K S = P H', which is what
        # makes the Joseph form first-order insensitive to errors in K.
        M = work[2]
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
        return nis, STATUS_OK
    else:
        for i in range(n):
            for j in range(n):
                P[i, j] = W[i, j]
    if symmetrize:
        for i in range(n):
            for j in range(i + 1, n):
                a = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = a
                P[j, i] = a
    return nis, STATUS_OK
