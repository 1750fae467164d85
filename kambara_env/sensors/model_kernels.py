"""The measurement model the filters use, compiled: ``h(s, u)`` and its Jacobian.

One definition serves the Python sensors (:meth:`Sensor.h <kambara_env.sensors.base.Sensor.h>`,
:meth:`~kambara_env.sensors.base.Sensor.jacobian`) and the compiled EKF/UKF
(:mod:`kambara_env.fusion.nonlinear_kernels`): the noise-free reading of
:func:`~kambara_env.sensors._kernels.true_value` (the code that generates the data)
plus the believed bias, angles wrapped; dh/ds analytic where the reading has a closed
form Jacobian (depth port, compass angles), else central differences of ``h``.
"""

from __future__ import annotations

import math

import numba

from estimators.angles import wrap_angle
from kambara_env.sensors._kernels import (
    MAX_DIM,
    P_AMPS,
    P_HARD,
    P_HFIELD,
    P_PERAMP,
    P_R,
    T_ACCEL,
    T_DEPTH,
    T_DGS3,
    T_MOTIONPAK,
    T_TCM2,
    true_value,
)
from kambara_env.vehicle.dynamics import derivative_kernel

N_WORK = 2 * 12 + 5 + 3 * MAX_DIM
"""Length of the scratch vector of :func:`measurement` and :func:`jacobian_fd`."""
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
def analytic_jacobian(typ, sp, s, H):
    """dh/ds into ``H[:m, :12]`` where it has a closed form (then dh/du = 0): the depth
    port z + (R r)_z, and the compass angles (DGS3; TCM2 with the Euler heading or no
    hard iron). Returns False, leaving ``H`` as it was, for the other readings."""
    if typ == T_DEPTH:
        rx, ry, rz = sp[P_R], sp[P_R + 1], sp[P_R + 2]
        sphi, cphi = math.sin(s[6]), math.cos(s[6])
        sth, cth = math.sin(s[8]), math.cos(s[8])
        for j in range(12):
            H[0, j] = 0.0
        H[0, 4] = 1.0
        H[0, 6] = cth * cphi * ry - cth * sphi * rz
        H[0, 8] = -cth * rx - sth * sphi * ry - sth * cphi * rz
        return True
    if typ == T_TCM2 and sp[P_HFIELD] > 0.5:
        iron = sp[P_HARD] != 0.0 or sp[P_HARD + 1] != 0.0 or sp[P_HARD + 2] != 0.0
        per_amp = sp[P_PERAMP] != 0.0 or sp[P_PERAMP + 1] != 0.0 or sp[P_PERAMP + 2] != 0.0
        if iron or (sp[P_AMPS] != 0.0 and per_amp):
            return False
    if typ == T_TCM2 or typ == T_DGS3:
        for p in range(3):
            for j in range(12):
                H[p, j] = 0.0
            H[p, 6 + 2 * p] = 1.0
        return True
    return False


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
def jacobian(typ, sp, fbias, angle, m, s, u, c, H, work):
    """dh/ds into ``H[:m, :12]``: :func:`analytic_jacobian`, else :func:`jacobian_fd`
    with the step of :meth:`Sensor.jacobian_fd <kambara_env.sensors.base.Sensor.jacobian_fd>`."""
    if not analytic_jacobian(typ, sp, s, H):
        jacobian_fd(typ, sp, fbias, angle, m, s, u, c, FD_EPS, H, H, work, False)
