"""The compiled fusion step of :mod:`kambara_env.fusion.compiled`: one call of
:func:`fuse_kernel` fuses one control step's samples of one vehicle for the ``kf``
estimator (that module has the method; the update is in
:mod:`kambara_env.fusion.update_kernels`), and for the ``ekf`` and ``ukf`` on their
records (:mod:`kambara_env.fusion.nonlinear`): :func:`filter_predict` and
:func:`filter_update` pick the filter's predict and update from the record type when
numba compiles the step, so the sample loop is written once.

The vehicle's state and the shared tables are the records of
:mod:`kambara_env.fusion.records`; the ``kf`` predict is in
:mod:`kambara_env.fusion.predict_kernels`.
"""

from __future__ import annotations

import math

import numba
from numba.extending import overload

from estimators import kernels as _k
from kambara_env.fusion.adaptive_noise import AQC_ON, adapt_note, adapt_predict, add_scaled
from kambara_env.fusion.health import S_NONE
from kambara_env.fusion.model_error import add_model_error, model_error_vector
from kambara_env.fusion.nonlinear_kernels import ekf_predict, ekf_update
from kambara_env.fusion.predict_kernels import predict
from kambara_env.fusion.process_noise import thrusting
from kambara_env.fusion.records import (
    C_DELTA,
    C_HPLANT,
    C_LINERR,
    C_OWN_RK4,
    C_QTHR,
    ERR_BAD_STATE,
    ERR_OFF_GRID,
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    KERNEL_OPTIONS,
    N_OUT,
    NIS_SUM,
    O_ROW,
    OVERLOAD_OPTIONS,
    TROUBLE,
    checked_status,
)
from kambara_env.fusion.unscented_kernels import ukf_predict, ukf_update
from kambara_env.fusion.update_kernels import update

MAX_TABLE = 4096
"""Largest number of grid intervals tabulated; beyond it the Python path is used."""
GRID_RTOL = 1e-9
"""Relative tolerance for a period to count as an integer multiple of the grid step."""
_K_TOL = 1e-6
"""Tolerance, in grid steps, for an interval of a step to count as on the grid."""


@numba.njit(inline="always", **KERNEL_OPTIONS)
def _grid_index(h, delta, kmax):
    """k with h = k delta (within _K_TOL), or -1."""
    q = h / delta
    k = int(math.floor(q + 0.5))
    if abs(q - k) > _K_TOL or k < 0 or k > kmax:
        return -1
    return k


def filter_predict(tab, st, k, h, thrust, checked):
    """The predict over ``h`` = ``k`` grid steps of the filter ``tab`` holds the tables
    of: :func:`predict` (``kf`` records), or the ``ekf``'s / ``ukf``'s (records with the
    nonlinear fields, by ``tab.kind``; nothing over h = 0). Compiled code only."""
    raise NotImplementedError("filter_predict is called from compiled code only")


@overload(filter_predict, jit_options=OVERLOAD_OPTIONS)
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


@numba.njit(**KERNEL_OPTIONS)
def filter_step_predict(tab, st, k, h, thrust, checked):
    """Every predict of the sample loop: the adaptive process noise's factor
    (:func:`~kambara_env.fusion.adaptive_noise.adapt_predict`), the filter's predict
    (:func:`filter_predict`), then that factor times the ceiling's Q of the interval,
    while thrusting the ``q_thrusting`` floor's
    (:func:`~kambara_env.fusion.process_noise.thrusting_noise`), and the model error's
    (:mod:`~kambara_env.fusion.model_error`, taken at the prior estimate)."""
    beta = adapt_predict(st.aq, tab.aqc, h)
    consts = tab.consts
    steps = model_error_vector(st.x, thrust, tab.c, tab.aang, tab.bang, consts[C_HPLANT], h,
                               consts[C_OWN_RK4] != 0.0, consts[C_LINERR] != 0.0, tab.mefac,
                               st.mew, st.mej, st.mejb, st.merot)
    if not filter_predict(tab, st, k, h, thrust, checked):
        return False
    if steps > 0.0:
        add_model_error(st.P, st.mew[3], steps)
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


@overload(filter_update, jit_options=OVERLOAD_OPTIONS)
def _filter_update(tab, st, i, values, r, thrust, checked):
    if "kind" not in tab.fields:
        return lambda tab, st, i, values, r, thrust, checked: update(tab, st, i, values, r,
                                                                     thrust, checked)

    def nonlinear(tab, st, i, values, r, thrust, checked):
        if tab.kind == 0:
            return ekf_update(tab, st, i, values, r, thrust, checked)
        return ukf_update(tab, st, i, values, r, thrust, checked)
    return nonlinear


@numba.njit(**KERNEL_OPTIONS)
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


@numba.njit(**KERNEL_OPTIONS)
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


@numba.njit(**KERNEL_OPTIONS)
def save_estimate(st):
    """x, P into ``st.xsave``, ``st.psave`` (before the unchecked pass of a step)."""
    n = st.x.shape[0]
    for i in range(st.aq.shape[0]):
        st.aqsave[i] = st.aq[i]
    for i in range(n):
        st.xsave[i] = st.x[i]
        for j in range(n):
            st.psave[i, j] = st.P[i, j]


@numba.njit(**KERNEL_OPTIONS)
def restore_estimate(st):
    """Undo the unchecked pass: x, P from :func:`save_estimate`'s copy."""
    n = st.x.shape[0]
    for i in range(st.aq.shape[0]):
        st.aq[i] = st.aqsave[i]
    for i in range(n):
        st.x[i] = st.xsave[i]
        for j in range(n):
            st.P[i, j] = st.psave[i, j]


@numba.njit(**KERNEL_OPTIONS)
def fuse_kernel(tables, states, v, t, dt, thrust, n_samples, sensor_idx, times, values, valid,
                held):
    """Fuse vehicle ``v``'s step [t, t + dt): every valid sample of the rows
    ``[:n_samples]`` (sorted by time) at its own time, then a predict to ``t + dt``.
    ``tables`` is a one-element :data:`~kambara_env.fusion.records` tables array, ``states``
    the vehicles' state array (or the ``ekf``/``ukf``'s extended records,
    :mod:`kambara_env.fusion.nonlinear`). Returns 0 or an ``ERR_*`` code (``ERR_BAD_STATE``
    before anything else if the record's ``n`` is not its number of states); the counters are in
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
    if st.n != st.x.shape[0]:  # the row loops' trip count (records.state_dtype)
        return ERR_BAD_STATE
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
