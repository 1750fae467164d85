"""The task-relative observation shared by the ``truth``, ``filtered`` and
``filtered_uncertainty`` sources.

One layout for every source, so a controller trained on one can be evaluated on
another: the same function turns either the true state or the estimate into

=====  =====================  =================================================
index  name                   meaning
=====  =====================  =================================================
0-2    err_body_x/y/z [m]     R^T (p_ref - p): the target position in body axes
3-5    u, v, w [m/s]          R^T (dx, dy, dz): velocity in body axes
6-7    phi, theta [rad]       roll and pitch
8-9    sin/cos heading error  of psi_ref - psi (no wrap discontinuity)
10-12  dphi, dtheta, dpsi     Euler rates [rad/s]
13     depth [m]              z (down)
=====  =====================  =================================================

``filtered_uncertainty`` appends the estimate's 12 standard deviations (thesis state
order). Values are clipped into the Box bounds so the observation is always inside the
space.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.angles import wrap_angle
from kambara_env.envs.tasks import Reference
from kambara_env.vehicle.dynamics import (
    DPHI,
    DPSI,
    DTHETA,
    N_STATE,
    PHI,
    PSI,
    STATE_NAMES,
    THETA,
    Z,
    rotation_kernel,
)

TASK_OBS_NAMES = (
    "err_body_x", "err_body_y", "err_body_z", "u", "v", "w", "phi", "theta",
    "sin_heading_err", "cos_heading_err", "dphi", "dtheta", "dpsi", "depth",
)
N_TASK_OBS = len(TASK_OBS_NAMES)
STD_NAMES = tuple(f"std_{n}" for n in STATE_NAMES)

_TASK_HIGH = np.array(
    [50.0, 50.0, 50.0, 10.0, 10.0, 10.0, math.pi, math.pi, 1.0, 1.0, 20.0, 20.0, 20.0, 20.0]
)
_TASK_LOW = -_TASK_HIGH.copy()
_TASK_LOW[13] = -5.0
STD_HIGH = 1.0e3


def task_bounds(with_std: bool) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of the task-relative layout (plus 12 stds)."""
    if not with_std:
        return _TASK_LOW.astype(np.float32), _TASK_HIGH.astype(np.float32)
    low = np.concatenate([_TASK_LOW, np.zeros(N_STATE)])
    high = np.concatenate([_TASK_HIGH, np.full(N_STATE, STD_HIGH)])
    return low.astype(np.float32), high.astype(np.float32)


def task_observation(state: np.ndarray, ref: Reference, std: np.ndarray | None = None
                     ) -> np.ndarray:
    """The layout of the module docstring for ``state`` (truth or estimate), float32
    (a fresh array every call, as Gymnasium expects). ``std`` (optional, 12) is appended
    clipped into [0, STD_HIGH]."""
    n = N_TASK_OBS + (0 if std is None else N_STATE)
    out = np.empty(n, dtype=np.float32)
    task_observation_kernel(np.asarray(state, dtype=np.float64),
                            np.asarray(ref.position, dtype=np.float64), float(ref.heading),
                            bool(ref.horizontal), _NO_STD if std is None else std, out)
    return out


_NO_STD = np.zeros(0)


@numba.njit(cache=True)
def task_observation_kernel(state, position, heading, horizontal, std, out):
    """:func:`task_observation` into the float32 ``out`` (14, or 26 with a 12-``std``;
    ``std`` of length 0: none). The products ``R' v`` go through ``np.dot`` (the same
    BLAS call as NumPy's ``@``), so the values are bit for bit NumPy's."""
    rot = np.empty((3, 3))
    rotation_kernel(state[PHI], state[THETA], state[PSI], rot)
    delta = np.empty(3)
    vel = np.empty(3)
    for i in range(3):
        delta[i] = position[i] - state[2 * i]
        vel[i] = state[2 * i + 1]
    if not horizontal:
        delta[0] = 0.0
        delta[1] = 0.0
    rt = rot.T
    a = np.dot(rt, delta)
    b = np.dot(rt, vel)
    e_psi = heading - state[PSI]
    vals = np.empty(N_TASK_OBS)
    vals[0], vals[1], vals[2] = a[0], a[1], a[2]
    vals[3], vals[4], vals[5] = b[0], b[1], b[2]
    vals[6] = state[PHI]
    vals[7] = state[THETA]
    vals[8] = math.sin(e_psi)
    vals[9] = math.cos(e_psi)
    vals[10] = state[DPHI]
    vals[11] = state[DTHETA]
    vals[12] = state[DPSI]
    vals[13] = state[Z]
    for i in range(N_TASK_OBS):
        v = vals[i]
        if v < _TASK_LOW[i]:
            v = _TASK_LOW[i]
        elif v > _TASK_HIGH[i]:
            v = _TASK_HIGH[i]
        out[i] = v
    for i in range(std.shape[0]):
        v = std[i]
        if v < 0.0:
            v = 0.0
        elif v > STD_HIGH:
            v = STD_HIGH
        out[N_TASK_OBS + i] = v


@numba.njit(cache=True)
def estimate_info_kernel(x_full, P_full, state):
    """(estimate, its std, estimation error with the heading wrapped) as fresh arrays:
    ``x[:12]``, ``sqrt(max(diag P[:12], 0))`` and ``x - state`` with
    ``error[psi]`` wrapped into [-pi, pi) (:func:`estimators.angles.wrap_angle`)."""
    x = np.empty(N_STATE)
    std = np.empty(N_STATE)
    err = np.empty(N_STATE)
    for i in range(N_STATE):
        x[i] = x_full[i]
        d = P_full[i, i]
        std[i] = math.sqrt(0.0 if d < 0.0 else d)
        err[i] = x[i] - state[i]
    err[PSI] = wrap_angle(err[PSI])
    return x, std, err
