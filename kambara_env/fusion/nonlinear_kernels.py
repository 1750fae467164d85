"""The compiled EKF of :class:`~kambara_env.fusion.estimation.StateEstimator` (``ekf``)
and what it shares with the UKF (:mod:`kambara_env.fusion.unscented_kernels`): one
predict and one update, on the records of :mod:`kambara_env.fusion.nonlinear` (the
``kf``'s records of :mod:`kambara_env.fusion.records` with the nonlinear model's fields
added). The step driver that calls them is the ``kf``'s
(:func:`kambara_env.fusion.kernels.fuse_kernel`, dispatching on the record type).

They do what the Python reference does with :class:`estimators.ExtendedKalmanFilter`
and :class:`estimators.UnscentedKalmanFilter` on the estimator's transition and
measurement callables:

* transition: one RK4 step of the believed vehicle over the interval h
  (:func:`~kambara_env.vehicle.dynamics.rk4_kernel`), bias states times their decay;
  Q and the decay from the estimator's tabulated ``_augmented_interval``;
* EKF: F = I + A h + (A h)^2 / 2 with A the analytic Jacobian of the ground-frame
  derivative (:func:`~kambara_env.vehicle.dynamics.jacobian_kernel`), P <- F P F' + Q;
  the update linearises each sensor's own h
  (:mod:`kambara_env.sensors.model_kernels`: analytic dh/ds where it exists, else
  central differences) and runs the Joseph-form Cholesky update of
  :func:`~kambara_env.fusion.kalman_kernels.kalman_update` on the wrapped innovation.

Statuses, gating, NIS bookkeeping and resets follow :mod:`kambara_env.fusion.update_kernels`.
Unchecked (``checked`` False) a call returns ``TROUBLE`` wherever the checked call could
differ; the step runner then re-runs the step checked.
"""

from __future__ import annotations

import math

import numba

from estimators import kernels as _k
from estimators.angles import wrap_angle
from kambara_env.fusion.health import S_FUSED, S_REJECTED
from kambara_env.fusion.kalman_kernels import innovation_nis, kalman_update
from kambara_env.fusion.records import (
    FLAG_JOSEPH,
    NIS_LAST,
    NIS_SUM,
    O_DOF,
    O_GATED,
    O_STEPS,
    O_UPDATES,
    REFCOUNTED_OPTIONS,
    TROUBLE,
    checked_status,
    record_reset,
)
from kambara_env.sensors import model_kernels as MK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, PSI, jacobian_kernel, rk4_kernel


@numba.njit(**REFCOUNTED_OPTIONS)
def thrust_ok(thrust):
    for j in range(N_THRUST):
        if not math.isfinite(thrust[j]):
            return False
    return True


@numba.njit(**REFCOUNTED_OPTIONS)
def transition(tab, st, s, h, k, thrust):
    """s <- f(s): RK4 of the vehicle states over ``h``, bias states decayed."""
    rk4_kernel(s, thrust, tab.c, h, st.rk)
    for i in range(N_STATE, s.shape[0]):
        s[i] *= tab.ftab[k, i, i]


@numba.njit(**REFCOUNTED_OPTIONS)
def measured_state(tab, st, i, s):
    """``st.sd`` = the vehicle state sensor ``i``'s sample was measured at: s[:12], or for
    a sensor delivered L s late e^{-A L} s[:12]
    (:meth:`~kambara_env.fusion.estimation.StateEstimator._measured_state`)."""
    D, sd = tab.delay[i], st.sd
    if tab.delayed[i] == 0:
        for a in range(N_STATE):
            sd[a] = s[a]
        return sd
    for a in range(N_STATE):
        v = 0.0
        for b in range(N_STATE):
            v += D[a, b] * s[b]
        sd[a] = v
    return sd


@numba.njit(**REFCOUNTED_OPTIONS)
def predicted(tab, st, i, s, thrust, out):
    """out[:m] = the sensor's h(s, u) at the measured state plus its bias states (sensor
    frame)."""
    MK.measurement(tab.typ[i], tab.sp[i], tab.fbias[i], tab.angle[i], tab.dims[i],
                   measured_state(tab, st, i, s), thrust, tab.c, st.mw, out)
    add_bias_states(tab, i, s, out)


@numba.njit(**REFCOUNTED_OPTIONS)
def add_bias_states(tab, i, s, out):
    """out += sensor ``i``'s bias states of ``s`` on their channels."""
    for c in range(tab.nb[i]):
        out[tab.bch[i, c]] += s[tab.bcol[i, c]]


@numba.njit(**REFCOUNTED_OPTIONS)
def _finite_status(st):
    """The finiteness part of the health check (the UKF update checks no more)."""
    x, P = st.x, st.P
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return _k.STATUS_X_NONFINITE
    for i in range(n):
        for j in range(n):
            if not math.isfinite(P[i, j]):
                return _k.STATUS_P_NONFINITE
    return _k.STATUS_OK


@numba.njit(**REFCOUNTED_OPTIONS)
def settle(st, step, status, checked, psd):
    """After a call: the health check of the filter's commit (``psd``: finite and
    positive semi-definite, else finite only; unchecked: every diagonal >= 0), then a
    non-OK status is a reset (checked) or ``TROUBLE`` (unchecked); heading wrapped."""
    if status == _k.STATUS_OK:
        if psd or not checked:
            status = checked_status(st, checked)
        else:
            status = _finite_status(st)
    if status != _k.STATUS_OK:
        if not checked:
            return TROUBLE
        record_reset(st, step, status)
    st.x[PSI] = wrap_angle(st.x[PSI])
    return _k.STATUS_OK


@numba.njit(**REFCOUNTED_OPTIONS)
def ekf_predict(tab, st, k, h, thrust, checked):
    """ExtendedKalmanFilter.predict over ``h`` (grid index ``k``); False if the thrust is
    not finite, or, unchecked, where the checked predict could differ."""
    x, P, F, W, fnz = st.x, st.P, st.F, st.W, st.fnz
    A = st.A
    n = x.shape[0]
    if not thrust_ok(thrust):
        return False
    for i in range(n):
        st.xgood[i] = x[i]
    jacobian_kernel(x, thrust, tab.c, st.jrot, A, st.Bj)
    for i in range(n):
        for j in range(n):
            F[i, j] = 0.0
        if i >= N_STATE:
            F[i, i] = tab.ftab[k, i, i]
    sq = W[0]  # a row of (A h)^2, over the nonzeros of A (a sparse model)
    for i in range(N_STATE):  # F = I + A h + (A h)^2 / 2
        for j in range(N_STATE):
            sq[j] = 0.0
        for q in range(N_STATE):
            a = A[i, q] * h
            if a != 0.0:
                for j in range(N_STATE):
                    sq[j] += a * (A[q, j] * h)
        for j in range(N_STATE):
            F[i, j] = ((1.0 if i == j else 0.0) + A[i, j] * h) + 0.5 * sq[j]
    for i in range(n):  # the nonzeros of each row of F (count last)
        cnt = 0
        for j in range(n):
            if F[i, j] != 0.0:
                fnz[i, cnt] = j
                cnt += 1
        fnz[i, n] = cnt
    for i in range(n):  # W = F P
        for j in range(n):
            s = 0.0
            for e in range(fnz[i, n]):
                c = fnz[i, e]
                s += F[i, c] * P[c, j]
            W[i, j] = s
    transition(tab, st, x, h, k, thrust)
    Q = tab.qtab[k]
    for i in range(n):  # P = W F' + Q, upper triangle mirrored
        for j in range(i, n):
            s = Q[i, j]
            for e in range(fnz[j, n]):
                c = fnz[j, e]
                s += W[i, c] * F[j, c]
            P[i, j] = s
            P[j, i] = s
    return settle(st, 0, _k.STATUS_OK, checked, True) == _k.STATUS_OK


@numba.njit(**REFCOUNTED_OPTIONS)
def book(st, l, nis, status, r):
    """The step's counters after an update of sample row ``r``, and the sample's NIS and
    health code (as :func:`update_kernels.update`)."""
    st.snis[r] = nis
    st.scode[r] = S_FUSED if status == _k.STATUS_OK else S_REJECTED
    out = st.out
    out[O_STEPS] += 1
    st.nis[NIS_LAST] = nis
    if status == _k.STATUS_OK:
        if math.isfinite(nis):
            st.nis[NIS_SUM] += nis
            out[O_DOF] += l
            out[O_UPDATES] += 1
    elif status == _k.STATUS_GATED:
        out[O_GATED] += 1


@numba.njit(**REFCOUNTED_OPTIONS)
def tested_only(st, r, nis):
    """An isolated sensor's sample (``st.iso``): its NIS recorded, nothing fused, no
    filter counter changed (:mod:`kambara_env.fusion.health`)."""
    st.snis[r] = nis
    st.scode[r] = S_REJECTED
    return _k.STATUS_GATED


@numba.njit(**REFCOUNTED_OPTIONS)
def sample_ok(tab, i, values, r):
    for p in range(tab.dims[i]):
        if not math.isfinite(values[r, p]):
            return False
    return True


@numba.njit(**REFCOUNTED_OPTIONS)
def ekf_update(tab, st, i, values, r, thrust, checked):
    """ExtendedKalmanFilter.update of sample row ``r`` of sensor ``i`` with the sensor's
    h and Jacobian (bias states appended); a status of :func:`update_kernels.update`."""
    x, H, z, zp, R = st.x, st.H, st.z, st.zp, st.R
    n, l = x.shape[0], tab.dims[i]
    if not sample_ok(tab, i, values, r):
        return _k.STATUS_Z_NONFINITE
    for c in range(n):
        st.xgood[c] = x[c]
    predicted(tab, st, i, x, thrust, zp)
    for p in range(l):
        for c in range(n):
            H[p, c] = 0.0
    MK.jacobian(tab.typ[i], tab.sp[i], tab.fbias[i], tab.angle[i], l,
                measured_state(tab, st, i, x), thrust, tab.c, H, st.D, st.mw)
    if tab.delayed[i] != 0:  # d h(D x) / dx = h'(D x) D
        D, row = tab.delay[i], st.hrow
        for p in range(l):
            for b in range(N_STATE):
                v = 0.0
                for a in range(N_STATE):
                    v += H[p, a] * D[a, b]
                row[b] = v
            for b in range(N_STATE):
                H[p, b] = row[b]
    for c in range(tab.nb[i]):
        H[tab.bch[i, c], tab.bcol[i, c]] = 1.0
    for p in range(l):  # kalman_update's y = z - H x is the wrapped residual
        y = values[r, p] - zp[p]
        if tab.angle[i, p] != 0:
            y = wrap_angle(y)
        for c in range(n):
            y += H[p, c] * x[c]
        z[p] = y
        for c in range(l):
            R[p, c] = tab.rbase[i, p, c]
        for c in range(N_THRUST):
            st.D[p, c] = 0.0
    if st.iso[i] != 0:
        nis, status = innovation_nis(st, l, thrust, tab.qd[i], tab.qv[i], tab.qrot[i])
        if status == _k.STATUS_U_NONFINITE:
            return status
        return tested_only(st, r, nis)
    nis, status = kalman_update(st, l, thrust, st.gates[l], st.flags[FLAG_JOSEPH] != 0,
                                tab.qd[i], tab.qv[i], tab.qrot[i])
    if status == _k.STATUS_U_NONFINITE:
        return status
    if status != _k.STATUS_OK and status != _k.STATUS_GATED and not checked:
        return TROUBLE
    book(st, l, nis, status, r)
    if status == _k.STATUS_GATED:
        return status
    if settle(st, 1, status, checked, True) == TROUBLE:
        return TROUBLE
    return status
