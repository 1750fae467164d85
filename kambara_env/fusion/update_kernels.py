"""The compiled ``kf`` measurement update of one sample (:func:`update`): the sample is
brought into the linear model's frame with the estimated attitude (:func:`compensate`,
the method of
:meth:`StateEstimator._kf_update <kambara_env.fusion.estimation.StateEstimator._kf_update>`),
then fused through the Cholesky factor of S on the touched columns only
(:func:`kambara_env.fusion.kalman_kernels.kalman_update`). The records are those of
:mod:`kambara_env.fusion.records`.
"""

from __future__ import annotations

import math

import numba

from estimators import kernels as _k
from estimators.angles import wrap_angle
from kambara_env.fusion.health import S_FUSED, S_REJECTED
from kambara_env.fusion.kalman_kernels import innovation_nis, kalman_update
from kambara_env.fusion.linear_kf import add_lever_arm, body_thrust_gain
from kambara_env.fusion.records import (
    C_G,
    C_INV_MASS,
    FLAG_JOSEPH,
    KERNEL_OPTIONS,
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


@numba.njit(**KERNEL_OPTIONS)
def _load(tab, st, i, values, r):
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
    n = x.shape[0]
    for p in range(dims[i]):
        z[p] = values[r, p] - fbias[i, p]
        for c in range(n):
            H[p, c] = hbase[i, p, c]
        for c in range(dims[i]):
            R[p, c] = rbase[i, p, c]
        for c in range(N_THRUST):
            D[p, c] = 0.0


@numba.njit(**KERNEL_OPTIONS)
def _depth(tab, st, i):
    """Depth port at r: z + (R r)_z, linearised in the angles (skipped for r = 0)."""
    mount = tab.mount
    rot = st.rot
    H = st.H
    x = st.x
    z = st.z
    r0, r1, r2 = mount[i, 0], mount[i, 1], mount[i, 2]
    if r0 == 0.0 and r1 == 0.0 and r2 == 0.0:
        return
    refresh_rotation(st)
    cx = 0.0
    for q in range(3):
        cq = rot[q + 1, 2, 0] * r0 + rot[q + 1, 2, 1] * r1 + rot[q + 1, 2, 2] * r2
        H[0, 6 + 2 * q] += cq
        cx += cq * x[6 + 2 * q]
    z[0] += cx - (rot[0, 2, 0] * r0 + rot[0, 2, 1] * r1 + rot[0, 2, 2] * r2)


@numba.njit(**KERNEL_OPTIONS)
def _body_vector(tab, st, i, a, thrust):
    """The body-frame vector b of a vector sensor at output ``a``: accelerometer
    f - alpha x r - w x (w x r) (alpha from the filter's model; D gets the thrust rows),
    DVL v_b - w x r."""
    mount = tab.mount
    typ = tab.typ
    aang = tab.aang
    bang = tab.bang
    consts = tab.consts
    x = st.x
    z = st.z
    D = st.D
    rot = st.rot
    r0, r1, r2 = mount[i, 0], mount[i, 1], mount[i, 2]
    wx, wy, wz = x[RATES[0]], x[RATES[1]], x[RATES[2]]
    if typ[i] == SK.T_DVL:
        return (z[0] - (wy * r2 - wz * r1), z[1] - (wz * r0 - wx * r2),
                z[2] - (wx * r1 - wy * r0))
    al0 = al1 = al2 = 0.0
    for j in range(N_STATE):
        al0 += aang[0, j] * x[j]
        al1 += aang[1, j] * x[j]
        al2 += aang[2, j] * x[j]
    for j in range(N_THRUST):
        al0 += bang[0, j] * thrust[j]
        al1 += bang[1, j] * thrust[j]
        al2 += bang[2, j] * thrust[j]
    cx, cy, cz = wy * r2 - wz * r1, wz * r0 - wx * r2, wx * r1 - wy * r0  # w x r
    inv_m = consts[C_INV_MASS]
    for q in range(3):
        for j in range(N_THRUST):
            D[a + q, j] = body_thrust_gain(rot[0, q, 0], rot[0, q, 2], j, inv_m)
    return (z[a] - (al1 * r2 - al2 * r1) - (wy * cz - wz * cy),
            z[a + 1] - (al2 * r0 - al0 * r2) - (wz * cx - wx * cz),
            z[a + 2] - (al0 * r1 - al1 * r0) - (wx * cy - wy * cx))


@numba.njit(**KERNEL_OPTIONS)
def _rotate_noise(tab, st, i, a):
    """R_sub <- R_hat R_sub R_hat' for the three rotated outputs."""
    rbase = tab.rbase
    rot = st.rot
    W = st.W
    R = st.R
    T = W  # W[2] is free scratch here
    for p in range(3):
        for q in range(3):
            s = 0.0
            for j in range(3):
                s += rot[0, p, j] * rbase[i, a + j, a + q]
            T[2, 3 * p + q] = s
    for p in range(3):
        for q in range(3):
            s = 0.0
            for j in range(3):
                s += T[2, 3 * p + j] * rot[0, q, j]
            R[a + p, a + q] = s


@numba.njit(**KERNEL_OPTIONS)
def _model_specific_force(tab, st, a):
    """R_hat' (a_hat - g) without the thrust's share, a_hat = H_a x_hat (the loaded H's
    vehicle columns of rows ``a..a+2``): where the accelerometer's attitude coupling is
    linearised (:func:`kambara_env.fusion.kf_update.model_specific_force`, which says
    why the thrust is left out)."""
    x = st.x
    H = st.H
    rot = st.rot
    v0 = v1 = v2 = 0.0
    for c in range(N_STATE):
        v0 += H[a, c] * x[c]
        v1 += H[a + 1, c] * x[c]
        v2 += H[a + 2, c] * x[c]
    v2 -= tab.consts[C_G]
    return (rot[0, 0, 0] * v0 + rot[0, 1, 0] * v1 + rot[0, 2, 0] * v2,
            rot[0, 0, 1] * v0 + rot[0, 1, 1] * v1 + rot[0, 2, 1] * v2,
            rot[0, 0, 2] * v0 + rot[0, 1, 2] * v1 + rot[0, 2, 2] * v2)


@numba.njit(**KERNEL_OPTIONS)
def _vector(tab, st, i, thrust):
    """Accelerometer, MotionPak accelerations, DVL, USBL: y = R_hat b (+ g), USBL z - R_hat r,
    with the attitude error through the partials M[:, q] = dR/d(angle_q) b."""
    typ = tab.typ
    mount = tab.mount
    consts = tab.consts
    nb = tab.nb
    bch = tab.bch
    bcol = tab.bcol
    rot = st.rot
    W = st.W
    z = st.z
    H = st.H
    x = st.x
    t = typ[i]
    a = 3 if t == SK.T_MOTIONPAK else 0
    if t == SK.T_USBL:
        b0, b1, b2 = mount[i, 0], mount[i, 1], mount[i, 2]
        sign = 1.0
    else:
        b0, b1, b2 = _body_vector(tab, st, i, a, thrust)
        sign = -1.0
    c0, c1, c2 = b0, b1, b2  # the vector the coupling is linearised at
    if t != SK.T_USBL and t != SK.T_DVL and tab.acoup == 0:
        c0, c1, c2 = _model_specific_force(tab, st, a)
    cpl = W  # W[1, 3 p + q] = (dR/d(angle_q) c)_p
    for q in range(3):
        for p in range(3):
            cpl[1, 3 * p + q] = (rot[q + 1, p, 0] * c0 + rot[q + 1, p, 1] * c1
                                    + rot[q + 1, p, 2] * c2)
    if t == SK.T_USBL:
        for p in range(3):
            z[p] -= rot[0, p, 0] * b0 + rot[0, p, 1] * b1 + rot[0, p, 2] * b2
    else:
        g = consts[C_G] if t != SK.T_DVL else 0.0
        for p in range(3):
            z[a + p] = (rot[0, p, 0] * b0 + rot[0, p, 1] * b1
                              + rot[0, p, 2] * b2) + (g if p == 2 else 0.0)
        _rotate_noise(tab, st, i, a)
    for p in range(3):
        cx = 0.0
        for q in range(3):
            H[a + p, 6 + 2 * q] += sign * cpl[1, 3 * p + q]
            cx += cpl[1, 3 * p + q] * x[6 + 2 * q]
        z[a + p] += sign * cx
    if t != SK.T_USBL and t != SK.T_DVL:  # alpha x r and w x (w x r) in H
        add_lever_arm(rot[0], tab.aang, mount[i], x, H, z, a)
    if t != SK.T_USBL:  # a body-frame drift reaches the compensated sample as R_hat b
        for c in range(nb[i]):
            ch = bch[i, c]
            if a <= ch < a + 3:
                for p in range(3):
                    H[a + p, bcol[i, c]] = rot[0, p, ch - a]


@numba.njit(**KERNEL_OPTIONS)
def compensate(tab, st, i, values, r, thrust):
    """z, H, R, D of sample row ``r`` of sensor ``i`` in the linear model's frame."""
    typ = tab.typ
    z = st.z
    x = st.x
    _load(tab, st, i, values, r)
    t = typ[i]
    if t == SK.T_TCM2 or t == SK.T_DGS3:  # angles: innovation wrapped around the estimate
        for j in range(3):
            idx = 6 + 2 * j
            z[j] = x[idx] + wrap_angle(z[j] - x[idx])
    elif t == SK.T_DEPTH:
        _depth(tab, st, i)
    else:
        refresh_rotation(st)
        _vector(tab, st, i, thrust)


@numba.njit(**KERNEL_OPTIONS)
def update(tab, st, i, values, r, thrust, checked):
    """StateEstimator.update (kf) of sample row ``r`` of sensor ``i``: the kf_update
    status, or (unchecked) ``TROUBLE`` where the checked update could differ. The
    sample's NIS and health code go to ``st.snis[r]``, ``st.scode[r]``
    (:mod:`kambara_env.fusion.health`); a sensor isolated by ``st.iso`` is only tested
    (its NIS at the current estimate), never fused, and changes no filter counter."""
    dims = tab.dims
    x = st.x
    xgood = st.xgood
    gates = st.gates
    flags = st.flags
    out = st.out
    step_nis = st.nis
    l = dims[i]
    compensate(tab, st, i, values, r, thrust)
    if st.iso[i] != 0:  # tested, not fused
        nis, status = innovation_nis(st, l, thrust, tab.qd[i], tab.qv[i], tab.qrot[i])
        if status == _k.STATUS_Z_NONFINITE or status == _k.STATUS_U_NONFINITE:
            return status
        st.snis[r] = nis
        st.scode[r] = S_REJECTED
        return _k.STATUS_GATED
    for c in range(x.shape[0]):
        xgood[c] = x[c]
    nis, status = kalman_update(st, l, thrust, gates[l], flags[FLAG_JOSEPH] != 0,
                                tab.qd[i], tab.qv[i], tab.qrot[i])
    if status == _k.STATUS_OK:
        status = checked_status(st, checked)
    elif status != _k.STATUS_GATED and not checked:
        status = TROUBLE
    if status == TROUBLE:
        return TROUBLE
    out[O_STEPS] += 1
    step_nis[NIS_LAST] = nis
    st.snis[r] = nis
    st.scode[r] = S_FUSED if status == _k.STATUS_OK else S_REJECTED
    if status == _k.STATUS_OK:
        if math.isfinite(nis):
            step_nis[NIS_SUM] += nis
            out[O_DOF] += l
            out[O_UPDATES] += 1
    elif status == _k.STATUS_GATED:
        out[O_GATED] += 1
    elif status == _k.STATUS_Z_NONFINITE or status == _k.STATUS_U_NONFINITE:
        out[O_STEPS] -= 1
    else:
        record_reset(st, 1, status)
    return status
