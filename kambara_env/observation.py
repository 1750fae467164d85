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

import numpy as np

from kambara_env.dynamics import (
    DPHI,
    DPSI,
    DTHETA,
    DX,
    DY,
    DZ,
    N_STATE,
    PHI,
    PSI,
    STATE_NAMES,
    THETA,
    X,
    Y,
    Z,
    rotation_matrix,
)
from kambara_env.tasks import Reference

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
    """The layout of the module docstring for ``state`` (truth or estimate), float32."""
    rot = rotation_matrix(state[PHI], state[THETA], state[PSI])
    delta = ref.position - state[[X, Y, Z]]
    if not ref.horizontal:
        delta[:2] = 0.0
    e_psi = ref.heading - state[PSI]
    n = N_TASK_OBS + (0 if std is None else N_STATE)
    out = np.empty(n, dtype=np.float64)
    out[0:3] = rot.T @ delta
    out[3:6] = rot.T @ state[[DX, DY, DZ]]
    out[6] = state[PHI]
    out[7] = state[THETA]
    out[8] = math.sin(e_psi)
    out[9] = math.cos(e_psi)
    out[10] = state[DPHI]
    out[11] = state[DTHETA]
    out[12] = state[DPSI]
    out[13] = state[Z]
    np.clip(out[:N_TASK_OBS], _TASK_LOW, _TASK_HIGH, out=out[:N_TASK_OBS])
    if std is not None:
        np.clip(std, 0.0, STD_HIGH, out=out[N_TASK_OBS:])
    # float32 conversion makes a fresh array every call, as Gymnasium expects.
    return out.astype(np.float32)
