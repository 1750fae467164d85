"""The thesis' linear state-space model (section 2.2.2) and linearisations of the
ground-frame model.

Measurements (7, thesis order): x'', y'', z'' (body frame), phi, theta, psi, z.

The thesis script (Appendix C) differs from its own equations in two places that
matter here (docs/thesis.md slips 1 and 4): the y-friction rows of A and C use
``-mu_y`` instead of ``-mu_y/M``, and the pitch inputs of B are commented out.
``linear_model(..., script_compat=True)`` reproduces those slips so the thesis' figures
can be regenerated; the default is the physically consistent model.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal

from kambara_env.vehicle.dynamics import (
    DDX_ROWS,
    DPHI,
    DPSI,
    DTHETA,
    DX,
    DY,
    DZ,
    N_STATE,
    N_THRUST,
    PHI,
    PSI,
    THETA,
    Z,
    check_state,
    check_thrust,
    jacobian_kernel,
    rotation_partials_kernel,
)
from kambara_env.vehicle.params import VehicleParams

MEASUREMENT_NAMES = ("ddx", "ddy", "ddz", "phi", "theta", "psi", "z")
N_MEAS = 7


def linear_model(params: VehicleParams, script_compat: bool = False):
    """Continuous-time (A, B, C, D) of section 2.2.2: shapes 12x12, 12x5, 7x12, 7x5.

    .. math::

        \\dot x = A x + B u, \\qquad z = C x + D u

    The rows of A and B are the small-angle equations of section 2.1.4
    (M x'' = T1 + T2 - mu_x x', ..., I_yy theta'' + M g l6 theta = (T3 + T4) l3 - T5 l4
    - (T1 + T2) l5 - mu_theta theta', ...); C and D read the accelerations from the same
    rows plus phi, theta, psi and z.

    Parameters
    ----------
    params
        The vehicle.
    script_compat
        Reproduce the thesis script exactly: ``A[3, 3] = C[1, 3] = -mu_y`` (not over M)
        and the pitch row of B zero.
    """
    m = params.mass
    ixx, iyy, izz = params.inertia
    k = m * params.g * params.l6
    a = np.zeros((N_STATE, N_STATE))
    for pos in range(0, N_STATE, 2):
        a[pos, pos + 1] = 1.0
    a[DX, DX] = -params.mu_x / m
    a[DY, DY] = -params.mu_y if script_compat else -params.mu_y / m
    a[DZ, DZ] = -params.mu_z / m
    a[DPHI, PHI] = -k / ixx
    a[DPHI, DPHI] = -params.mu_phi / ixx
    a[DTHETA, THETA] = -k / iyy
    a[DTHETA, DTHETA] = -params.mu_theta / iyy
    a[DPSI, DPSI] = -params.mu_psi / izz

    b = np.zeros((N_STATE, N_THRUST))
    b[DX, 0:2] = 1.0 / m
    b[DZ, 2:5] = -1.0 / m
    b[DPHI, 2] = params.l1 / ixx
    b[DPHI, 3] = -params.l1 / ixx
    if not script_compat:
        b[DTHETA] = np.array([-params.l5, -params.l5, params.l3, params.l3, -params.l4]) / iyy
    b[DPSI, 0] = params.l2 / izz
    b[DPSI, 1] = -params.l2 / izz

    c = np.zeros((N_MEAS, N_STATE))
    d = np.zeros((N_MEAS, N_THRUST))
    c[0:3] = a[list(DDX_ROWS)]
    d[0:3] = b[list(DDX_ROWS)]
    c[3, PHI] = c[4, THETA] = c[5, PSI] = c[6, Z] = 1.0
    return a, b, c, d


def discretize(a, b, c, d, dt: float):
    """Zero-order-hold discretisation through :func:`scipy.signal.cont2discrete`.

    The thesis uses MATLAB's ``c2dm(A, B, C, D, Ts, 'zoh')``: Ad = e^{A Ts},
    Bd = int_0^Ts e^{A s} ds B, Cd = C, Dd = D.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}; expected a positive sampling period in seconds")
    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((a, b, c, d), dt, method="zoh")
    return ad, bd, cd, dd


def rotation_and_partials(phi: float, theta: float, psi: float):
    """R = Rz Ry Rx and its partial derivatives dR/dphi, dR/dtheta, dR/dpsi
    (:func:`~kambara_env.vehicle.dynamics.rotation_partials_kernel`)."""
    out = np.empty((4, 3, 3))
    rotation_partials_kernel(float(phi), float(theta), float(psi), out)
    return out[0], out[1], out[2], out[3]


def linearize(params: VehicleParams, state0, thrust0):
    """Analytic Jacobians (A, B) of :func:`ground_frame_derivative` at (state0, thrust0)
    (:func:`~kambara_env.vehicle.dynamics.jacobian_kernel`, which the compiled EKF calls).

    The translational rows are M p'' = R(phi, theta, psi) [fwd, 0, -up] - mu p', so their
    angle columns are fwd dR[:, 0]/d(angle) - up dR[:, 2]/d(angle) over M and their
    thrust columns R[:, 0]/M (T1, T2) and -R[:, 2]/M (T3..T5). The rotational rows
    differentiate the restoring moments M g l6 sin(phi) cos(theta) and
    M g l6 cos(phi) sin(theta).

    At the level hover (state 0, thrust 0) this gives exactly the consistent
    :func:`linear_model` A and B.
    """
    s = check_state(state0)
    u = check_thrust(thrust0)
    a, b = np.empty((N_STATE, N_STATE)), np.empty((N_STATE, N_THRUST))
    jacobian_kernel(s, u, params.kernel_constants(), np.empty((4, 3, 3)), a, b)
    return a, b
