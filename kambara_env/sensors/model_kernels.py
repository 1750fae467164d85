"""The measurement model the filters use, compiled: ``h(s, u)`` and its Jacobian.

One definition serves the Python sensors (:meth:`Sensor.h <kambara_env.sensors.base.Sensor.h>`,
:meth:`~kambara_env.sensors.base.Sensor.jacobian`) and the compiled EKF/UKF
(:mod:`kambara_env.fusion.nonlinear_kernels`): the noise-free reading of
:func:`~kambara_env.sensors._kernels.true_value` (the code that generates the data)
plus the believed bias, angles wrapped; dh/ds and dh/du analytic where the reading has a
closed form Jacobian (every one but a TCM2 heading from a field with hard iron; the
accelerations through the vehicle's analytic Jacobian), else central differences of h.
"""

from __future__ import annotations

import math

import numba

from estimators.angles import wrap_angle
from kambara_env.sensors._kernels import (
    MAX_DIM,
    P_AMPS,
    P_G,
    P_HARD,
    P_HFIELD,
    P_PERAMP,
    P_R,
    T_ACCEL,
    T_DEPTH,
    T_DGS3,
    T_DVL,
    T_MOTIONPAK,
    T_TCM2,
    T_USBL,
    true_value,
)
from kambara_env.vehicle.dynamics import (
    derivative_kernel,
    jacobian_kernel,
    rotation_partials_kernel,
)

N_WORK = 2 * 12 + 5 + 3 * MAX_DIM
"""Length of the scratch vector of :func:`measurement` and :func:`jacobian_fd`."""
N_JWORK = 252
"""Length of the scratch vector of :func:`analytic_jacobian` and :func:`jacobian`."""
FD_EPS = 1e-6
"""Relative step of the central differences (the default of ``Sensor.jacobian_fd``)."""


@numba.njit(cache=True)
def measurement(typ, sp, fbias, angle, m, s, u, c, work, out):
    """``out[:m]`` = h(s, u): the true reading (accelerations from the believed dynamics
    ``c`` where the sensor reads them) plus the believed bias ``fbias``, the components
    with ``angle[j] != 0`` wrapped to [-pi, pi). ``work``: :data:`N_WORK` scratch."""
    d = work[0:12]
    tv = work[12:12 + MAX_DIM]
    if typ == T_ACCEL or typ == T_MOTIONPAK:  # the only readings that use ds/dt
        derivative_kernel(s, u, c, d)
    true_value(typ, sp, s, d, u, tv)
    for j in range(m):
        v = tv[j] + fbias[j]
        out[j] = wrap_angle(v) if angle[j] != 0 else v


@numba.njit(cache=True)
def _specific_force_jacobian(sp, s, u, c, work, H, D, a):
    """Rows ``a..a+2`` of dh/ds and dh/du of the specific force
    f = R' (p'' - g) + alpha x r + w x (w x r) (``_kernels._specific_force``):
    dR'/d(angle) (p'' - g) + R' dp''/dx + (dalpha/dx) x r on every column, and
    d(w x (w x r))/dw_k = e_k (w . r) + w r_k - 2 r w_k on the rate columns; p'' and
    alpha and their derivatives from the believed dynamics (its analytic Jacobian)."""
    A = work[0:144].reshape((12, 12))
    B = work[144:204].reshape((12, 5))
    rot = work[204:240].reshape((4, 3, 3))
    d = work[240:252]
    derivative_kernel(s, u, c, d)
    jacobian_kernel(s, u, c, rot, A, B)
    acc = (d[1], d[3], d[5] - sp[P_G])
    r = (sp[P_R], sp[P_R + 1], sp[P_R + 2])
    w = (s[7], s[9], s[11])
    wr = w[0] * r[0] + w[1] * r[1] + w[2] * r[2]
    for j in range(17):
        M, col = (A, j) if j < 12 else (B, j - 12)
        dal = (M[7, col], M[9, col], M[11, col])
        dr = (dal[1] * r[2] - dal[2] * r[1], dal[2] * r[0] - dal[0] * r[2],
              dal[0] * r[1] - dal[1] * r[0])
        for p in range(3):
            v = rot[0, 0, p] * M[1, col] + rot[0, 1, p] * M[3, col] + rot[0, 2, p] * M[5, col]
            v += dr[p]
            if j < 12 and j >= 6 and j % 2 == 0:  # an angle: dR'/d(angle) (p'' - g)
                q = (j - 6) // 2 + 1
                v += rot[q, 0, p] * acc[0] + rot[q, 1, p] * acc[1] + rot[q, 2, p] * acc[2]
            if j < 12 and j >= 7 and j % 2 == 1:  # a rate w_k
                k = (j - 7) // 2
                v += (wr if p == k else 0.0) + w[p] * r[k] - 2.0 * r[p] * w[k]
            if j < 12:
                H[a + p, j] = v
            else:
                D[a + p, col] = v


@numba.njit(cache=True)
def analytic_jacobian(typ, sp, s, u, c, work, H, D):
    """dh/ds into ``H[:m, :12]`` and dh/du into ``D[:m, :5]`` where they have a closed
    form: every reading but the TCM2's heading from a field with hard iron. Returns
    False, leaving ``H`` and ``D`` as they were, for that one. ``work``:
    :data:`N_JWORK` scratch."""
    if typ == T_TCM2 and sp[P_HFIELD] > 0.5:
        iron = sp[P_HARD] != 0.0 or sp[P_HARD + 1] != 0.0 or sp[P_HARD + 2] != 0.0
        per_amp = sp[P_PERAMP] != 0.0 or sp[P_PERAMP + 1] != 0.0 or sp[P_PERAMP + 2] != 0.0
        if iron or (sp[P_AMPS] != 0.0 and per_amp):
            return False
    m = 3 if typ != T_DEPTH else 1
    if typ == T_MOTIONPAK:
        m = 6
    for p in range(m):
        for j in range(12):
            H[p, j] = 0.0
        for j in range(5):
            D[p, j] = 0.0
    if typ == T_DEPTH:
        rx, ry, rz = sp[P_R], sp[P_R + 1], sp[P_R + 2]
        sphi, cphi = math.sin(s[6]), math.cos(s[6])
        sth, cth = math.sin(s[8]), math.cos(s[8])
        H[0, 4] = 1.0
        H[0, 6] = cth * cphi * ry - cth * sphi * rz
        H[0, 8] = -cth * rx - sth * sphi * ry - sth * cphi * rz
    elif typ == T_TCM2 or typ == T_DGS3:
        for p in range(3):
            H[p, 6 + 2 * p] = 1.0
    elif typ == T_ACCEL:
        _specific_force_jacobian(sp, s, u, c, work, H, D, 0)
    elif typ == T_MOTIONPAK:
        for p in range(3):
            H[p, 7 + 2 * p] = 1.0
        _specific_force_jacobian(sp, s, u, c, work, H, D, 3)
    else:  # DVL: R' v + w x r;  USBL: p + R r
        rot = work[204:240].reshape((4, 3, 3))
        rotation_partials_kernel(s[6], s[8], s[10], rot)
        r = (sp[P_R], sp[P_R + 1], sp[P_R + 2])
        for p in range(3):
            for q in range(3):
                ang = 6 + 2 * q
                if typ == T_DVL:
                    H[p, 1 + 2 * q] = rot[0, q, p]
                    H[p, ang] = (rot[q + 1, 0, p] * s[1] + rot[q + 1, 1, p] * s[3]
                                 + rot[q + 1, 2, p] * s[5])
                else:
                    H[p, ang] = (rot[q + 1, p, 0] * r[0] + rot[q + 1, p, 1] * r[1]
                                 + rot[q + 1, p, 2] * r[2])
            if typ == T_USBL:
                H[p, 2 * p] = 1.0
        if typ == T_DVL:  # d(w x r)/dw_k = e_k x r
            H[0, 9], H[0, 11] = r[2], -r[1]
            H[1, 7], H[1, 11] = -r[2], r[0]
            H[2, 7], H[2, 9] = r[1], -r[0]
    return True


@numba.njit(cache=True)
def jacobian_fd(typ, sp, fbias, angle, m, s, u, c, eps, H, D, work, with_thrust):
    """Central differences of :func:`measurement`: ``H[:m, :12]`` = dh/ds and, if
    ``with_thrust``, ``D[:m, :5]`` = dh/du; step ``eps max(1, |x_i|)``, differences of
    angle components wrapped."""
    xp = work[0:12]
    up = work[12:17]
    hp = work[17:17 + MAX_DIM]
    hm = work[17 + MAX_DIM:17 + 2 * MAX_DIM]
    inner = work[17 + 2 * MAX_DIM:]
    for j in range(12):
        xp[j] = s[j]
    for j in range(5):
        up[j] = u[j]
    for i in range(12 + (5 if with_thrust else 0)):
        wrt_s = i < 12
        v = s[i] if wrt_s else u[i - 12]
        e = eps * max(1.0, abs(v))
        for sign in range(2):
            if wrt_s:
                xp[i] = v + e if sign == 0 else v - e
            else:
                up[i - 12] = v + e if sign == 0 else v - e
            measurement(typ, sp, fbias, angle, m, xp, up, c, inner, hp if sign == 0 else hm)
        if wrt_s:
            xp[i] = v
        else:
            up[i - 12] = v
        for p in range(m):
            dv = hp[p] - hm[p]
            if angle[p] != 0:
                dv = wrap_angle(dv)
            if wrt_s:
                H[p, i] = dv / (2.0 * e)
            else:
                D[p, i - 12] = dv / (2.0 * e)


@numba.njit(cache=True)
def jacobian(typ, sp, fbias, angle, m, s, u, c, H, D, work):
    """dh/ds into ``H[:m, :12]`` (and, analytic, dh/du into ``D``):
    :func:`analytic_jacobian`, else :func:`jacobian_fd` with the step of
    :meth:`Sensor.jacobian_fd <kambara_env.sensors.base.Sensor.jacobian_fd>`.
    ``work``: :data:`N_JWORK` scratch."""
    if not analytic_jacobian(typ, sp, s, u, c, work, H, D):
        jacobian_fd(typ, sp, fbias, angle, m, s, u, c, FD_EPS, H, H, work, False)
