"""Compiled kernels of the sensor suite: interpolation, sensor physics, corruption chain.

Everything here is plain numba on packed float arrays so that one call per control step
does all the work of :meth:`kambara_env.sensors.SensorSuite.step_arrays`. The layouts
of the packed arrays (``C_*`` per output component, ``L_*`` per sensor, ``P_*`` per
sensor type) are built by :mod:`kambara_env.sensors.models`.

Angular velocity and acceleration: the thesis model integrates the Euler angles
directly (no kinematic coupling between Euler rates and body rates), so the sensor
models take omega = (dphi, dtheta, dpsi) and alpha = (ddphi, ddtheta, ddpsi) as the
body-frame angular rate and acceleration.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.angles import wrap_angle  # noqa: F401  (base.py calls K.wrap_angle)
from kambara_env.sensors.delivery_kernels import emit, push_pending, release_pending, sort_by_time

MAX_DIM = 6
TIME_TOL = 1e-9
"""Tolerance [s] when deciding in which control step a sample tick falls."""

# Sensor type codes.
T_DEPTH, T_ACCEL, T_TCM2, T_MOTIONPAK, T_DGS3, T_DVL, T_USBL = range(7)

# Per-component parameters comp[i, C_*, j].
(C_NOISE, C_BIAS, C_DRIFT_Q, C_LIMIT, C_SPIKE, C_BSTEP, C_STUCK, C_LO, C_HI, C_Q, C_Q0,
 C_ANGLE, C_LP) = range(13)
N_COMP = 13
# Per-sensor parameters lvl[i, L_*].
(L_RATE, L_LATENCY, L_DRIFT_A, L_DROP_P, L_SPIKE_P, L_STUCK_T, L_STUCK_HAS, L_BSTEP_T,
 L_STUCK_END, L_BSTEP_END, L_SPIKE_T0, L_SPIKE_T1, L_DROP_T0, L_DROP_T1, L_INV_T0,
 L_INV_T1) = range(16)
N_LVL = 16
# Fault windows: a fault acts on the samples with start <= t < end (t the measurement time,
# n / rate_hz); (L_STUCK_T, L_STUCK_END), (L_BSTEP_T, L_BSTEP_END), (L_SPIKE_T0, L_SPIKE_T1),
# (L_DROP_T0, L_DROP_T1), (L_INV_T0, L_INV_T1). No window key: [0, inf) for spikes and
# dropouts (their probability alone), [inf, inf) (never) for stuck, bias step, invalid.
# Type parameters sp[i, P_*].
P_R = 0          # mount position r (3) for depth, accel, motionpak, dvl, usbl
P_G = 3          # gravity for accel, motionpak
P_BEARTH = 0     # TCM2: earth field in the ground frame (3) [uT]
P_HARD = 3       # TCM2: static hard-iron field, body frame (3) [uT]
P_PERAMP = 6     # TCM2: hard-iron field per ampere of thruster current (3) [uT/A]
P_AMPS = 9       # TCM2: amperes per newton of |thrust|
P_BLIMIT = 10    # TCM2: magnetometer range [uT]
P_DECL = 11      # TCM2: declination [rad]
P_HFIELD = 12    # TCM2: 1.0 -> heading from the (distorted) field, 0.0 -> Euler yaw
N_SP = 16
# Counter columns.
K_SAMPLES, K_DROPOUTS, K_SPIKES, K_INVALID, K_STUCK, K_SATURATED = range(6)
N_COUNTERS = 6
COUNTER_NAMES = ("samples", "dropouts", "spikes", "invalid", "stuck", "saturated")


@numba.njit(cache=True)
def hermite_kernel(t, t0, hsub, nodes, derivs, s, d):
    """State (cubic Hermite) and derivative (linear) at time ``t`` from the step's nodes."""
    k = nodes.shape[0] - 1
    tau = (t - t0) / hsub
    j = int(math.floor(tau))
    if j < 0:
        j = 0
    elif j > k - 1:
        j = k - 1
    x = tau - j
    x2 = x * x
    x3 = x2 * x
    h00 = 2.0 * x3 - 3.0 * x2 + 1.0
    h10 = (x3 - 2.0 * x2 + x) * hsub
    h01 = -2.0 * x3 + 3.0 * x2
    h11 = (x3 - x2) * hsub
    for i in range(12):
        s[i] = (h00 * nodes[j, i] + h10 * derivs[j, i] + h01 * nodes[j + 1, i]
                + h11 * derivs[j + 1, i])
        d[i] = (1.0 - x) * derivs[j, i] + x * derivs[j + 1, i]


@numba.njit(cache=True)
def _specific_force(s, d, sp, out, o):
    """Body-frame specific force at mount point r: R^T (a - g) + alpha x r + w x (w x r)."""
    sphi, cphi = math.sin(s[6]), math.cos(s[6])
    sth, cth = math.sin(s[8]), math.cos(s[8])
    spsi, cpsi = math.sin(s[10]), math.cos(s[10])
    r00, r01, r02 = cth * cpsi, sth * sphi * cpsi - cphi * spsi, sphi * spsi + sth * cphi * cpsi
    r10, r11, r12 = cth * spsi, cphi * cpsi + sth * sphi * spsi, sth * cphi * spsi - sphi * cpsi
    r20, r21, r22 = -sth, cth * sphi, cth * cphi
    ax, ay, az = d[1], d[3], d[5] - sp[P_G]
    wx, wy, wz = s[7], s[9], s[11]
    bx, by, bz = d[7], d[9], d[11]
    rx, ry, rz = sp[P_R], sp[P_R + 1], sp[P_R + 2]
    # w x r, then w x (w x r), and alpha x r
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    out[o] = r00 * ax + r10 * ay + r20 * az + (by * rz - bz * ry) + (wy * cz - wz * cy)
    out[o + 1] = r01 * ax + r11 * ay + r21 * az + (bz * rx - bx * rz) + (wz * cx - wx * cz)
    out[o + 2] = r02 * ax + r12 * ay + r22 * az + (bx * ry - by * rx) + (wx * cy - wy * cx)


@numba.njit(cache=True)
def true_value(typ, sp, s, d, u, out):
    """Noise-free reading of one sensor (SI) into ``out``; returns False when the
    instrument itself reports an error (TCM2 magnetometer out of range).

    ``s`` is the state, ``d`` its time derivative (accelerations), ``u`` the thrust.
    """
    if typ == T_DEPTH:
        # depth of the sensor port: z + (R r)_z, third row of R = Rz Ry Rx
        if sp[P_R] == 0.0 and sp[P_R + 1] == 0.0 and sp[P_R + 2] == 0.0:
            out[0] = s[4]
            return True
        sphi, cphi = math.sin(s[6]), math.cos(s[6])
        sth, cth = math.sin(s[8]), math.cos(s[8])
        out[0] = s[4] - sth * sp[P_R] + cth * sphi * sp[P_R + 1] + cth * cphi * sp[P_R + 2]
        return True
    if typ == T_ACCEL:
        _specific_force(s, d, sp, out, 0)
        return True
    if typ == T_MOTIONPAK:
        out[0], out[1], out[2] = s[7], s[9], s[11]
        _specific_force(s, d, sp, out, 3)
        return True
    if typ == T_DGS3:
        out[0], out[1], out[2] = wrap_angle(s[6]), wrap_angle(s[8]), wrap_angle(s[10])
        return True
    sphi, cphi = math.sin(s[6]), math.cos(s[6])
    sth, cth = math.sin(s[8]), math.cos(s[8])
    spsi, cpsi = math.sin(s[10]), math.cos(s[10])
    r00, r01, r02 = cth * cpsi, sth * sphi * cpsi - cphi * spsi, sphi * spsi + sth * cphi * cpsi
    r10, r11, r12 = cth * spsi, cphi * cpsi + sth * sphi * spsi, sth * cphi * spsi - sphi * cpsi
    r20, r21, r22 = -sth, cth * sphi, cth * cphi
    if typ == T_TCM2:
        cur = 0.0
        for i in range(u.shape[0]):
            cur += abs(u[i])
        cur *= sp[P_AMPS]
        gx, gy, gz = sp[P_BEARTH], sp[P_BEARTH + 1], sp[P_BEARTH + 2]
        bx = r00 * gx + r10 * gy + r20 * gz + sp[P_HARD] + cur * sp[P_PERAMP]
        by = r01 * gx + r11 * gy + r21 * gz + sp[P_HARD + 1] + cur * sp[P_PERAMP + 1]
        bz = r02 * gx + r12 * gy + r22 * gz + sp[P_HARD + 2] + cur * sp[P_PERAMP + 2]
        lim = sp[P_BLIMIT]
        ok = abs(bx) <= lim and abs(by) <= lim and abs(bz) <= lim
        out[0] = wrap_angle(s[6])
        out[1] = wrap_angle(s[8])
        if sp[P_HFIELD] > 0.5:
            # tilt-compensate with the inclinometer's roll and pitch: Ry(theta) Rx(phi) b
            wy = cphi * by - sphi * bz
            wz = sphi * by + cphi * bz
            lx = cth * bx + sth * wz
            out[2] = wrap_angle(sp[P_DECL] - math.atan2(wy, lx))
        else:
            out[2] = wrap_angle(s[10])
        return ok
    if typ == T_DVL:
        wx, wy, wz = s[7], s[9], s[11]
        rx, ry, rz = sp[P_R], sp[P_R + 1], sp[P_R + 2]
        vx, vy, vz = s[1], s[3], s[5]
        out[0] = r00 * vx + r10 * vy + r20 * vz + (wy * rz - wz * ry)
        out[1] = r01 * vx + r11 * vy + r21 * vz + (wz * rx - wx * rz)
        out[2] = r02 * vx + r12 * vy + r22 * vz + (wx * ry - wy * rx)
        return True
    # T_USBL: ground-frame position of the transponder at r
    rx, ry, rz = sp[P_R], sp[P_R + 1], sp[P_R + 2]
    out[0] = s[0] + r00 * rx + r01 * ry + r02 * rz
    out[1] = s[2] + r10 * rx + r11 * ry + r12 * rz
    out[2] = s[4] + r20 * rx + r21 * ry + r22 * rz
    return True


@numba.njit(cache=True)
def _finish_component(y, comp_i, j):
    """Wrap (angles), saturate and quantise one component; returns (value, saturated)."""
    angle = comp_i[C_ANGLE, j] > 0.5
    if angle:
        y = wrap_angle(y)
    lo, hi = comp_i[C_LO, j], comp_i[C_HI, j]
    sat = False
    if y < lo:
        y, sat = lo, True
    elif y > hi:
        y, sat = hi, True
    q = comp_i[C_Q, j]
    if q > 0.0:
        q0 = comp_i[C_Q0, j]
        y = q0 + math.floor((y - q0) / q + 0.5) * q
        if y > hi:
            y -= q
        elif y < lo:
            y += q
        if angle:
            y = wrap_angle(y)
    return y, sat


# Packed layout: the suite keeps its arrays as views into one float64 buffer F and one
# int64 buffer I (so the kernel call dispatches 14 arguments, not 28). I[0] = number of
# sensors n, I[1] = latency ring capacity, I[2:2 + len(F_FIELDS) + len(I_FIELDS)] = the
# offsets of the fields below, in this order.
F_FIELDS = ("lvl", "comp", "sp", "drift", "lpv", "last", "pend_t", "pend_v", "pend_ok",
            "scratch")
I_FIELDS = ("typ", "dims", "ticks", "flags", "pend_meta", "counters", "pos")
N_SCRATCH = 2 * 12 + 2 * MAX_DIM


def field_shapes(n, cap):
    """Shapes of the packed fields (same order as F_FIELDS + I_FIELDS)."""
    return {"lvl": (n, N_LVL), "comp": (n, N_COMP, MAX_DIM), "sp": (n, N_SP),
            "drift": (n, MAX_DIM), "lpv": (n, MAX_DIM), "last": (n, MAX_DIM),
            "pend_t": (n, cap), "pend_v": (n, cap, MAX_DIM), "pend_ok": (n, cap),
            "scratch": (N_SCRATCH,), "typ": (n,), "dims": (n,), "ticks": (n,),
            "flags": (n, 2), "pend_meta": (n, 2), "counters": (n, N_COUNTERS), "pos": (2,)}


@numba.njit(cache=True)
def suite_kernel(t0, dt, nodes, derivs, thrust, F, I, normals, unif, noise_scale,
                 out_sensor, out_t, out_value, out_valid):
    """Unpack the buffers (views, no copies) and run :func:`_suite_body`."""
    n, cap = I[0], I[1]
    o = I[2:]
    lvl = F[o[0]:o[0] + n * N_LVL].reshape((n, N_LVL))
    comp = F[o[1]:o[1] + n * N_COMP * MAX_DIM].reshape((n, N_COMP, MAX_DIM))
    sp = F[o[2]:o[2] + n * N_SP].reshape((n, N_SP))
    drift = F[o[3]:o[3] + n * MAX_DIM].reshape((n, MAX_DIM))
    lpv = F[o[4]:o[4] + n * MAX_DIM].reshape((n, MAX_DIM))
    last = F[o[5]:o[5] + n * MAX_DIM].reshape((n, MAX_DIM))
    pend_t = F[o[6]:o[6] + n * cap].reshape((n, cap))
    pend_v = F[o[7]:o[7] + n * cap * MAX_DIM].reshape((n, cap, MAX_DIM))
    pend_ok = F[o[8]:o[8] + n * cap].reshape((n, cap))
    scratch = F[o[9]:o[9] + N_SCRATCH]
    typ = I[o[10]:o[10] + n]
    dims = I[o[11]:o[11] + n]
    ticks = I[o[12]:o[12] + n]
    flags = I[o[13]:o[13] + 2 * n].reshape((n, 2))
    pend_meta = I[o[14]:o[14] + 2 * n].reshape((n, 2))
    counters = I[o[15]:o[15] + n * N_COUNTERS].reshape((n, N_COUNTERS))
    pos = I[o[16]:o[16] + 2]
    return _suite_body(t0, dt, nodes, derivs, thrust, typ, dims, lvl, comp, sp, ticks, drift,
                       lpv, flags, last, pend_t, pend_v, pend_ok, pend_meta, counters,
                       normals, unif, pos, noise_scale, scratch, out_sensor, out_t,
                       out_value, out_valid)


@numba.njit(cache=True)
def _suite_body(t0, dt, nodes, derivs, thrust, typ, dims, lvl, comp, sp,
                ticks, drift, lpv, flags, last, pend_t, pend_v, pend_ok, pend_meta,
                counters, normals, unif, pos, noise_scale, scratch,
                out_sensor, out_t, out_value, out_valid):
    """Sample every sensor in [t0, t0 + dt) and write the delivered samples, sorted by
    time, into the ``out_*`` arrays; returns their number (-1: latency buffer full).

    Each sample: the true value at its tick (Hermite interpolation of the step's nodes),
    then the corruption chain (:func:`_add_errors`, :func:`_add_spikes`,
    :func:`_finish_sample`, :func:`_sample_valid`), then delivery now or, with a latency,
    through the sensor's ring (:mod:`kambara_env.sensors.delivery_kernels`).
    ``flags[i, 0]``: low-pass state initialised, ``flags[i, 1]``: ``last`` holds a value.
    ``pend_meta[i] = (head, count)`` of the latency ring of sensor i; ``pos`` = (next
    normal, next uniform) in the random buffers, which the caller keeps large enough.
    """
    k = nodes.shape[0] - 1
    hsub = dt / k
    end = t0 + dt
    s = scratch[0:12]
    d = scratch[12:24]
    tv = scratch[24:24 + MAX_DIM]
    y = scratch[24 + MAX_DIM:24 + 2 * MAX_DIM]
    n_out = 0
    for i in range(typ.shape[0]):
        rate = lvl[i, L_RATE]
        lat = lvl[i, L_LATENCY]
        m = dims[i]
        first = math.ceil((t0 - TIME_TOL) * rate)
        if ticks[i] < first:
            ticks[i] = first
        limit = (end - TIME_TOL) * rate
        while ticks[i] < limit:
            t = ticks[i] / rate
            ticks[i] += 1
            hermite_kernel(t, t0, hsub, nodes, derivs, s, d)
            ok = true_value(typ[i], sp[i], s, d, thrust, tv)
            counters[i, K_SAMPLES] += 1
            _add_errors(i, t, m, tv, y, lvl, comp[i], drift, lpv, flags, normals, pos,
                        noise_scale)
            _add_spikes(i, t, m, y, lvl, comp[i], unif, pos, counters)
            _finish_sample(i, t, m, y, lvl, comp[i], last, flags, counters)
            valid = _sample_valid(i, t, ok, lvl, unif, pos, counters)
            if valid:
                flags[i, 1] = 1
                for j in range(m):
                    last[i, j] = y[j]
            else:
                for j in range(m):
                    y[j] = np.nan
            if lat > 0.0:
                if not push_pending(i, t + lat, y, m, valid, pend_t, pend_v, pend_ok,
                                    pend_meta):
                    return -1
            else:
                n_out = emit(n_out, i, t, y, m, valid, out_sensor, out_t, out_value,
                             out_valid)
        if lat > 0.0:
            n_out = release_pending(n_out, i, m, end - TIME_TOL, pend_t, pend_v, pend_ok,
                                    pend_meta, out_sensor, out_t, out_value, out_valid)
    sort_by_time(n_out, out_sensor, out_t, out_value, out_valid)
    return n_out


@numba.njit(cache=True)
def _add_errors(i, t, m, tv, y, lvl, ci, drift, lpv, flags, normals, pos, noise_scale):
    """y = the reading of sensor ``i`` before spikes, saturation and quantisation: the true
    value ``tv`` low-passed (components with a filter), plus the bias, the drift's step
    (Gauss-Markov or random walk, clamped to its limit), the bias step inside its window
    and the white noise; draws one normal per drifting and per noisy component, in
    component order."""
    a = lvl[i, L_DRIFT_A]
    stepped = lvl[i, L_BSTEP_T] <= t < lvl[i, L_BSTEP_END]
    for j in range(m):
        if ci[C_LP, j] < 1.0:
            if flags[i, 0] == 0:
                lpv[i, j] = tv[j]
            else:
                lpv[i, j] += ci[C_LP, j] * (tv[j] - lpv[i, j])
            tv[j] = lpv[i, j]
        qd = ci[C_DRIFT_Q, j]
        if qd > 0.0 or a < 1.0:
            b = a * drift[i, j]
            if qd > 0.0:
                b += qd * noise_scale * normals[pos[0]]
                pos[0] += 1
            lim = ci[C_LIMIT, j]
            if lim > 0.0:
                b = min(max(b, -lim), lim)
            drift[i, j] = b
        v = tv[j] + ci[C_BIAS, j] + drift[i, j]
        if stepped:
            v += ci[C_BSTEP, j]
        if ci[C_NOISE, j] > 0.0:
            v += ci[C_NOISE, j] * noise_scale * normals[pos[0]]
            pos[0] += 1
        y[j] = v
    flags[i, 0] = 1


@numba.njit(cache=True)
def _add_spikes(i, t, m, y, lvl, ci, unif, pos, counters):
    """With a spike probability: one uniform per sample, whether or not the spike window
    is open (as ``base.py``); an outlier of +-``C_SPIKE`` on every component (one uniform
    each for the sign) when it falls below the probability inside the window."""
    if lvl[i, L_SPIKE_P] > 0.0:
        pos[1] += 1
        if unif[pos[1] - 1] < lvl[i, L_SPIKE_P] and (
                lvl[i, L_SPIKE_T0] <= t < lvl[i, L_SPIKE_T1]):
            counters[i, K_SPIKES] += 1
            for j in range(m):
                sign = 1.0 if unif[pos[1]] < 0.5 else -1.0
                pos[1] += 1
                y[j] += sign * ci[C_SPIKE, j]


@numba.njit(cache=True)
def _finish_sample(i, t, m, y, lvl, ci, last, flags, counters):
    """Wrap, saturate and quantise every component (:func:`_finish_component`), then a
    stuck output inside its window: the configured value, or the last valid one."""
    any_sat = False
    for j in range(m):
        y[j], sat = _finish_component(y[j], ci, j)
        any_sat = any_sat or sat
    if any_sat:
        counters[i, K_SATURATED] += 1
    if lvl[i, L_STUCK_T] <= t < lvl[i, L_STUCK_END]:
        counters[i, K_STUCK] += 1
        if lvl[i, L_STUCK_HAS] > 0.5:
            for j in range(m):
                y[j] = ci[C_STUCK, j]
        elif flags[i, 1] == 1:
            for j in range(m):
                y[j] = last[i, j]


@numba.njit(cache=True)
def _sample_valid(i, t, ok, lvl, unif, pos, counters) -> bool:
    """False for a dropped sample (one uniform per sample with a dropout probability,
    dropped below it inside the window) or an invalid one (the physics said so, e.g. the
    TCM2's field out of range, or inside the invalid window)."""
    if lvl[i, L_DROP_P] > 0.0:
        pos[1] += 1
        if unif[pos[1] - 1] < lvl[i, L_DROP_P] and (
                lvl[i, L_DROP_T0] <= t < lvl[i, L_DROP_T1]):
            counters[i, K_DROPOUTS] += 1
            return False
    if not ok or lvl[i, L_INV_T0] <= t < lvl[i, L_INV_T1]:
        counters[i, K_INVALID] += 1
        return False
    return True
