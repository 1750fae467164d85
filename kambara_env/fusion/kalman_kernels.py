"""The compiled Kalman measurement update of the fusion kernels, on one vehicle's state
record (:mod:`kambara_env.fusion.records`): the z, H, R, D that
:func:`kambara_env.fusion.update_kernels.compensate` left in it are fused through the
Cholesky factor of S on the touched columns only.

The update, with S = H P H' + R = L L':

    G = L^-1 H P,  w = L^-1 y,  NIS = w'w,  x <- x + G' w,  P <- P - G' G

(K = P H' S^-1 = G' L^-1, so K y = G' w and K H P = G' G in exact arithmetic). The
Joseph form (I - K H) P (I - K H)' + K R K' = P - K H P - P H' K' + K S K' of the gain
K = G' L^-1 as computed is first-order insensitive to the errors in G. With
E = L G - H P (the residual of the gain equation, zero in exact arithmetic) and
F = L^-1 E, K H P = G' (G - F) and K S K' = G' G, so it equals

    P - G' G + G' F + F' G = P - G~' G~ + F' F,   G~ = G - F

exactly: the simple downdate with the corrected G~, plus the second-order F' F. Only
the rows where G is non-zero are touched, each along the whole row, in an order that
keeps P exactly symmetric (:func:`_downdate`). The gate, the status codes and their
order are those of :func:`estimators.kernels.kf_update`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators import kernels as _k
from estimators.quantised import interval_innovation_rotated
from kambara_env.fusion.records import (
    KERNEL_OPTIONS,
    REFCOUNTED_OPTIONS,
    bounded_index,
    row_bound,
    row_count,
)
from kambara_env.vehicle.dynamics import N_THRUST


@numba.njit(**KERNEL_OPTIONS)
def _innovation(st, l, thrust):
    """Nonzeros of H's rows, H P (over them), S = H P H' + R (symmetrised) and
    y = z - H x - D u. S and y sum over every column, as ``kf_update`` does, so that a
    non-finite entry of P or x reaches them the same way."""
    x = st.x
    H = st.H
    hnz = st.hnz
    hcnt = st.hcnt
    HP = st.HP
    P = st.P
    R = st.R
    S = st.S
    z = st.z
    D = st.D
    y = st.y
    n = x.shape[0]
    nr = row_count(st)  # = n, for the row loops (records.row_count)
    l = row_bound(l, HP)
    for p in range(l):
        cnt = 0
        for c in range(n):
            if H[p, c] != 0.0:
                hnz[p, cnt] = c
                cnt += 1
        hcnt[p] = cnt
        for j in range(nr):
            HP[p, j] = 0.0
        for e in range(cnt):
            c = bounded_index(hnz[p, e], n)
            h = H[p, c]
            for j in range(nr):
                HP[p, j] += h * P[c, j]
    for p in range(l):
        for q in range(p, l):
            s = 0.0
            for c in range(n):
                s += HP[p, c] * H[q, c]
            s += 0.5 * (R[p, q] + R[q, p])
            S[p, q] = s
            S[q, p] = s
        s = z[p]
        for c in range(n):
            s -= H[p, c] * x[c]
        for j in range(N_THRUST):
            s -= D[p, j] * thrust[j]
        y[p] = s


@numba.njit(**KERNEL_OPTIONS)
def _cholesky(st, l):
    """L L' = S into the lower triangle of ``st.L``; False if S is not positive definite
    (the library's in-place factorisation, on a copy of S's lower triangle)."""
    L = st.L
    S = st.S
    for j in range(l):
        for i in range(j, l):
            L[i, j] = S[i, j]
    return _k._cholesky_lower(L, l)


@numba.njit(**KERNEL_OPTIONS)
def _solve_lower_rows(L, A, l, nr):
    """A <- L^-1 A for the first ``l`` rows of A (``nr`` columns), row by row: each row
    is combined from whole earlier rows, so every loop runs along a row."""
    l = row_bound(l, A)
    nr = min(nr, A.shape[1])
    for p in range(l):
        d = 1.0 / L[p, p]
        for q in range(p):
            c = L[p, q]
            for j in range(nr):
                A[p, j] -= c * A[q, j]
        for j in range(nr):
            A[p, j] *= d


@numba.njit(**KERNEL_OPTIONS)
def _whiten(st, l):
    """y <- w = L^-1 y (returns NIS = w'w) and G = L^-1 H P; the columns where G is not
    zero into ``st.cols`` (count last)."""
    x = st.x
    L = st.L
    y = st.y
    HP = st.HP
    G = st.G
    cols = st.cols
    n = x.shape[0]
    nr = row_count(st)  # = n, for the row loops (records.row_count)
    nis = _k.whitened_nis(L, y, y, l)
    for p in range(row_bound(l, G)):
        for j in range(nr):
            G[p, j] = HP[p, j]
    _solve_lower_rows(L, G, l, nr)
    m = 0
    for j in range(n):
        nz = False
        for p in range(l):
            if G[p, j] != 0.0:
                nz = True
        if nz:
            cols[m] = j
            m += 1
    cols[n] = m
    return nis


@numba.njit(**KERNEL_OPTIONS)
def _joseph_terms(st, l):
    """The Joseph form's F = L^-1 E (E = L G - H P) into ``st.HP`` (H P is not needed
    after it) and G~ = G - F into ``st.G`` (the module docstring)."""
    L = st.L
    E = st.HP
    G = st.G
    nr = row_count(st)  # = n, for the row loops (records.row_count)
    l = row_bound(l, G)
    for p in range(l):  # E = L G - H P, in place of H P
        for j in range(nr):
            E[p, j] = -E[p, j]
        for q in range(p + 1):
            c = L[p, q]
            for j in range(nr):
                E[p, j] += c * G[q, j]
    _solve_lower_rows(L, E, l, nr)
    for p in range(l):
        for j in range(nr):
            G[p, j] -= E[p, j]


@numba.njit(**KERNEL_OPTIONS)
def _downdate(st, l, joseph):
    """P <- P - G' G, or in the Joseph form P - G~' G~ + F' F (:func:`_joseph_terms`),
    on the rows of the touched columns (``G[:, i] = 0`` leaves row and column i as they
    are), each row whole. Entry (i, j) is accumulated over the ``l`` rows of G in order
    as ``(s - G[p, i] G[p, j]) + F[p, i] F[p, j]``, the same bits as entry (j, i)
    (products and sums of two commute), so a symmetric P stays exactly symmetric with
    no mirroring. With one or three rows of G (depth, the vector sensors) the row of P
    is updated in registers; otherwise once per row of G, in the same order."""
    x = st.x
    cols = st.cols
    G = st.G
    P = st.P
    F = st.HP  # F = L^-1 E, after _joseph_terms
    n = x.shape[0]
    nr = row_count(st)  # = n, for the row loops (records.row_count)
    l = row_bound(l, G)
    for a in range(cols[n]):
        i = bounded_index(cols[a], n)
        if l == 1:
            g0 = G[0, i]
            if joseph:
                f0 = F[0, i]
                for j in range(nr):
                    P[i, j] = (P[i, j] - g0 * G[0, j]) + f0 * F[0, j]
            else:
                for j in range(nr):
                    P[i, j] = P[i, j] - g0 * G[0, j]
        elif l == 3:
            g0, g1, g2 = G[0, i], G[1, i], G[2, i]
            if joseph:
                f0, f1, f2 = F[0, i], F[1, i], F[2, i]
                for j in range(nr):
                    s = (P[i, j] - g0 * G[0, j]) + f0 * F[0, j]
                    s = (s - g1 * G[1, j]) + f1 * F[1, j]
                    P[i, j] = (s - g2 * G[2, j]) + f2 * F[2, j]
            else:
                for j in range(nr):
                    P[i, j] = ((P[i, j] - g0 * G[0, j]) - g1 * G[1, j]) - g2 * G[2, j]
        else:
            for p in range(l):
                g = G[p, i]
                f = F[p, i] if joseph else 0.0
                if joseph:
                    for j in range(nr):
                        P[i, j] = (P[i, j] - g * G[p, j]) + f * F[p, j]
                else:
                    for j in range(nr):
                        P[i, j] = P[i, j] - g * G[p, j]


@numba.njit(**REFCOUNTED_OPTIONS)
def _interval(st, l, qd, qv, qa):
    """:func:`~estimators.quantised.interval_innovation_rotated` on the loaded y, S, R,
    with reference counting (it allocates its scratch:
    :data:`~kambara_env.fusion.records.REFCOUNTED_OPTIONS`)."""
    return interval_innovation_rotated(st.y, st.S, st.R, qd, qv, l, qa, st.rot[0])


@numba.njit(**KERNEL_OPTIONS)
def innovation_nis(st, l, thrust, qd, qv, qa):
    """y, S, its Cholesky factor, w and G of the loaded z, H, R, D (``l`` rows), nothing
    fused: (nis, status) with :func:`estimators.kernels.kf_update`'s codes (the test of
    an isolated sensor, and the first half of :func:`kalman_update`). The rows with
    ``qd > 0`` are read with the interval model
    (:func:`estimators.quantised.interval_innovation_rotated`; ``qv`` their noise
    variance; rows ``qa..qa+2`` read R_hat b, ``st.rot[0]``, if ``qa >= 0``)."""
    z = st.z
    for p in range(l):
        if not math.isfinite(z[p]):
            return np.nan, _k.STATUS_Z_NONFINITE
    for j in range(N_THRUST):
        if not math.isfinite(thrust[j]):
            return np.nan, _k.STATUS_U_NONFINITE
    _innovation(st, l, thrust)
    interval = qa >= 0  # the interval model changes nothing without a quantised row
    for p in range(l):
        if qd[p] > 0.0:
            interval = True
    corr = _interval(st, l, qd, qv, qa) if interval else 0.0
    if not _cholesky(st, l):
        return np.nan, _k.STATUS_S_NOT_PD
    return _whiten(st, l) + corr, _k.STATUS_OK


@numba.njit(**KERNEL_OPTIONS)
def kalman_update(st, l, thrust, gate, joseph, qd, qv, qa):
    """The update of the module docstring on vehicle ``v``'s z, H, R, D (``l`` rows);
    returns (nis, status) with :func:`estimators.kernels.kf_update`'s codes (without its
    final health check)."""
    x = st.x
    G = st.G
    y = st.y
    nr = row_count(st)  # = n, for the row loops (records.row_count)
    nis, status = innovation_nis(st, l, thrust, qd, qv, qa)
    if status != _k.STATUS_OK:
        return nis, status
    if nis > gate:
        return nis, _k.STATUS_GATED
    dx = st.W  # dx = G' w into the free scratch row W[0], then x += dx
    for j in range(nr):
        dx[0, j] = 0.0
    for p in range(row_bound(l, G)):
        w = y[p]
        for j in range(nr):
            dx[0, j] += G[p, j] * w
    for j in range(nr):
        x[j] += dx[0, j]
    if joseph:
        _joseph_terms(st, l)
    _downdate(st, l, joseph)
    return nis, _k.STATUS_OK
