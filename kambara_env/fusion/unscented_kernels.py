"""The compiled UKF of :class:`~kambara_env.fusion.estimation.StateEstimator` (``ukf``):
one predict and one update on the records of :mod:`kambara_env.fusion.nonlinear`, with
the transition, measurement, health and bookkeeping pieces it shares with the EKF
(:mod:`kambara_env.fusion.nonlinear_kernels`).

What :class:`estimators.UnscentedKalmanFilter` does on the estimator's callables:
scaled sigma points from the library's :func:`estimators.kernels._cholesky_lower` of
(n + lambda) P, each propagated by RK4 (heading mean circular) or through h (angle
outputs' mean circular); P <- P - K S K' with K = Pxz S^-1, through the ``kf``'s
Cholesky factor and whitening of S (:mod:`kambara_env.fusion.kalman_kernels`).

Two exact shortcuts, both from L being lower triangular: the points of a bias column
(i >= 12) share the centre's vehicle states, so their RK4 is the centre's (the same
numbers), and so is their reading before the bias states are added.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators import kernels as _k
from estimators.angles import wrap_angle
from estimators.quantised import interval_innovation
from kambara_env.fusion.kalman_kernels import _cholesky, _whiten
from kambara_env.fusion.nonlinear_kernels import (
    add_bias_states,
    book,
    measured_state,
    predicted,
    sample_ok,
    settle,
    tested_only,
    thrust_ok,
    transition,
)
from kambara_env.fusion.records import REFCOUNTED_OPTIONS, TROUBLE, record_reset
from kambara_env.sensors import model_kernels as MK
from kambara_env.vehicle.dynamics import N_STATE, PSI


@numba.njit(**REFCOUNTED_OPTIONS)
def _sigma_points(tab, st):
    """The 2n + 1 scaled sigma points of N(x, P) into ``st.sig``: x, x + L[:, i],
    x - L[:, i] with L L' = (n + lambda) P; False if P is not finite or that has no
    Cholesky factor."""
    x, P, L, X = st.x, st.P, st.W, st.sig
    n = x.shape[0]
    scale = tab.ukf[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(P[i, j]):
                return False
        for j in range(i + 1):
            L[i, j] = scale * P[i, j]
    if not _k._cholesky_lower(L, n):
        return False
    for j in range(n):
        X[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            d = L[j, i] if j >= i else 0.0
            X[1 + i, j] = x[j] + d
            X[1 + n + i, j] = x[j] - d
    return True


@numba.njit(**REFCOUNTED_OPTIONS)
def _sigmas_or_reset(tab, st, step, checked):
    """Sigma points; a P without them is a reset (checked) or False (unchecked)."""
    if _sigma_points(tab, st):
        return True
    if not checked:
        return False
    record_reset(st, step, _k.STATUS_P_NOT_PSD)
    return _sigma_points(tab, st)


@numba.njit(**REFCOUNTED_OPTIONS)
def _weighted_mean(W, pts, count, j, angle, out):
    """out[j] = sum_s W_s pts[s, j], or the circular mean atan2(sum W sin, sum W cos)."""
    if angle:
        sn = cs = 0.0
        for s in range(count):
            sn += W[s] * math.sin(pts[s, j])
            cs += W[s] * math.cos(pts[s, j])
        out[j] = math.atan2(sn, cs)
    else:
        m = 0.0
        for s in range(count):
            m += W[s] * pts[s, j]
        out[j] = m


@numba.njit(**REFCOUNTED_OPTIONS)
def _weighted_outer(Wc, X, ns, n, P):
    """P[:n, :n] += sum_s Wc_s X[s]' X[s], the upper triangle mirrored. Whole rows (the
    lower half is overwritten by the mirror): a fixed-length inner loop along contiguous
    memory takes under half the time of the triangle's."""
    for s in range(ns):
        w = Wc[s]
        for i in range(n):
            a = X[s, i] * w
            for j in range(n):
                P[i, j] += a * X[s, j]
    for i in range(n):
        for j in range(i + 1, n):
            P[j, i] = P[i, j]


@numba.njit(**REFCOUNTED_OPTIONS)
def ukf_predict(tab, st, k, h, thrust, checked):
    """UnscentedKalmanFilter.predict over ``h`` (grid index ``k``); False as
    :func:`~kambara_env.fusion.nonlinear_kernels.ekf_predict`."""
    x, P, X, Wm, Wc = st.x, st.P, st.sig, tab.wm, tab.wc
    n = x.shape[0]
    ns = 2 * n + 1
    if not thrust_ok(thrust):
        return False
    for i in range(n):
        st.xgood[i] = x[i]
    if not _sigmas_or_reset(tab, st, 0, checked):
        return False
    transition(tab, st, X[0], h, k, thrust)
    for s in range(1, ns):
        if (s - 1) % n >= N_STATE:  # a bias column: the centre's RK4 (module docstring)
            for j in range(N_STATE):
                X[s, j] = X[0, j]
            for j in range(N_STATE, n):
                X[s, j] *= tab.ftab[k, j, j]
        else:
            transition(tab, st, X[s], h, k, thrust)
    for j in range(n):
        _weighted_mean(Wm, X, ns, j, j == PSI, x)
    for s in range(ns):  # residuals, heading wrapped
        for j in range(n):
            X[s, j] -= x[j]
        X[s, PSI] = wrap_angle(X[s, PSI])
    Q = tab.qtab[k]
    for i in range(n):
        for j in range(n):
            P[i, j] = Q[i, j]
    _weighted_outer(Wc, X, ns, n, P)
    return settle(st, 0, _k.STATUS_OK, checked, True) == _k.STATUS_OK


@numba.njit(**REFCOUNTED_OPTIONS)
def _readings(tab, st, i, thrust):
    """Z[s] = h(X[s]) into ``st.sigz`` for every sigma point; the centre and the points
    of a bias column take the centre's reading (in ``st.zp``) plus their bias states
    (module docstring)."""
    X, Z = st.sig, st.sigz
    n, l = st.x.shape[0], tab.dims[i]
    MK.measurement(tab.typ[i], tab.sp[i], tab.fbias[i], tab.angle[i], l,
                   measured_state(tab, st, i, X[0]), thrust, tab.c, st.mw, st.zp)
    for s in range(2 * n + 1):
        if s == 0 or (s - 1) % n >= N_STATE:
            for p in range(l):
                Z[s, p] = st.zp[p]
            add_bias_states(tab, i, X[s], Z[s])
        else:
            predicted(tab, st, i, X[s], thrust, Z[s])


@numba.njit(**REFCOUNTED_OPTIONS)
def _ukf_moments(tab, st, i, thrust):
    """Z = h(X) into ``st.sigz``, its mean (``st.zp``), S (into st.S, symmetrised, plus
    R) and Pxz' (into st.HP, where the ``kf``'s whitening reads H P); sigma-point
    residuals overwrite st.sig and st.sigz."""
    x, X, Z, zp, Wm, Wc = st.x, st.sig, st.sigz, st.zp, tab.wm, tab.wc
    n, l = x.shape[0], tab.dims[i]
    ns = 2 * n + 1
    ang = tab.angle[i]
    _readings(tab, st, i, thrust)
    for p in range(l):
        _weighted_mean(Wm, Z, ns, p, ang[p] != 0, zp)
    for s in range(ns):
        for p in range(l):
            d = Z[s, p] - zp[p]
            Z[s, p] = wrap_angle(d) if ang[p] != 0 else d
        for j in range(n):
            X[s, j] -= x[j]
        X[s, PSI] = wrap_angle(X[s, PSI])
    for p in range(l):
        for q in range(p, l):
            v = 0.0
            for s in range(ns):
                v += (Z[s, p] * Wc[s]) * Z[s, q]
            v += tab.rbase[i, p, q]
            st.S[p, q] = v
            st.S[q, p] = v
        for j in range(n):
            st.HP[p, j] = 0.0
    for s in range(ns):  # Pxz' row by row (contiguous in j)
        for p in range(l):
            a = Z[s, p] * Wc[s]
            for j in range(n):
                st.HP[p, j] += a * X[s, j]


@numba.njit(**REFCOUNTED_OPTIONS)
def _not_pd(st, i, l, r, checked):
    """The update of a sample whose S has no Cholesky factor."""
    if not checked:
        return TROUBLE
    if st.iso[i] != 0:
        return tested_only(st, r, np.nan)
    book(st, l, np.nan, _k.STATUS_S_NOT_PD, r)
    settle(st, 1, _k.STATUS_S_NOT_PD, checked, False)
    return _k.STATUS_S_NOT_PD


@numba.njit(**REFCOUNTED_OPTIONS)
def ukf_update(tab, st, i, values, r, thrust, checked):
    """UnscentedKalmanFilter.update of sample row ``r`` of sensor ``i``:
    S = L L', G = L^-1 Pxz', w = L^-1 y, NIS = w'w, x <- x + G' w, P <- P - G' G
    (= P - K S K' with K = Pxz S^-1); a status of :func:`update_kernels.update`."""
    x, P, G, y, zp = st.x, st.P, st.G, st.y, st.zp
    n, l = x.shape[0], tab.dims[i]
    if not sample_ok(tab, i, values, r):
        return _k.STATUS_Z_NONFINITE
    if not thrust_ok(thrust):
        return _k.STATUS_U_NONFINITE
    for c in range(n):
        st.xgood[c] = x[c]
    if not _sigmas_or_reset(tab, st, 1, checked):
        return TROUBLE
    _ukf_moments(tab, st, i, thrust)
    for p in range(l):
        d = values[r, p] - zp[p]
        y[p] = wrap_angle(d) if tab.angle[i, p] != 0 else d
    corr = interval_innovation(y, st.S, tab.rbase[i], tab.qd[i], tab.qv[i], l)
    if not _cholesky(st, l):
        return _not_pd(st, i, l, r, checked)
    nis = _whiten(st, l) + corr  # w = L^-1 y in y, G = L^-1 Pxz'
    if st.iso[i] != 0:
        return tested_only(st, r, nis)
    if nis > st.gates[l]:
        book(st, l, nis, _k.STATUS_GATED, r)
        return _k.STATUS_GATED
    for j in range(n):
        v = 0.0
        for p in range(l):
            v += G[p, j] * y[p]
        x[j] += v
    for p in range(l):  # P -= G' G, whole rows (as _weighted_outer), upper one mirrored
        for a in range(n):
            g = G[p, a]
            for b in range(n):
                P[a, b] -= g * G[p, b]
    for a in range(n):
        for b in range(a + 1, n):
            P[b, a] = P[a, b]
    book(st, l, nis, _k.STATUS_OK, r)
    if settle(st, 1, _k.STATUS_OK, checked, False) == TROUBLE:
        return TROUBLE
    return _k.STATUS_OK
