"""The compiled fusion step of :mod:`kambara_env.fusion.compiled`: one call of
:func:`fuse_kernel` fuses one control step's samples of one vehicle for the ``kf``
estimator (that module has the method; the update is in
:mod:`kambara_env.fusion.update_kernels`), and for the ``ekf`` and ``ukf`` on their
records (:mod:`kambara_env.fusion.nonlinear`): :func:`filter_predict` and
:func:`filter_update` pick the filter's predict and update from the record type when
numba compiles the step, so the sample loop is written once.

The vehicle's state and the shared tables are the records of
:mod:`kambara_env.fusion.records`; the predict uses the 1x1 / 2x2 block structure of
the tabulated F (the linear model couples each position or angle with its rate only;
the bias states are diagonal), with a dense fallback.
"""

from __future__ import annotations

import math

import numba
from numba.extending import overload

from estimators import kernels as _k
from estimators.angles import wrap_angle
from kambara_env.fusion.adaptive_noise import AQC_ON, adapt_note, adapt_predict, add_scaled
from kambara_env.fusion.health import S_NONE
from kambara_env.fusion.linear_kf import body_thrust_gain
from kambara_env.fusion.nonlinear_kernels import ekf_predict, ekf_update
from kambara_env.fusion.process_noise import (
    TD_LINEARISED,
    TD_OFF,
    add_thrust_direction,
    midpoint_angles,
    thrust_direction_terms,
    thrusting,
)
from kambara_env.fusion.records import (
    C_DELTA,
    C_INV_MASS,
    C_QTHR,
    ERR_OFF_GRID,
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    FASTMATH,
    N_OUT,
    NIS_SUM,
    O_ROW,
    TROUBLE,
    checked_status,
    record_reset,
    refresh_rotation,
)
from kambara_env.fusion.unscented_kernels import ukf_predict, ukf_update
from kambara_env.fusion.update_kernels import update
from kambara_env.vehicle.dynamics import N_THRUST, rotation_partials_kernel

MAX_TABLE = 4096
"""Largest number of grid intervals tabulated; beyond it the Python path is used."""
GRID_RTOL = 1e-9
"""Relative tolerance for a period to count as an integer multiple of the grid step."""
_K_TOL = 1e-6
"""Tolerance, in grid steps, for an interval of a step to count as on the grid."""


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _grid_index(h, delta, kmax):
    """k with h = k delta (within _K_TOL), or -1."""
    q = h / delta
    k = int(math.floor(q + 0.5))
    if abs(q - k) > _K_TOL or k < 0 or k > kmax:
        return -1
    return k


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _covariance_predict_blocks(tab, st, k):
    """P <- F P F' + Q for F made of 1x1 / 2x2 diagonal blocks: each block of P maps to
    itself, F_I P_IJ F_J' + Q_IJ, so P is updated in place, upper blocks mirrored."""
    blocks = tab.blocks
    ftab = tab.ftab
    qtab = tab.qtab
    P = st.P
    nb = tab.nblocks
    for bi in range(nb):
        a, b = blocks[bi, 0], blocks[bi, 1]
        faa = ftab[k, a, a]
        fab = ftab[k, a, b] if b >= 0 else 0.0
        fba = ftab[k, b, a] if b >= 0 else 0.0
        fbb = ftab[k, b, b] if b >= 0 else 0.0
        for bj in range(bi, nb):
            c, d = blocks[bj, 0], blocks[bj, 1]
            fcc = ftab[k, c, c]
            fcd = ftab[k, c, d] if d >= 0 else 0.0
            fdc = ftab[k, d, c] if d >= 0 else 0.0
            fdd = ftab[k, d, d] if d >= 0 else 0.0
            pac = P[a, c]
            pad = P[a, d] if d >= 0 else 0.0
            pbc = P[b, c] if b >= 0 else 0.0
            pbd = P[b, d] if b >= 0 and d >= 0 else 0.0
            # T = F_I P_IJ, then T F_J'
            tac, tad = faa * pac + fab * pbc, faa * pad + fab * pbd
            tbc, tbd = fba * pac + fbb * pbc, fba * pad + fbb * pbd
            nac = tac * fcc + tad * fcd + qtab[k, a, c]
            P[a, c] = nac
            P[c, a] = nac
            if d >= 0:
                nad = tac * fdc + tad * fdd + qtab[k, a, d]
                P[a, d] = nad
                P[d, a] = nad
            if b >= 0:
                nbc = tbc * fcc + tbd * fcd + qtab[k, b, c]
                P[b, c] = nbc
                P[c, b] = nbc
            if b >= 0 and d >= 0:
                nbd = tbc * fdc + tbd * fdd + qtab[k, b, d]
                P[b, d] = nbd
                P[d, b] = nbd


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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


def filter_predict(tab, st, k, h, thrust, checked):
    """The predict over ``h`` = ``k`` grid steps of the filter ``tab`` holds the tables
    of: :func:`predict` (``kf`` records), or the ``ekf``'s / ``ukf``'s (records with the
    nonlinear fields, by ``tab.kind``; nothing over h = 0). Compiled code only."""
    raise NotImplementedError("filter_predict is called from compiled code only")


@overload(filter_predict, jit_options={"fastmath": FASTMATH, "error_model": "numpy"})
def _filter_predict(tab, st, k, h, thrust, checked):
    if "kind" not in tab.fields:
        return lambda tab, st, k, h, thrust, checked: predict(tab, st, k, thrust, checked)

    def nonlinear(tab, st, k, h, thrust, checked):
        if h == 0.0:  # the protocol's predict(thrust, 0) changes nothing
            return True
        if tab.kind == 0:
            return ekf_predict(tab, st, k, h, thrust, checked)
        return ukf_predict(tab, st, k, h, thrust, checked)
    return nonlinear


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def filter_step_predict(tab, st, k, h, thrust, checked):
    """Every predict of the sample loop: the adaptive process noise's factor
    (:func:`~kambara_env.fusion.adaptive_noise.adapt_predict`), the filter's predict
    (:func:`filter_predict`), then that factor times the ceiling's Q of the interval and,
    while thrusting, the ``q_thrusting`` floor's
    (:func:`~kambara_env.fusion.process_noise.thrusting_noise`)."""
    beta = adapt_predict(st.aq, tab.aqc, h)
    if not filter_predict(tab, st, k, h, thrust, checked):
        return False
    if beta > 0.0:
        add_scaled(st.P, tab.qadd[k], beta)
    if tab.consts[C_QTHR] > 0.0 and thrusting(thrust):
        add_scaled(st.P, tab.qthr[k], 1.0)
    return True


def filter_update(tab, st, i, values, r, thrust, checked):
    """The update with sample row ``r`` of sensor ``i``, as :func:`filter_predict`
    chooses: :func:`~kambara_env.fusion.update_kernels.update` or the ``ekf``'s /
    ``ukf``'s. Compiled code only."""
    raise NotImplementedError("filter_update is called from compiled code only")


@overload(filter_update, jit_options={"fastmath": FASTMATH, "error_model": "numpy"})
def _filter_update(tab, st, i, values, r, thrust, checked):
    if "kind" not in tab.fields:
        return lambda tab, st, i, values, r, thrust, checked: update(tab, st, i, values, r,
                                                                     thrust, checked)

    def nonlinear(tab, st, i, values, r, thrust, checked):
        if tab.kind == 0:
            return ekf_update(tab, st, i, values, r, thrust, checked)
        return ukf_update(tab, st, i, values, r, thrust, checked)
    return nonlinear


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _on_grid(tab, t, dt, n_samples, times, valid):
    """True if every interval of the step is a multiple of the grid step."""
    consts = tab.consts
    ftab = tab.ftab
    delta, kmax = consts[C_DELTA], ftab.shape[0] - 1
    tf = t
    for r in range(n_samples):
        if valid[r] and times[r] > tf + 1e-12:
            if _grid_index(times[r] - tf, delta, kmax) < 0:
                return False
            tf = times[r]
    return _grid_index(t + dt - tf, delta, kmax) >= 0


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _run(tab, st, t, dt, thrust, n_samples, sensor_idx, times, values, valid, held,
         checked):
    """One pass over the step's samples; 0, an ``ERR_*`` code, or ``TROUBLE``."""
    consts = tab.consts
    ftab = tab.ftab
    dims = tab.dims
    hoff = tab.hoff
    out = st.out
    nis = st.nis
    for j in range(N_OUT):
        out[j] = 0
    nis[NIS_SUM] = 0.0
    for r in range(n_samples):
        st.scode[r] = S_NONE
        st.snis[r] = math.nan
    delta, kmax = consts[C_DELTA], ftab.shape[0] - 1
    tf = t
    for r in range(n_samples):
        if not valid[r]:
            continue
        if times[r] > tf + 1e-12:
            h = times[r] - tf
            if not filter_step_predict(tab, st, _grid_index(h, delta, kmax), h, thrust,
                                       checked):
                return ERR_U_NONFINITE if checked else TROUBLE
            tf = times[r]
        i = sensor_idx[r]
        status = filter_update(tab, st, i, values, r, thrust, checked)
        if status == TROUBLE:
            return TROUBLE
        if status == _k.STATUS_Z_NONFINITE:
            out[O_ROW] = r
            return ERR_Z_NONFINITE
        if status == _k.STATUS_U_NONFINITE:
            return ERR_U_NONFINITE
        if tab.aqc[AQC_ON] != 0.0:  # every sample's NIS, fused, gated or only tested
            adapt_note(st.aq, i, st.snis[r], dims[i], st.gates[dims[i]])
        if held.shape[0] > 0:
            for j in range(dims[i]):
                held[hoff[i] + j] = values[r, j]
    h = t + dt - tf
    if not filter_step_predict(tab, st, _grid_index(h, delta, kmax), h, thrust, checked):
        return ERR_U_NONFINITE if checked else TROUBLE
    if not checked and checked_status(st, True) != _k.STATUS_OK:
        return TROUBLE
    return 0


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def save_estimate(st):
    """x, P into ``st.xsave``, ``st.psave`` (before the unchecked pass of a step)."""
    n = st.x.shape[0]
    for i in range(st.aq.shape[0]):
        st.aqsave[i] = st.aq[i]
    for i in range(n):
        st.xsave[i] = st.x[i]
        for j in range(n):
            st.psave[i, j] = st.P[i, j]


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def restore_estimate(st):
    """Undo the unchecked pass: x, P from :func:`save_estimate`'s copy."""
    n = st.x.shape[0]
    for i in range(st.aq.shape[0]):
        st.aq[i] = st.aqsave[i]
    for i in range(n):
        st.x[i] = st.xsave[i]
        for j in range(n):
            st.P[i, j] = st.psave[i, j]


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def fuse_kernel(tables, states, v, t, dt, thrust, n_samples, sensor_idx, times, values, valid,
                held):
    """Fuse vehicle ``v``'s step [t, t + dt): every valid sample of the rows
    ``[:n_samples]`` (sorted by time) at its own time, then a predict to ``t + dt``.
    ``tables`` is a one-element :data:`~kambara_env.fusion.records` tables array, ``states``
    the vehicles' state array (or the ``ekf``/``ukf``'s extended records,
    :mod:`kambara_env.fusion.nonlinear`). Returns 0 or an ``ERR_*`` code; the counters are in
    ``states[v].out``, ``.nis`` and ``.events``. ``held`` (length 0: none) receives the
    valid samples at each sensor's offset.

    The step first runs without the per-call covariance check (only every diagonal >= 0,
    and one full check at the end); at any sign of trouble it is undone and re-run with
    the check after every call, so resets, their step numbers and the error codes are
    those of the checked filter. The one case this cannot see: a covariance that loses
    positive semi-definiteness inside a step with every diagonal >= 0 and regains it by
    the end of the step.
    """
    tab, st = tables[0], states[v]
    if not _on_grid(tab, t, dt, n_samples, times, valid):
        return ERR_OFF_GRID
    save_estimate(st)
    code = _run(tab, st, t, dt, thrust, n_samples, sensor_idx, times, values, valid, held,
                False)
    if code != TROUBLE:
        return code
    restore_estimate(st)
    return _run(tab, st, t, dt, thrust, n_samples, sensor_idx, times, values, valid, held,
                True)
