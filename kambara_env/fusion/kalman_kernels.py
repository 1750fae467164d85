"""The compiled Kalman measurement update of the fusion kernels, on one vehicle's state
record (:mod:`kambara_env.fusion.records`): the z, H, R, D that
:func:`kambara_env.fusion.update_kernels.compensate` left in it are fused through the
Cholesky factor of S on the touched columns only.

The update, with S = H P H' + R = L L':

    G = L^-1 H P,  w = L^-1 y,  NIS = w'w,  x <- x + G' w,  P <- P - G' G

(K = P H' S^-1 = G' L^-1, so K y = G' w and K H P = G' G). The Joseph form adds
E' K' with E = L G - H P, the residual of the gain equation (zero in exact
arithmetic), which is what makes it first-order insensitive to errors in K:
(I - K H) P (I - K H)' + K R K' = P - K H P + (K S - P H') K'. Only the columns where
G is non-zero are touched; the upper triangle is computed and mirrored, so P stays
exactly symmetric. The gate, the status codes and their order are those of
:func:`estimators.kernels.kf_update`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators import kernels as _k
from estimators.quantised import interval_innovation_rotated
from kambara_env.fusion.records import FASTMATH
from kambara_env.vehicle.dynamics import N_THRUST


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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
    for p in range(l):
        cnt = 0
        for c in range(n):
            if H[p, c] != 0.0:
                hnz[p, cnt] = c
                cnt += 1
        hcnt[p] = cnt
        for j in range(n):
            HP[p, j] = 0.0
        for e in range(cnt):
            c = hnz[p, e]
            h = H[p, c]
            for j in range(n):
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _cholesky(st, l):
    """L L' = S into the lower triangle of ``st.L``; False if S is not positive definite
    (the library's in-place factorisation, on a copy of S's lower triangle)."""
    L = st.L
    S = st.S
    for j in range(l):
        for i in range(j, l):
            L[i, j] = S[i, j]
    return _k._cholesky_lower(L, l)


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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
    nis = 0.0
    for p in range(l):
        s = y[p]
        for q in range(p):
            s -= L[p, q] * y[q]
        s /= L[p, p]
        y[p] = s
        nis += s * s
    for p in range(l):  # G = L^-1 (H P), row by row (contiguous in j)
        d = 1.0 / L[p, p]
        for j in range(n):
            G[p, j] = HP[p, j]
        for q in range(p):
            c = L[p, q]
            for j in range(n):
                G[p, j] -= c * G[q, j]
        for j in range(n):
            G[p, j] *= d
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _joseph_terms(st, l):
    """E = L G - H P into ``st.HP`` and K' = L^-T G into ``st.Kt``."""
    x = st.x
    L = st.L
    HP = st.HP
    G = st.G
    Kt = st.Kt
    n = x.shape[0]
    for p in range(l):  # E = L G - H P, in place of H P
        for j in range(n):
            HP[p, j] = -HP[p, j]
        for q in range(p + 1):
            c = L[p, q]
            for j in range(n):
                HP[p, j] += c * G[q, j]
    for p in range(l - 1, -1, -1):  # L' K' = G, backwards
        d = 1.0 / L[p, p]
        for j in range(n):
            Kt[p, j] = G[p, j]
        for q in range(p + 1, l):
            c = L[q, p]
            for j in range(n):
                Kt[p, j] -= c * Kt[q, j]
        for j in range(n):
            Kt[p, j] *= d


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _downdate(st, l, joseph):
    """P <- P - G' G (+ E' K' in the Joseph form) on the rows of the touched columns
    (``G[:, i] = 0`` leaves row and column i as they are), one pass per row: each upper
    entry is accumulated over the ``l`` rows of G in order and written to both halves,
    so P stays exactly symmetric. One and three rows (depth, the vector sensors) keep
    the row's coefficients in registers; the stores into P may alias G for all the
    compiler knows, so in the general loop it reloads them for every entry."""
    x = st.x
    cols = st.cols
    G = st.G
    P = st.P
    E = st.HP  # E = L G - H P, after _joseph_terms
    Kt = st.Kt
    n = x.shape[0]
    for a in range(cols[n]):
        i = cols[a]
        if l == 1:
            g0 = G[0, i]
            e0 = E[0, i] if joseph else 0.0
            for j in range(i, n):
                s = P[i, j] - g0 * G[0, j]
                if joseph:
                    s += e0 * Kt[0, j]
                P[i, j] = s
                P[j, i] = s
        elif l == 3:
            g0, g1, g2 = G[0, i], G[1, i], G[2, i]
            e0 = E[0, i] if joseph else 0.0
            e1 = E[1, i] if joseph else 0.0
            e2 = E[2, i] if joseph else 0.0
            for j in range(i, n):
                s = P[i, j] - g0 * G[0, j]
                if joseph:
                    s += e0 * Kt[0, j]
                s -= g1 * G[1, j]
                if joseph:
                    s += e1 * Kt[1, j]
                s -= g2 * G[2, j]
                if joseph:
                    s += e2 * Kt[2, j]
                P[i, j] = s
                P[j, i] = s
        else:
            for j in range(i, n):
                s = P[i, j]
                for p in range(l):
                    s -= G[p, i] * G[p, j]
                    if joseph:
                        s += E[p, i] * Kt[p, j]
                P[i, j] = s
                P[j, i] = s


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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
    corr = interval_innovation_rotated(st.y, st.S, st.R, qd, qv, l, qa, st.rot[0])
    if not _cholesky(st, l):
        return np.nan, _k.STATUS_S_NOT_PD
    return _whiten(st, l) + corr, _k.STATUS_OK


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def kalman_update(st, l, thrust, gate, joseph, qd, qv, qa):
    """The update of the module docstring on vehicle ``v``'s z, H, R, D (``l`` rows);
    returns (nis, status) with :func:`estimators.kernels.kf_update`'s codes (without its
    final health check)."""
    x = st.x
    cols = st.cols
    G = st.G
    y = st.y
    n = x.shape[0]
    nis, status = innovation_nis(st, l, thrust, qd, qv, qa)
    if status != _k.STATUS_OK:
        return nis, status
    if nis > gate:
        return nis, _k.STATUS_GATED
    m = cols[n]
    for e in range(m):
        j = cols[e]
        s = 0.0
        for p in range(l):
            s += G[p, j] * y[p]
        x[j] += s
    if joseph:
        _joseph_terms(st, l)
    _downdate(st, l, joseph)
    return nis, _k.STATUS_OK
