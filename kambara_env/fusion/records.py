"""The records the compiled fusion kernels pass (:mod:`kambara_env.fusion.kernels`,
:mod:`kambara_env.fusion.update_kernels`), their column indices, and the small kernels
both use.

Two records, both numba-compatible namedtuples of arrays:

* :class:`FusionTables`: what is fixed for a sensor suite and control period (the
  tabulated transitions, the sensors' constant H, R and mount points). Read only, so
  one set serves every vehicle of a vector env.
* :class:`FusionState`: what belongs to one filter, every array with a leading vehicle
  axis ``N``: the estimate and covariance, the per-filter settings (initial estimate,
  reset covariance, gates, Joseph flag), the step's counters and reset events, and the
  scratch the kernels write. Vehicle ``v`` is ``state.<field>[v]``.

The kernels index those arrays directly (``state.P[v, i, j]``) rather than taking views
or building tuples of arrays: in numba each view or tuple of arrays costs reference
counting on every call.
"""

from __future__ import annotations

from collections import namedtuple

import numba

from estimators import kernels as _k
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import rotation_partials_kernel

MAX_DIM = SK.MAX_DIM
TROUBLE = 100
"""Unchecked pass: something may differ from the checked path (re-run the step)."""

# Kernel return codes (besides 0 = done).
ERR_OFF_GRID = 1
"""An interval of this step is not on the grid; nothing was changed."""
ERR_U_NONFINITE = 2
"""The thrust is not finite (the Python path raises)."""
ERR_Z_NONFINITE = 3
"""A valid sample is not finite (the Python path raises)."""

# FusionState.out columns: gated, resets, updates made (incl. gated), reset events,
# accepted updates, degrees of freedom of the accepted updates, sample row of an error
O_GATED, O_RESETS, O_STEPS, O_EVENTS, O_UPDATES, O_DOF, O_ROW = range(7)
N_OUT = 8
# FusionState.nis columns: NIS sum of the accepted updates, NIS of the last update
NIS_SUM, NIS_LAST = range(2)
# FusionState.flags columns
FLAG_JOSEPH = 0
# FusionTables.consts entries
C_INV_MASS, C_G, C_DELTA = range(3)

FusionTables = namedtuple("FusionTables", [
    "ftab", "qtab", "gb0", "gd",  # (K+1, n, n) x2, (K+1, n, 5), (K+1, n, 3): per interval k
    "blocks",  # (nb, 2) the 1x1 / 2x2 diagonal blocks of every F (-1: size one); nb=0: dense
    "hbase", "rbase", "fbias", "mount",  # (ns, d, n), (ns, d, d), (ns, d), (ns, 3)
    "aang", "bang",  # (3, 12), (3, 5): the linear model's angular-acceleration rows
    "typ", "dims", "nb", "bch", "bcol", "hoff",  # (ns,) x3, (ns, d) x2, (ns,): int64
    "consts",  # (3,): inverse mass, gravity, grid step
])
"""The read-only tables of one suite and control period (module docstring)."""

FusionState = namedtuple("FusionState", [
    "x", "P",  # (N, n), (N, n, n): the filter's estimate and covariance
    "xinit", "p0r", "gates", "flags",  # (N, n), (N, n, n), (N, d+1), (N, 2) int: per filter
    "out", "events", "nis",  # (N, N_OUT) int, (N, cap, 3) int, (N, 2): this step's results
    "xgood", "xsave", "psave",  # last good x (resets), x and P at the step's start
    "rot", "rot_at",  # (N, 4, 3, 3) R and partials at the angles rot_at (N, 3)
    "z", "y", "H", "R", "D", "HP", "G", "Kt", "S", "L",  # one update's (d,), (d, n), (d, d)
    "hnz", "hcnt", "cols",  # (N, d, n), (N, d), (N, n+1) int: nonzeros of H, of G's columns
    "W",  # (N, n, n): dense predict and Cholesky test scratch
])
"""The per-filter state and scratch, leading axis one row per vehicle (module docstring)."""


@numba.njit(cache=True)
def refresh_rotation(st, v):
    """R(x_hat) and its partials in ``st.rot[v]``, recomputed only when the estimated
    angles differ from those it was computed at (an update or predict moved them)."""
    x = st.x
    rot_at = st.rot_at
    rot = st.rot
    phi, theta, psi = x[v, 6], x[v, 8], x[v, 10]
    at = rot_at
    if phi == at[v, 0] and theta == at[v, 1] and psi == at[v, 2]:
        return
    rotation_partials_kernel(phi, theta, psi, rot, v)
    at[v, 0], at[v, 1], at[v, 2] = phi, theta, psi


@numba.njit(cache=True)
def record_reset(st, v, step, status):
    """Divergence recovery (:func:`estimators.kernels.kf_reset`), counted and logged."""
    x = st.x
    P = st.P
    xgood = st.xgood
    xinit = st.xinit
    p0r = st.p0r
    out = st.out
    events = st.events
    _k.kf_reset(x[v], P[v], xgood[v], xinit[v], p0r[v])
    e = out[v, O_EVENTS]
    events[v, e, 0], events[v, e, 1], events[v, e, 2] = out[v, O_STEPS], step, status
    out[v, O_EVENTS] += 1
    out[v, O_RESETS] += 1


@numba.njit(cache=True)
def checked_status(st, v, checked):
    """Checked: :func:`estimators.kernels.covariance_health` of vehicle ``v``. Unchecked:
    ``STATUS_OK`` if every diagonal of P is >= 0, else ``TROUBLE``."""
    x = st.x
    P = st.P
    W = st.W
    if checked:
        return _k.covariance_health(x[v], P[v], W[v])
    for i in range(x.shape[1]):
        if not P[v, i, i] >= 0.0:
            return TROUBLE
    return _k.STATUS_OK
