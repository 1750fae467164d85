"""The compiled kernel of :mod:`kambara_env.fusion.compiled`: one call fuses a control step's
samples for the ``kf`` estimator (see that module for the method, the packing of the
buffers and the cache caveat)."""

from __future__ import annotations

import math

import numba

from estimators import kernels as _k
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, RATES

MAX_DIM = SK.MAX_DIM
MAX_TABLE = 4096
"""Largest number of grid intervals tabulated; beyond it the Python path is used."""
GRID_RTOL = 1e-9
"""Relative tolerance for a period to count as an integer multiple of the grid step."""
_K_TOL = 1e-6
"""Tolerance, in grid steps, for an interval of a step to count as on the grid."""

# Kernel return codes (besides 0 = done).
ERR_OFF_GRID = 1
"""An interval of this step is not on the grid; nothing was changed."""
ERR_U_NONFINITE = 2
"""The thrust is not finite (the Python path raises)."""
ERR_Z_NONFINITE = 3
"""A valid sample is not finite (the Python path raises)."""

F_FIELDS = ("ftab", "qtab", "gb0", "gd", "hbase", "rbase", "fbias", "mount", "aang", "bang",
            "gates", "consts", "xinit", "p0r", "xgood", "work", "bmat", "zb", "hb", "rb",
            "db", "yb", "sb", "kb", "rot4", "xsave", "psave")
I_FIELDS = ("typ", "dims", "nb", "bch", "bcol", "hoff", "out", "events", "blk")
N_HEAD = 8 + len(F_FIELDS) + len(I_FIELDS)
# consts: inverse mass, gravity, grid step, NIS sum (out), last NIS (out)
C_INV_MASS, C_G, C_DELTA, C_NIS_SUM, C_LAST_NIS = range(5)
N_CONSTS = 5
# out: gated, resets, updates made (incl. gated), reset events, accepted updates,
# degrees of freedom of the accepted updates, sample row of an error
O_GATED, O_RESETS, O_STEPS, O_EVENTS, O_UPDATES, O_DOF, O_ROW = range(7)
N_OUT = 8




_TWO_PI = 2.0 * math.pi


@numba.njit(cache=True, inline="always")
def _wrap(a):
    """``estimators.wrap_to_pi`` for a scalar: ((a + pi) mod 2 pi) - pi."""
    return (a + math.pi) % _TWO_PI - math.pi


@numba.njit(cache=True, inline="always")
def _rotation(phi, theta, psi, rot4):
    """R = Rz Ry Rx into rot4[0] and dR/dphi, dR/dtheta, dR/dpsi into rot4[1:4]."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    R = rot4[0]
    R[0, 0], R[0, 1], R[0, 2] = ct * cp, st * sf * cp - cf * sp, sf * sp + st * cf * cp
    R[1, 0], R[1, 1], R[1, 2] = ct * sp, cf * cp + st * sf * sp, st * cf * sp - sf * cp
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf
    # Rz Ry dRx
    D = rot4[1]
    D[0, 0], D[0, 1], D[0, 2] = 0.0, st * cf * cp + sf * sp, -st * sf * cp + cf * sp
    D[1, 0], D[1, 1], D[1, 2] = 0.0, -sf * cp + st * cf * sp, -st * sf * sp - cf * cp
    D[2, 0], D[2, 1], D[2, 2] = 0.0, ct * cf, -ct * sf
    # Rz dRy Rx
    D = rot4[2]
    D[0, 0], D[0, 1], D[0, 2] = -st * cp, ct * sf * cp, ct * cf * cp
    D[1, 0], D[1, 1], D[1, 2] = -st * sp, ct * sf * sp, ct * cf * sp
    D[2, 0], D[2, 1], D[2, 2] = -ct, -st * sf, -st * cf
    # dRz Ry Rx
    D = rot4[3]
    D[0, 0], D[0, 1], D[0, 2] = -ct * sp, -st * sf * sp - cf * cp, sf * cp - st * cf * sp
    D[1, 0], D[1, 1], D[1, 2] = ct * cp, -cf * sp + st * sf * cp, sf * sp + st * cf * cp
    D[2, 0], D[2, 1], D[2, 2] = 0.0, 0.0, 0.0


_TROUBLE = 100
"""_update / _fuse_loop in fast mode: something may differ from the checked path."""


@numba.njit(cache=True, inline="always")
def _grid_index(h, delta, kmax):
    """k with h = k delta (within _K_TOL), or -1."""
    q = h / delta
    k = int(math.floor(q + 0.5))
    if abs(q - k) > _K_TOL or k < 0 or k > kmax:
        return -1
    return k


@numba.njit(cache=True, inline="always")
def _reset(x, P, xgood, xinit, p0r):
    """FilterBookkeeping._diverged (reset mode): the last good estimate, P0_reset."""
    n = x.shape[0]
    for i in range(n):
        x[i] = xgood[i] if math.isfinite(xgood[i]) else xinit[i]
        for j in range(n):
            P[i, j] = p0r[i, j]


@numba.njit(cache=True, inline="always")
def _predict(k, x, P, thrust, ftab, qtab, gb0, gd, consts, xinit, p0r, xgood, work, bmat,
             rot4, out, events, fast, blk):
    """StateEstimator.predict (kf) over k grid steps; False if the thrust is not finite
    or (``fast``: block-structured F, no health check) anything looks wrong."""
    n = x.shape[0]
    inv_m = consts[C_INV_MASS]
    _rotation(x[6], x[8], x[10], rot4)
    R = rot4[0]
    # B = Gamma B_c(R(x_hat)) = Gamma b_nd + Gamma[:, DDX] B_rot
    g0, gk = gb0[k], gd[k]
    for i in range(n):
        for j in range(N_THRUST):
            bmat[i, j] = g0[i, j]
        for q in range(3):
            gq = gk[i, q]
            if gq != 0.0:
                c0 = R[q, 0] * inv_m
                c2 = -R[q, 2] * inv_m
                bmat[i, 0] += gq * c0
                bmat[i, 1] += gq * c0
                bmat[i, 2] += gq * c2
                bmat[i, 3] += gq * c2
                bmat[i, 4] += gq * c2
    for i in range(n):
        xgood[i] = x[i]
    if fast:
        status = _k.kf_predict_block2(x, P, ftab[k], bmat, thrust, qtab[k], work, blk)
        if status != _k.STATUS_OK or not _k.kf_diag_ok(P):
            return False
        x[10] = _wrap(x[10])
        return True
    status = _k.kf_predict(x, P, ftab[k], bmat, thrust, qtab[k], work)
    if status != _k.STATUS_OK:
        if status == _k.STATUS_U_NONFINITE:
            return False
        _reset(x, P, xgood, xinit, p0r)
        e = out[O_EVENTS]
        events[e, 0], events[e, 1], events[e, 2] = out[O_STEPS], 0, status
        out[O_EVENTS] += 1
        out[O_RESETS] += 1
    x[10] = _wrap(x[10])
    return True


@numba.njit(cache=True, inline="always")
def _update(i, vals, x, P, thrust, sens, params, bufs, consts, xinit, p0r, xgood, work, rot4,
            joseph, symmetrize, out, events, fast):
    """StateEstimator.update / _kf_update (kf) for one sample of sensor i; returns the
    kf_update status, or (``fast``: no health check) ``_TROUBLE`` where the checked
    update could differ. (Tuples of arrays: an inlined call takes at most 30 arguments.)"""
    typ, dims, nb, bch, bcol = sens
    hbase, rbase, fbias, mount, aang, bang, gates = params
    zb, hb, rb, db, yb, sb, kb = bufs
    n = x.shape[0]
    l = dims[i]
    t = typ[i]
    z = zb[:l]
    H = hb[:l * n].reshape((l, n))
    Rm = rb[:l * l].reshape((l, l))
    D = db[:l * N_THRUST].reshape((l, N_THRUST))
    y = yb[:l]
    S = sb[:l * l].reshape((l, l))
    K = kb[:n * l].reshape((n, l))
    for r in range(l):
        z[r] = vals[r] - fbias[i, r]
        for c in range(n):
            H[r, c] = hbase[i, r, c]
        for c in range(l):
            Rm[r, c] = rbase[i, r, c]
        for c in range(N_THRUST):
            D[r, c] = 0.0
    if t == SK.T_TCM2 or t == SK.T_DGS3:
        for j in range(3):
            idx = 6 + 2 * j
            z[j] = x[idx] + _wrap(z[j] - x[idx])
    else:
        _rotation(x[6], x[8], x[10], rot4)
        R = rot4[0]
        r0, r1, r2 = mount[i, 0], mount[i, 1], mount[i, 2]
        if t == SK.T_DEPTH:
            cx = 0.0
            for q in range(3):
                dr = rot4[q + 1]
                cq = dr[2, 0] * r0 + dr[2, 1] * r1 + dr[2, 2] * r2
                H[0, 6 + 2 * q] += cq
                cx += cq * x[6 + 2 * q]
            z[0] += cx - (R[2, 0] * r0 + R[2, 1] * r1 + R[2, 2] * r2)
        else:
            a = 3 if t == SK.T_MOTIONPAK else 0
            wx, wy, wz = x[RATES[0]], x[RATES[1]], x[RATES[2]]
            has_offset = True
            ox, oy, oz = 0.0, 0.0, 0.0
            sign = -1.0
            if t == SK.T_ACCEL or t == SK.T_MOTIONPAK:
                al0 = 0.0
                al1 = 0.0
                al2 = 0.0
                for j in range(N_STATE):
                    al0 += aang[0, j] * x[j]
                    al1 += aang[1, j] * x[j]
                    al2 += aang[2, j] * x[j]
                for j in range(N_THRUST):
                    al0 += bang[0, j] * thrust[j]
                    al1 += bang[1, j] * thrust[j]
                    al2 += bang[2, j] * thrust[j]
                # w x r, then w x (w x r), and alpha x r
                cx, cy, cz = wy * r2 - wz * r1, wz * r0 - wx * r2, wx * r1 - wy * r0
                b0 = z[a] - (al1 * r2 - al2 * r1) - (wy * cz - wz * cy)
                b1 = z[a + 1] - (al2 * r0 - al0 * r2) - (wz * cx - wx * cz)
                b2 = z[a + 2] - (al0 * r1 - al1 * r0) - (wx * cy - wy * cx)
                oz = consts[C_G]
                inv_m = consts[C_INV_MASS]
                for q in range(3):
                    D[a + q, 0] = R[q, 0] * inv_m
                    D[a + q, 1] = R[q, 0] * inv_m
                    for j in range(2, 5):
                        D[a + q, j] = -R[q, 2] * inv_m
            elif t == SK.T_DVL:
                b0 = z[0] - (wy * r2 - wz * r1)
                b1 = z[1] - (wz * r0 - wx * r2)
                b2 = z[2] - (wx * r1 - wy * r0)
            else:  # usbl
                b0, b1, b2 = r0, r1, r2
                has_offset = False
                sign = 1.0
            cpl = work[0, 0]  # 9 scratch entries (work is free until kf_update)
            for q in range(3):
                dr = rot4[q + 1]
                for p in range(3):
                    cpl[3 * p + q] = dr[p, 0] * b0 + dr[p, 1] * b1 + dr[p, 2] * b2
            if not has_offset:
                for p in range(3):
                    z[p] = z[p] - (R[p, 0] * r0 + R[p, 1] * r1 + R[p, 2] * r2)
            else:
                z[a] = (R[0, 0] * b0 + R[0, 1] * b1 + R[0, 2] * b2) + ox
                z[a + 1] = (R[1, 0] * b0 + R[1, 1] * b1 + R[1, 2] * b2) + oy
                z[a + 2] = (R[2, 0] * b0 + R[2, 1] * b1 + R[2, 2] * b2) + oz
                T = work[1]  # R_sub rotated: R Rs R'
                for p in range(3):
                    for q in range(3):
                        s = 0.0
                        for j in range(3):
                            s += R[p, j] * rbase[i, a + j, a + q]
                        T[p, q] = s
                for p in range(3):
                    for q in range(3):
                        s = 0.0
                        for j in range(3):
                            s += T[p, j] * R[q, j]
                        Rm[a + p, a + q] = s
            for p in range(3):
                cx = 0.0
                for q in range(3):
                    H[a + p, 6 + 2 * q] += sign * cpl[3 * p + q]
                    cx += cpl[3 * p + q] * x[6 + 2 * q]
                z[a + p] += sign * cx
            if has_offset:
                for c in range(nb[i]):
                    ch = bch[i, c]
                    if a <= ch < a + 3:
                        for p in range(3):
                            H[a + p, bcol[i, c]] = R[p, ch - a]
    for r in range(n):
        xgood[r] = x[r]
    if fast:
        nis, status = _k.kf_update_unchecked(x, P, z, H, D, thrust, Rm, y, S, K, work,
                                             gates[l], joseph, symmetrize)
        if status != _k.STATUS_GATED and (status != _k.STATUS_OK or not _k.kf_diag_ok(P)):
            return _TROUBLE
    else:
        nis, status = _k.kf_update(x, P, z, H, D, thrust, Rm, y, S, K, work, gates[l],
                                   joseph, symmetrize)
    out[O_STEPS] += 1
    consts[C_LAST_NIS] = nis
    if status == _k.STATUS_OK:
        if math.isfinite(nis):
            consts[C_NIS_SUM] += nis
            out[O_DOF] += l
            out[O_UPDATES] += 1
    elif status == _k.STATUS_GATED:
        out[O_GATED] += 1
    elif status == _k.STATUS_Z_NONFINITE or status == _k.STATUS_U_NONFINITE:
        out[O_STEPS] -= 1
        return status
    else:
        _reset(x, P, xgood, xinit, p0r)
        e = out[O_EVENTS]
        events[e, 0], events[e, 1], events[e, 2] = out[O_STEPS], 1, status
        out[O_EVENTS] += 1
        out[O_RESETS] += 1
    return status


@numba.njit(cache=True)
def fuse_kernel(t, dt, thrust, n_samples, sensor_idx, times, values, valid, x, P, held, F, I):
    """Fuse the step's samples (rows ``[:n_samples]``, sorted by time) into ``x``, ``P``
    and predict to ``t + dt``; returns 0 or an ``ERR_*`` code (module docstring).

    The buffers ``F``/``I`` are :class:`CompiledFusion`'s; ``held`` (length 0: none)
    receives the valid samples at each sensor's offset.
    """
    n, ns, k1, cap = I[0], I[1], I[2], I[3]
    joseph, symmetrize = I[4] != 0, I[5] != 0
    o = I[8:]
    ftab = F[o[0]:o[0] + k1 * n * n].reshape((k1, n, n))
    qtab = F[o[1]:o[1] + k1 * n * n].reshape((k1, n, n))
    gb0 = F[o[2]:o[2] + k1 * n * N_THRUST].reshape((k1, n, N_THRUST))
    gd = F[o[3]:o[3] + k1 * n * 3].reshape((k1, n, 3))
    hbase = F[o[4]:o[4] + ns * MAX_DIM * n].reshape((ns, MAX_DIM, n))
    rbase = F[o[5]:o[5] + ns * MAX_DIM * MAX_DIM].reshape((ns, MAX_DIM, MAX_DIM))
    fbias = F[o[6]:o[6] + ns * MAX_DIM].reshape((ns, MAX_DIM))
    mount = F[o[7]:o[7] + ns * 3].reshape((ns, 3))
    aang = F[o[8]:o[8] + 3 * N_STATE].reshape((3, N_STATE))
    bang = F[o[9]:o[9] + 3 * N_THRUST].reshape((3, N_THRUST))
    gates = F[o[10]:o[10] + MAX_DIM + 1]
    consts = F[o[11]:o[11] + N_CONSTS]
    xinit = F[o[12]:o[12] + n]
    p0r = F[o[13]:o[13] + n * n].reshape((n, n))
    xgood = F[o[14]:o[14] + n]
    work = F[o[15]:o[15] + 3 * n * n].reshape((3, n, n))
    bmat = F[o[16]:o[16] + n * N_THRUST].reshape((n, N_THRUST))
    zb = F[o[17]:o[17] + MAX_DIM]
    hb = F[o[18]:o[18] + MAX_DIM * n]
    rb = F[o[19]:o[19] + MAX_DIM * MAX_DIM]
    db = F[o[20]:o[20] + MAX_DIM * N_THRUST]
    yb = F[o[21]:o[21] + MAX_DIM]
    sb = F[o[22]:o[22] + MAX_DIM * MAX_DIM]
    kb = F[o[23]:o[23] + n * MAX_DIM]
    rot4 = F[o[24]:o[24] + 36].reshape((4, 3, 3))
    nf = len(F_FIELDS)
    typ = I[o[nf]:o[nf] + ns]
    dims = I[o[nf + 1]:o[nf + 1] + ns]
    nb = I[o[nf + 2]:o[nf + 2] + ns]
    bch = I[o[nf + 3]:o[nf + 3] + ns * MAX_DIM].reshape((ns, MAX_DIM))
    bcol = I[o[nf + 4]:o[nf + 4] + ns * MAX_DIM].reshape((ns, MAX_DIM))
    hoff = I[o[nf + 5]:o[nf + 5] + ns]
    out = I[o[nf + 6]:o[nf + 6] + N_OUT]
    events = I[o[nf + 7]:o[nf + 7] + cap * 3].reshape((cap, 3))
    for j in range(N_OUT):
        out[j] = 0
    consts[C_NIS_SUM] = 0.0
    delta = consts[C_DELTA]
    kmax = k1 - 1
    # every interval on the grid? (checked before anything changes)
    tf = t
    for r in range(n_samples):
        if not valid[r]:
            continue
        if times[r] > tf + 1e-12:
            if _grid_index(times[r] - tf, delta, kmax) < 0:
                return ERR_OFF_GRID
            tf = times[r]
    if _grid_index(t + dt - tf, delta, kmax) < 0:
        return ERR_OFF_GRID
    hold = held.shape[0] > 0
    sens = (typ, dims, nb, bch, bcol)
    params = (hbase, rbase, fbias, mount, aang, bang, gates)
    bufs = (zb, hb, rb, db, yb, sb, kb)
    xsave = F[o[25]:o[25] + n]
    psave = F[o[26]:o[26] + n * n].reshape((n, n))
    blk = I[o[nf + 8]:o[nf + 8] + n * 2].reshape((n, 2))
    # fast pass (block-structured F): no covariance health check per call, one full
    # check at the end; at the first sign of trouble the step is undone and re-run with
    # the checked calls (the module docstring)
    fast = I[6] != 0
    if fast:
        for i in range(n):
            xsave[i] = x[i]
            for j in range(n):
                psave[i, j] = P[i, j]
    while True:
        for j in range(N_OUT):
            out[j] = 0
        consts[C_NIS_SUM] = 0.0
        trouble = False
        tf = t
        for r in range(n_samples):
            if not valid[r]:
                continue
            if times[r] > tf + 1e-12:
                k = _grid_index(times[r] - tf, delta, kmax)
                if not _predict(k, x, P, thrust, ftab, qtab, gb0, gd, consts, xinit, p0r,
                                xgood, work, bmat, rot4, out, events, fast, blk):
                    if not fast:
                        return ERR_U_NONFINITE
                    trouble = True
                    break
                tf = times[r]
            i = sensor_idx[r]
            status = _update(i, values[r], x, P, thrust, sens, params, bufs, consts, xinit,
                             p0r, xgood, work, rot4, joseph, symmetrize, out, events, fast)
            if status == _TROUBLE:
                trouble = True
                break
            if status == _k.STATUS_Z_NONFINITE:
                out[O_ROW] = r
                return ERR_Z_NONFINITE
            if status == _k.STATUS_U_NONFINITE:
                return ERR_U_NONFINITE
            if hold:
                h0 = hoff[i]
                for j in range(dims[i]):
                    held[h0 + j] = values[r, j]
        if not trouble:
            k = _grid_index(t + dt - tf, delta, kmax)
            if not _predict(k, x, P, thrust, ftab, qtab, gb0, gd, consts, xinit, p0r, xgood,
                            work, bmat, rot4, out, events, fast, blk):
                if not fast:
                    return ERR_U_NONFINITE
                trouble = True
        if not trouble and (not fast or _k.kf_health(x, P, work) == _k.STATUS_OK):
            return 0
        for i in range(n):
            x[i] = xsave[i]
            for j in range(n):
                P[i, j] = psave[i, j]
        fast = False
