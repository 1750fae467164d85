"""The compiled ``kf`` measurement update of one sample (:func:`update`): the sample is
brought into the linear model's frame with the estimated attitude (the method of
:meth:`StateEstimator._kf_update <kambara_env.fusion.estimation.StateEstimator._kf_update>`),
then fused through the Cholesky factor of S on the touched columns only
(:func:`kalman_update`). The records are those of :mod:`kambara_env.fusion.kernels`.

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
from estimators.angles import wrap_angle
from kambara_env.fusion.linear_kf import body_thrust_gain
from kambara_env.fusion.records import (
    C_G,
    C_INV_MASS,
    FLAG_JOSEPH,
    NIS_LAST,
    NIS_SUM,
    O_DOF,
    O_GATED,
    O_STEPS,
    O_UPDATES,
    TROUBLE,
    checked_status,
    record_reset,
    refresh_rotation,
)
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, RATES


@numba.njit(cache=True)
def _load(tab, st, v, i, values, r):
    """z = sample - believed bias; H, R from the tables; D = 0."""
    dims = tab.dims
    fbias = tab.fbias
    hbase = tab.hbase
    rbase = tab.rbase
    x = st.x
    z = st.z
    H = st.H
    R = st.R
    D = st.D
    n = x.shape[1]
    for p in range(dims[i]):
        z[v, p] = values[r, p] - fbias[i, p]
        for c in range(n):
            H[v, p, c] = hbase[i, p, c]
        for c in range(dims[i]):
            R[v, p, c] = rbase[i, p, c]
        for c in range(N_THRUST):
            D[v, p, c] = 0.0


@numba.njit(cache=True)
def _depth(tab, st, v, i):
    """Depth port at r: z + (R r)_z, linearised in the angles (skipped for r = 0)."""
    mount = tab.mount
    s_rot = st.rot
    H = st.H
    x = st.x
    z = st.z
    r0, r1, r2 = mount[i, 0], mount[i, 1], mount[i, 2]
    if r0 == 0.0 and r1 == 0.0 and r2 == 0.0:
        return
    refresh_rotation(st, v)
    rot = s_rot
    cx = 0.0
    for q in range(3):
        cq = rot[v, q + 1, 2, 0] * r0 + rot[v, q + 1, 2, 1] * r1 + rot[v, q + 1, 2, 2] * r2
        H[v, 0, 6 + 2 * q] += cq
        cx += cq * x[v, 6 + 2 * q]
    z[v, 0] += cx - (rot[v, 0, 2, 0] * r0 + rot[v, 0, 2, 1] * r1 + rot[v, 0, 2, 2] * r2)


@numba.njit(cache=True)
def _body_vector(tab, st, v, i, a, thrust):
    """The body-frame vector b of a vector sensor at output ``a``: accelerometer
    f - alpha x r - w x (w x r) (alpha from the filter's model; D gets the thrust rows),
    DVL v_b - w x r."""
    mount = tab.mount
    typ = tab.typ
    aang = tab.aang
    bang = tab.bang
    consts = tab.consts
    x = st.x
    s_z = st.z
    D = st.D
    rot = st.rot
    r0, r1, r2 = mount[i, 0], mount[i, 1], mount[i, 2]
    wx, wy, wz = x[v, RATES[0]], x[v, RATES[1]], x[v, RATES[2]]
    z = s_z
    if typ[i] == SK.T_DVL:
        return (z[v, 0] - (wy * r2 - wz * r1), z[v, 1] - (wz * r0 - wx * r2),
                z[v, 2] - (wx * r1 - wy * r0))
    al0 = al1 = al2 = 0.0
    for j in range(N_STATE):
        al0 += aang[0, j] * x[v, j]
        al1 += aang[1, j] * x[v, j]
        al2 += aang[2, j] * x[v, j]
    for j in range(N_THRUST):
        al0 += bang[0, j] * thrust[j]
        al1 += bang[1, j] * thrust[j]
        al2 += bang[2, j] * thrust[j]
    cx, cy, cz = wy * r2 - wz * r1, wz * r0 - wx * r2, wx * r1 - wy * r0  # w x r
    inv_m = consts[C_INV_MASS]
    for q in range(3):
        for j in range(N_THRUST):
            D[v, a + q, j] = body_thrust_gain(rot[v, 0, q, 0], rot[v, 0, q, 2], j,
                                                 inv_m)
    return (z[v, a] - (al1 * r2 - al2 * r1) - (wy * cz - wz * cy),
            z[v, a + 1] - (al2 * r0 - al0 * r2) - (wz * cx - wx * cz),
            z[v, a + 2] - (al0 * r1 - al1 * r0) - (wx * cy - wy * cx))


@numba.njit(cache=True)
def _rotate_noise(tab, st, v, i, a):
    """R_sub <- R_hat R_sub R_hat' for the three rotated outputs."""
    rbase = tab.rbase
    s_rot = st.rot
    W = st.W
    R = st.R
    rot, T = s_rot, W  # W[v, 2] is free scratch here
    for p in range(3):
        for q in range(3):
            s = 0.0
            for j in range(3):
                s += rot[v, 0, p, j] * rbase[i, a + j, a + q]
            T[v, 2, 3 * p + q] = s
    for p in range(3):
        for q in range(3):
            s = 0.0
            for j in range(3):
                s += T[v, 2, 3 * p + j] * rot[v, 0, q, j]
            R[v, a + p, a + q] = s


@numba.njit(cache=True)
def _vector(tab, st, v, i, thrust):
    """Accelerometer, MotionPak accelerations, DVL, USBL: y = R_hat b (+ g), USBL z - R_hat r,
    with the attitude error through the partials M[:, q] = dR/d(angle_q) b."""
    typ = tab.typ
    mount = tab.mount
    consts = tab.consts
    nb = tab.nb
    bch = tab.bch
    bcol = tab.bcol
    s_rot = st.rot
    W = st.W
    z = st.z
    H = st.H
    x = st.x
    t = typ[i]
    a = 3 if t == SK.T_MOTIONPAK else 0
    rot = s_rot
    if t == SK.T_USBL:
        b0, b1, b2 = mount[i, 0], mount[i, 1], mount[i, 2]
        sign = 1.0
    else:
        b0, b1, b2 = _body_vector(tab, st, v, i, a, thrust)
        sign = -1.0
    cpl = W  # W[v, 1, 3 p + q] = (dR/d(angle_q) b)_p
    for q in range(3):
        for p in range(3):
            cpl[v, 1, 3 * p + q] = (rot[v, q + 1, p, 0] * b0 + rot[v, q + 1, p, 1] * b1
                                    + rot[v, q + 1, p, 2] * b2)
    if t == SK.T_USBL:
        for p in range(3):
            z[v, p] -= rot[v, 0, p, 0] * b0 + rot[v, 0, p, 1] * b1 + rot[v, 0, p, 2] * b2
    else:
        g = consts[C_G] if t != SK.T_DVL else 0.0
        for p in range(3):
            z[v, a + p] = (rot[v, 0, p, 0] * b0 + rot[v, 0, p, 1] * b1
                              + rot[v, 0, p, 2] * b2) + (g if p == 2 else 0.0)
        _rotate_noise(tab, st, v, i, a)
    for p in range(3):
        cx = 0.0
        for q in range(3):
            H[v, a + p, 6 + 2 * q] += sign * cpl[v, 1, 3 * p + q]
            cx += cpl[v, 1, 3 * p + q] * x[v, 6 + 2 * q]
        z[v, a + p] += sign * cx
    if t != SK.T_USBL:  # a body-frame drift reaches the compensated sample as R_hat b
        for c in range(nb[i]):
            ch = bch[i, c]
            if a <= ch < a + 3:
                for p in range(3):
                    H[v, a + p, bcol[i, c]] = rot[v, 0, p, ch - a]


@numba.njit(cache=True)
def compensate(tab, st, v, i, values, r, thrust):
    """z, H, R, D of sample row ``r`` of sensor ``i`` in the linear model's frame."""
    typ = tab.typ
    z = st.z
    x = st.x
    _load(tab, st, v, i, values, r)
    t = typ[i]
    if t == SK.T_TCM2 or t == SK.T_DGS3:  # angles: innovation wrapped around the estimate
        for j in range(3):
            idx = 6 + 2 * j
            z[v, j] = x[v, idx] + wrap_angle(z[v, j] - x[v, idx])
    elif t == SK.T_DEPTH:
        _depth(tab, st, v, i)
    else:
        refresh_rotation(st, v)
        _vector(tab, st, v, i, thrust)


@numba.njit(cache=True)
def _innovation(st, v, l, thrust):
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
    n = x.shape[1]
    for p in range(l):
        cnt = 0
        for c in range(n):
            if H[v, p, c] != 0.0:
                hnz[v, p, cnt] = c
                cnt += 1
        hcnt[v, p] = cnt
        for j in range(n):
            HP[v, p, j] = 0.0
        for e in range(cnt):
            c = hnz[v, p, e]
            h = H[v, p, c]
            for j in range(n):
                HP[v, p, j] += h * P[v, c, j]
    for p in range(l):
        for q in range(p, l):
            s = 0.0
            for c in range(n):
                s += HP[v, p, c] * H[v, q, c]
            s += 0.5 * (R[v, p, q] + R[v, q, p])
            S[v, p, q] = s
            S[v, q, p] = s
        s = z[v, p]
        for c in range(n):
            s -= H[v, p, c] * x[v, c]
        for j in range(N_THRUST):
            s -= D[v, p, j] * thrust[j]
        y[v, p] = s


@numba.njit(cache=True)
def _cholesky(st, v, l):
    """L L' = S into the lower triangle of ``st.L[v]``; False if S is not positive definite."""
    s_L = st.L
    S = st.S
    L = s_L
    for j in range(l):
        s = S[v, j, j]
        for p in range(j):
            s -= L[v, j, p] * L[v, j, p]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[v, j, j] = d
        for i in range(j + 1, l):
            t = S[v, i, j]
            for p in range(j):
                t -= L[v, i, p] * L[v, j, p]
            L[v, i, j] = t / d
    return True


@numba.njit(cache=True)
def _whiten(st, v, l):
    """y <- w = L^-1 y (returns NIS = w'w) and G = L^-1 H P; the columns where G is not
    zero into ``st.cols[v]`` (count last)."""
    x = st.x
    s_L = st.L
    y = st.y
    HP = st.HP
    G = st.G
    cols = st.cols
    n = x.shape[1]
    L = s_L
    nis = 0.0
    for p in range(l):
        s = y[v, p]
        for q in range(p):
            s -= L[v, p, q] * y[v, q]
        s /= L[v, p, p]
        y[v, p] = s
        nis += s * s
    m = 0
    for j in range(n):
        nz = False
        for p in range(l):
            s = HP[v, p, j]
            for q in range(p):
                s -= L[v, p, q] * G[v, q, j]
            s /= L[v, p, p]
            G[v, p, j] = s
            if s != 0.0:
                nz = True
        if nz:
            cols[v, m] = j
            m += 1
    cols[v, n] = m
    return nis


@numba.njit(cache=True)
def _joseph_terms(st, v, l):
    """E = L G - H P into ``st.HP`` and K' = L^-T G into ``st.Kt`` on the touched columns."""
    x = st.x
    s_L = st.L
    cols = st.cols
    HP = st.HP
    G = st.G
    Kt = st.Kt
    n = x.shape[1]
    L = s_L
    for e in range(cols[v, n]):
        j = cols[v, e]
        for p in range(l):
            s = -HP[v, p, j]
            for q in range(p + 1):
                s += L[v, p, q] * G[v, q, j]
            HP[v, p, j] = s
        for p in range(l - 1, -1, -1):
            s = G[v, p, j]
            for q in range(p + 1, l):
                s -= L[v, q, p] * Kt[v, q, j]
            Kt[v, p, j] = s / L[v, p, p]


@numba.njit(cache=True)
def kalman_update(st, v, l, thrust, gate, joseph):
    """The update of the module docstring on vehicle ``v``'s z, H, R, D (``l`` rows);
    returns (nis, status) with :func:`estimators.kernels.kf_update`'s codes (without its
    final health check)."""
    x = st.x
    z = st.z
    cols = st.cols
    G = st.G
    y = st.y
    P = st.P
    HP = st.HP
    Kt = st.Kt
    n = x.shape[1]
    for p in range(l):
        if not math.isfinite(z[v, p]):
            return np.nan, _k.STATUS_Z_NONFINITE
    for j in range(N_THRUST):
        if not math.isfinite(thrust[j]):
            return np.nan, _k.STATUS_U_NONFINITE
    _innovation(st, v, l, thrust)
    if not _cholesky(st, v, l):
        return np.nan, _k.STATUS_S_NOT_PD
    nis = _whiten(st, v, l)
    if nis > gate:
        return nis, _k.STATUS_GATED
    m = cols[v, n]
    for e in range(m):
        j = cols[v, e]
        s = 0.0
        for p in range(l):
            s += G[v, p, j] * y[v, p]
        x[v, j] += s
    if joseph:
        _joseph_terms(st, v, l)
    for a in range(m):
        i = cols[v, a]
        for b in range(a, m):
            j = cols[v, b]
            s = P[v, i, j]
            for p in range(l):
                s -= G[v, p, i] * G[v, p, j]
            if joseph:
                for p in range(l):
                    s += HP[v, p, i] * Kt[v, p, j]
            P[v, i, j] = s
            P[v, j, i] = s
    return nis, _k.STATUS_OK


@numba.njit(cache=True)
def update(tab, st, v, i, values, r, thrust, checked):
    """StateEstimator.update (kf) of sample row ``r`` of sensor ``i``: the kf_update
    status, or (unchecked) ``TROUBLE`` where the checked update could differ."""
    dims = tab.dims
    x = st.x
    xgood = st.xgood
    gates = st.gates
    flags = st.flags
    s_out = st.out
    s_nis = st.nis
    l = dims[i]
    compensate(tab, st, v, i, values, r, thrust)
    for c in range(x.shape[1]):
        xgood[v, c] = x[v, c]
    nis, status = kalman_update(st, v, l, thrust, gates[v, l], flags[v, FLAG_JOSEPH] != 0)
    if status == _k.STATUS_OK:
        status = checked_status(st, v, checked)
    elif status != _k.STATUS_GATED and not checked:
        status = TROUBLE
    if status == TROUBLE:
        return TROUBLE
    out = s_out
    out[v, O_STEPS] += 1
    s_nis[v, NIS_LAST] = nis
    if status == _k.STATUS_OK:
        if math.isfinite(nis):
            s_nis[v, NIS_SUM] += nis
            out[v, O_DOF] += l
            out[v, O_UPDATES] += 1
    elif status == _k.STATUS_GATED:
        out[v, O_GATED] += 1
    elif status == _k.STATUS_Z_NONFINITE or status == _k.STATUS_U_NONFINITE:
        out[v, O_STEPS] -= 1
    else:
        record_reset(st, v, 1, status)
    return status
