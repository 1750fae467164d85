"""The compiled ``kf`` predict of :mod:`kambara_env.fusion.kernels` (:func:`predict`), on
the records of :mod:`kambara_env.fusion.records`: x <- F x + Gamma (b_nd + B_rot(R(x_hat))) u
and P <- F P F' + Q from the tables of the interval, using the 1x1 / 2x2 block structure
of the tabulated F (the linear model couples each position or angle with its rate only;
the bias states are diagonal), with a dense fallback; then the thrust-direction terms
(:mod:`kambara_env.fusion.process_noise`) and the covariance check.
"""

from __future__ import annotations

import math

import numba

from estimators import kernels as _k
from estimators.angles import wrap_angle
from kambara_env.fusion.linear_kf import body_thrust_gain
from kambara_env.fusion.process_noise import (
    TD_LINEARISED,
    TD_OFF,
    add_thrust_direction,
    midpoint_angles,
    thrust_direction_terms,
)
from kambara_env.fusion.records import (
    C_DELTA,
    C_INV_MASS,
    KERNEL_OPTIONS,
    TROUBLE,
    checked_status,
    record_reset,
    refresh_rotation,
)
from kambara_env.vehicle.dynamics import N_THRUST, rotation_partials_kernel


@numba.njit(**KERNEL_OPTIONS)
def _block_transition(tab, k, x, xn):
    """xn <- F x for F made of 1x1 / 2x2 diagonal blocks (tab.blocks, a < b): each row
    sums over its block's columns in ascending order, skipping zeros, as the dense sum."""
    ftab = tab.ftab
    blocks = tab.blocks
    for bi in range(tab.nblocks):
        a, b = blocks[bi, 0], blocks[bi, 1]
        for i in (a, b):
            if i < 0:
                continue
            s = 0.0
            f = ftab[k, i, a]
            if f != 0.0:
                s += f * x[a]
            if b >= 0:
                f = ftab[k, i, b]
                if f != 0.0:
                    s += f * x[b]
            xn[i] = s


@numba.njit(**KERNEL_OPTIONS)
def _state_predict(tab, st, k, thrust):
    """x <- F x + Gamma (b_nd + B_rot(st.rot)) u; False if the thrust is not finite
    (``st.rot`` as :func:`predict` sets it)."""
    consts = tab.consts
    ftab = tab.ftab
    gb0 = tab.gb0
    gd = tab.gd
    x = st.x
    rot = st.rot
    W = st.W
    n = x.shape[0]
    for j in range(N_THRUST):
        if not math.isfinite(thrust[j]):
            return False
    inv_m = consts[C_INV_MASS]
    acc0 = acc1 = acc2 = 0.0  # B_rot u: the thrust's ground-frame acceleration
    for j in range(N_THRUST):
        u = thrust[j]
        acc0 += body_thrust_gain(rot[0, 0, 0], rot[0, 0, 2], j, inv_m) * u
        acc1 += body_thrust_gain(rot[0, 1, 0], rot[0, 1, 2], j, inv_m) * u
        acc2 += body_thrust_gain(rot[0, 2, 0], rot[0, 2, 2], j, inv_m) * u
    xn = W[0]  # x_new in the scratch row W[0]
    if tab.nblocks > 0:
        _block_transition(tab, k, x, xn)
    else:
        for i in range(n):
            s = 0.0
            for c in range(n):
                f = ftab[k, i, c]
                if f != 0.0:
                    s += f * x[c]
            xn[i] = s
    for i in range(n):
        s = xn[i]
        for j in range(N_THRUST):
            s += gb0[k, i, j] * thrust[j]
        s += gd[k, i, 0] * acc0 + gd[k, i, 1] * acc1 + gd[k, i, 2] * acc2
        W[0, i] = s
    for i in range(n):
        x[i] = W[0, i]
    return True


@numba.njit(**KERNEL_OPTIONS)
def _covariance_predict_blocks(tab, st, k):
    """P <- F P F' + Q for F made of 1x1 / 2x2 diagonal blocks: each block of P maps to
    itself, F_I P_IJ F_J' + Q_IJ, so P is updated in place, upper blocks mirrored. Each
    block's F entries are read once into ``st.W[block, :4]`` (zero outside a 1x1
    block), and each pair of blocks is computed by the code of its shape."""
    blocks = tab.blocks
    ftab = tab.ftab
    qtab = tab.qtab
    P = st.P
    f = st.W
    nb = tab.nblocks
    for bi in range(nb):
        a, b = blocks[bi, 0], blocks[bi, 1]
        f[bi, 0] = ftab[k, a, a]
        f[bi, 1] = ftab[k, a, b] if b >= 0 else 0.0
        f[bi, 2] = ftab[k, b, a] if b >= 0 else 0.0
        f[bi, 3] = ftab[k, b, b] if b >= 0 else 0.0
    for bi in range(nb):
        a, b = blocks[bi, 0], blocks[bi, 1]
        faa, fab, fba, fbb = f[bi, 0], f[bi, 1], f[bi, 2], f[bi, 3]
        for bj in range(bi, nb):
            c, d = blocks[bj, 0], blocks[bj, 1]
            fcc, fcd, fdc, fdd = f[bj, 0], f[bj, 1], f[bj, 2], f[bj, 3]
            pac = P[a, c]
            if b >= 0 and d >= 0:
                pad, pbc, pbd = P[a, d], P[b, c], P[b, d]
                tac, tad = faa * pac + fab * pbc, faa * pad + fab * pbd
                tbc, tbd = fba * pac + fbb * pbc, fba * pad + fbb * pbd
                nac = tac * fcc + tad * fcd + qtab[k, a, c]
                nad = tac * fdc + tad * fdd + qtab[k, a, d]
                nbc = tbc * fcc + tbd * fcd + qtab[k, b, c]
                nbd = tbc * fdc + tbd * fdd + qtab[k, b, d]
                P[a, c], P[c, a] = nac, nac  # in this order: for bi = bj the
                P[a, d], P[d, a] = nad, nad  # last write of P[a, b] and P[b, a]
                P[b, c], P[c, b] = nbc, nbc  # is nbc, as both
                P[b, d], P[d, b] = nbd, nbd
            elif b >= 0:
                pbc = P[b, c]
                tac, tbc = faa * pac + fab * pbc, fba * pac + fbb * pbc
                nac = tac * fcc + qtab[k, a, c]
                nbc = tbc * fcc + qtab[k, b, c]
                P[a, c], P[c, a], P[b, c], P[c, b] = nac, nac, nbc, nbc
            elif d >= 0:
                pad = P[a, d]
                tac, tad = faa * pac, faa * pad
                nac = tac * fcc + tad * fcd + qtab[k, a, c]
                nad = tac * fdc + tad * fdd + qtab[k, a, d]
                P[a, c], P[c, a], P[a, d], P[d, a] = nac, nac, nad, nad
            else:
                nac = faa * pac * fcc + qtab[k, a, c]
                P[a, c] = nac
                P[c, a] = nac


@numba.njit(**KERNEL_OPTIONS)
def _covariance_predict_dense(tab, st, k):
    """P <- F P F' + Q for any F (W = F P, then the upper triangle of W F', mirrored)."""
    ftab = tab.ftab
    qtab = tab.qtab
    x = st.x
    P = st.P
    W = st.W
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for c in range(n):
                s += ftab[k, i, c] * P[c, j]
            W[i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = qtab[k, i, j]
            for c in range(n):
                s += W[i, c] * ftab[k, j, c]
            P[i, j] = s
            P[j, i] = s


@numba.njit(**KERNEL_OPTIONS)
def predict(tab, st, k, thrust, checked):
    """StateEstimator.predict (kf) over ``k`` grid steps. Returns False if the thrust is
    not finite, or, unchecked, where the checked predict could differ (a negative or
    NaN diagonal); checked, a covariance failing :func:`checked_status` is reset."""
    x = st.x
    xgood = st.xgood
    n = x.shape[0]
    for i in range(n):
        xgood[i] = x[i]
    coupled = False  # the thrust-direction terms (process_noise), from the prior P
    if tab.tdir == TD_OFF:
        refresh_rotation(st)
    else:  # the thrust turned at the interval's midpoint attitude (process_noise)
        phi, theta, psi = midpoint_angles(x, k * tab.consts[C_DELTA])
        rotation_partials_kernel(phi, theta, psi, st.rot)
        st.rot_at[0], st.rot_at[1], st.rot_at[2] = phi, theta, psi
        coupled = thrust_direction_terms(tab.ftab[k], tab.gd[k], st.rot, thrust,
                                         tab.consts[C_INV_MASS], st.P, st.tdc, st.tdfe,
                                         st.tdpa)
    if not _state_predict(tab, st, k, thrust):
        return False
    if tab.nblocks > 0:
        _covariance_predict_blocks(tab, st, k)
    else:
        _covariance_predict_dense(tab, st, k)
    if coupled:
        add_thrust_direction(st.P, st.tdc, st.tdfe, st.tdpa, tab.tdir == TD_LINEARISED)
    status = checked_status(st, checked)
    if status == TROUBLE:
        return False
    if status != _k.STATUS_OK:
        record_reset(st, 0, status)
    x[10] = wrap_angle(x[10])
    return True
