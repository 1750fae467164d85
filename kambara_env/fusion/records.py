"""The records the compiled fusion kernels pass (:mod:`kambara_env.fusion.kernels`,
:mod:`kambara_env.fusion.update_kernels`), their column indices, and the small kernels
both use.

Two records, numpy structured dtypes with named array fields (so a record is passed to
a compiled function as one pointer, and its fields are read without reference counting):

* the tables (:func:`tables_dtype`, an array of one record): what is fixed for a sensor
  suite and control period (the tabulated transitions, the sensors' constant H, R and
  mount points). Read only, so one set serves every vehicle of a vector env.
* the state (:func:`state_dtype`, one record per vehicle): what belongs to one filter:
  the estimate and covariance, the per-filter settings (initial estimate, reset
  covariance, gates, Joseph flag), the step's counters and reset events, and the scratch
  the kernels write. From Python, ``states["P"][v]`` is vehicle ``v``'s covariance.
"""

from __future__ import annotations

import numba
import numpy as np

from estimators import kernels as _k
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, rotation_partials_kernel

MAX_DIM = SK.MAX_DIM
FASTMATH = False
"""IEEE semantics in the fusion kernels: no reassociation, no fused multiply-adds. With
``{"reassoc", "contract"}`` the result depended on whether a callee was compiled in this
process (its LLVM IR inlined) or loaded from numba's cache (object code linked): the same
seed gave other last bits with a warm cache than with a cold one (the recorded benchmark's
checksum differed)."""
KERNEL_OPTIONS = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy", "_nrt": False}
"""The jit options of the fusion kernels. ``_nrt=False``: they allocate nothing, and
without numba's reference counting an array argument costs nothing per call (with it,
every non-inlined function increments and decrements each array argument's reference
count through two out-of-line calls, even for the record fields, which have none).
``_nrt`` is a private option of numba (0.68 maps it to its ``nrt`` flag and has no
public way to turn reference counting off per function), so
``tests/test_kernel_checks.py`` pins it: it fails if numba drops the option or it stops
removing the reference-count calls."""
OVERLOAD_OPTIONS = {k: v for k, v in KERNEL_OPTIONS.items() if k != "cache"}
"""The same for the ``@overload`` implementations (their callers' cache holds them)."""
REFCOUNTED_OPTIONS = {**KERNEL_OPTIONS, "_nrt": True}
"""For the kernels that allocate or return a view of a record field (the ``ekf``/``ukf``
kernels, the interval model), which numba compiles only with reference counting: a
callee that does not set ``_nrt`` itself inherits its caller's setting."""
TROUBLE = 100
"""Unchecked pass: something may differ from the checked path (re-run the step)."""

# Kernel return codes (besides 0 = done).
ERR_OFF_GRID = 1
"""An interval of this step is not on the grid; nothing was changed."""
ERR_U_NONFINITE = 2
"""The thrust is not finite (the Python path raises)."""
ERR_Z_NONFINITE = 3
"""A valid sample is not finite (the Python path raises)."""
ERR_BAD_STATE = 4
"""The state record's ``n`` is not its number of states (a record built without
:func:`~kambara_env.fusion.compiled.new_state`, whose ``n`` is 0, would make every row
loop do nothing); nothing was changed."""

# FusionState.out columns: gated, resets, updates made (incl. gated), reset events,
# accepted updates, degrees of freedom of the accepted updates, sample row of an error
O_GATED, O_RESETS, O_STEPS, O_EVENTS, O_UPDATES, O_DOF, O_ROW = range(7)
N_OUT = 8
# FusionState.nis columns: NIS sum of the accepted updates, NIS of the last update
NIS_SUM, NIS_LAST = range(2)
# FusionState.flags columns
FLAG_JOSEPH = 0
# FusionTables.consts entries
C_INV_MASS, C_G, C_DELTA, C_QTHR, C_HPLANT, C_OWN_RK4, C_LINERR = range(7)
N_CONSTS = 7
N_AQC = 4
"""Size of the adaptive process noise's rule (:mod:`~kambara_env.fusion.adaptive_noise`)."""


def tables_dtype(n: int, n_sensors: int, k1: int) -> np.dtype:
    """The record of the read-only tables: ``n`` states, ``k1`` = K + 1 intervals."""
    s, d, f8, i8 = n_sensors, MAX_DIM, np.float64, np.int64
    return np.dtype([
        ("ftab", f8, (k1, n, n)), ("qtab", f8, (k1, n, n)),  # F, Q of the interval k delta
        ("gb0", f8, (k1, n, N_THRUST)), ("gd", f8, (k1, n, 3)),  # Gamma b_nd, Gamma[:, DDX]
        ("nblocks", i8), ("blocks", i8, (n, 2)),  # F's 1x1 / 2x2 blocks (-1: size one)
        ("hbase", f8, (s, d, n)), ("rbase", f8, (s, d, d)),  # each sensor's constant H, R
        ("fbias", f8, (s, d)), ("mount", f8, (s, 3)),  # believed bias, mount point r
        # the interval model's step and noise variance per output (0: white; quantised)
        ("qd", f8, (s, d)), ("qv", f8, (s, d)),
        ("qrot", i8, (s,)),  # kf: the first of the rows read as R_hat b (-1: none)
        ("aang", f8, (3, N_STATE)), ("bang", f8, (3, N_THRUST)),  # model's angular accel.
        ("typ", i8, (s,)), ("dims", i8, (s,)), ("hoff", i8, (s,)),  # type, outputs, offset
        ("nb", i8, (s,)), ("bch", i8, (s, d)), ("bcol", i8, (s, d)),  # bias channel -> state
        # C_INV_MASS, C_G, C_DELTA, C_QTHR (q_thrusting), and the model error's
        # (model_error): C_HPLANT (plant_step_s), C_OWN_RK4 (1: ekf/ukf), C_LINERR (kf)
        ("consts", f8, (N_CONSTS,)),
        ("c", f8, (17,)),  # the believed vehicle's kernel constants
        ("mefac", f8, (N_STATE,)),  # the model error's coherence factors (model_error)
        # settings: thrust_direction (process_noise.TD_*), accel_coupling (0 model, 1 measured)
        ("tdir", i8), ("acoup", i8),
        # adaptive process noise (adaptive_noise): the ceiling's Q per interval, the rule
        ("qadd", f8, (k1, n, n)), ("aqc", f8, (N_AQC,)),
        # the white process noise added while thrusting (process_noise.thrusting_noise)
        ("qthr", f8, (k1, n, n)),
    ], align=True)


def state_dtype(n: int, cap: int, n_sensors: int) -> np.dtype:
    """The record of one filter's state and scratch (``cap`` reset events and samples per
    step, ``n_sensors`` sensors).

    Its field ``n`` holds the number of states again, as data: the kernels' loops along
    a row (``for j in range(st.n)``) read their trip count from it, not from
    ``x.shape[0]``. A record's array shapes are compile-time constants, so a loop over
    ``x.shape[0]`` is fully unrolled into scalar code before LLVM's loop vectoriser runs
    (and numba leaves LLVM's SLP vectoriser, which would pack unrolled code, off); over
    a count read from memory the loop vectoriser packs every row loop that carries no
    reduction (``a[j] += c * b[j]``). IEEE semantics are kept (:data:`FASTMATH` off), so
    each entry gets the same operations in the same order as in the scalar loop.
    Reductions (``s += a[c] * b[c]``) stay scalar either way (packing them would
    reassociate the sum) and keep the constant count."""
    d, f8, i8 = MAX_DIM, np.float64, np.int64
    return np.dtype([
        ("x", f8, (n,)), ("P", f8, (n, n)),  # the filter's estimate and covariance
        ("n", i8),  # n again, as data: the row loops' trip count
        ("xinit", f8, (n,)), ("p0r", f8, (n, n)),  # the filter's x0 and P0_reset
        ("gates", f8, (d + 1,)), ("flags", i8, (2,)),  # NIS gate per dof; FLAG_JOSEPH
        ("out", i8, (N_OUT,)), ("events", i8, (cap, 3)), ("nis", f8, (2,)),  # step results
        ("xgood", f8, (n,)), ("xsave", f8, (n,)), ("psave", f8, (n, n)),  # resets, re-runs
        ("rot", f8, (4, 3, 3)), ("rot_at", f8, (3,)),  # R, dR/d(angles) at angles rot_at
        ("z", f8, (d,)), ("y", f8, (d,)), ("H", f8, (d, n)), ("R", f8, (d, d)),  # an update
        ("D", f8, (d, N_THRUST)), ("HP", f8, (d, n)), ("G", f8, (d, n)),
        ("S", f8, (d, d)), ("L", f8, (d, d)),
        ("hnz", i8, (d, n)), ("hcnt", i8, (d,)), ("cols", i8, (n + 1,)),  # nonzeros of H, G
        ("W", f8, (n, n)),  # dense predict, Cholesky test and small scratch
        # the thrust-direction terms of a predict (process_noise): C, F P[:, angles], P_aa
        ("tdc", f8, (n, 3)), ("tdfe", f8, (n, 3)), ("tdpa", f8, (3, 3)),
        # health (kambara_env.fusion.health): the isolation mask of the step (in), each
        # sample row's NIS and code S_* (out)
        ("iso", i8, (n_sensors,)), ("snis", f8, (cap,)), ("scode", i8, (cap,)),
        # the adaptive process noise's factor and per-sensor windows (adaptive_noise), and
        # their copy for an undone pass
        ("aq", f8, (1 + 3 * n_sensors,)), ("aqsave", f8, (1 + 3 * n_sensors,)),
        # the model error's scratch (model_error.model_error_vector; row 3 its vector)
        ("mew", f8, (4, N_STATE)), ("mej", f8, (N_STATE, N_STATE)),
        ("mejb", f8, (N_STATE, N_THRUST)), ("merot", f8, (4, 3, 3)),
    ], align=True)


@numba.njit(inline="always", **KERNEL_OPTIONS)
def row_count(st):
    """The row loops' trip count ``st.n`` (:func:`state_dtype`), bounded by the number of
    states. The bound changes nothing (``fuse_kernel`` refuses a record whose ``n`` is
    not it), but it tells LLVM that a loop over it stays inside one row of the record's
    arrays: with the row indices bounded too (:func:`row_bound`, :func:`bounded_index`)
    it can prove two rows of the record disjoint at compile time, so the packed loops
    need no run-time alias checks (numba has no ``restrict``, and the fields of one
    record are otherwise assumed to overlap)."""
    return min(st.n, st.x.shape[0])


@numba.njit(inline="always", **KERNEL_OPTIONS)
def row_bound(l, A):
    """``l`` rows of ``A``, bounded by its number of rows (:func:`row_count`'s reason)."""
    return min(l, A.shape[0])


@numba.njit(inline="always", **KERNEL_OPTIONS)
def bounded_index(i, n):
    """A row index ``0 <= i < n`` read from memory (the nonzero columns of H, the touched
    columns of G) as one LLVM knows is in [0, n): unsigned and reduced modulo n, which
    is the identity on such an i (:func:`row_count`'s reason)."""
    return np.uint64(i) % np.uint64(n)


@numba.njit(**KERNEL_OPTIONS)
def refresh_rotation(st):
    """R(x_hat) and its partials in ``st.rot``, recomputed only when the estimated
    angles differ from those it was computed at (an update or predict moved them)."""
    x = st.x
    rot_at = st.rot_at
    rot = st.rot
    phi, theta, psi = x[6], x[8], x[10]
    at = rot_at
    if phi == at[0] and theta == at[1] and psi == at[2]:
        return
    rotation_partials_kernel(phi, theta, psi, rot)
    at[0], at[1], at[2] = phi, theta, psi


@numba.njit(**KERNEL_OPTIONS)
def record_reset(st, step, status):
    """Divergence recovery (:func:`estimators.kernels.kf_reset`), counted and logged."""
    x = st.x
    P = st.P
    xgood = st.xgood
    xinit = st.xinit
    p0r = st.p0r
    out = st.out
    events = st.events
    _k.kf_reset(x, P, xgood, xinit, p0r)
    e = out[O_EVENTS]
    events[e, 0], events[e, 1], events[e, 2] = out[O_STEPS], step, status
    out[O_EVENTS] += 1
    out[O_RESETS] += 1


@numba.njit(**KERNEL_OPTIONS)
def checked_status(st, checked):
    """Checked: :func:`estimators.kernels.covariance_health` of vehicle ``v``. Unchecked:
    ``STATUS_OK`` if every diagonal of P is >= 0, else ``TROUBLE``."""
    x = st.x
    P = st.P
    W = st.W
    if checked:
        return _k.covariance_health(x, P, W)
    for i in range(x.shape[0]):
        if not P[i, i] >= 0.0:
            return TROUBLE
    return _k.STATUS_OK
