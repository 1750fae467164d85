"""Ground-frame nonlinear 6-DOF dynamics of Kambara (thesis section 4.2.2.1).

State (thesis order, SI, z down = depth)::

    s = [x, dx, y, dy, z, dz, phi, dphi, theta, dtheta, psi, dpsi]

Input: the five thrusts T1..T5 [N]. T1, T2 push along body +x; T3, T4, T5 push along
body -z (up). With R = Rz(psi) Ry(theta) Rx(phi) (section 2.1.2) the equations are

.. math::

    M \\ddot{\\mathbf p} = R\\,[T_1+T_2,\\; 0,\\; -(T_3+T_4+T_5)]^T
        - \\mathrm{diag}(\\mu_x, \\mu_y, \\mu_z)\\,\\dot{\\mathbf p}

    I_{xx}\\ddot\\phi = (T_3-T_4) l_1 - M g l_6 \\sin\\phi\\cos\\theta - \\mu_\\phi\\dot\\phi

    I_{yy}\\ddot\\theta = (T_3+T_4) l_3 - T_5 l_4 - (T_1+T_2) l_5
        - M g l_6 \\cos\\phi\\sin\\theta - \\mu_\\theta\\dot\\theta

    I_{zz}\\ddot\\psi = (T_1-T_2) l_2 - \\mu_\\psi\\dot\\psi

The restoring moments are Table 1's, before its small-angle step; the body-to-ground
rotation is the correct matrix of section 2.1.2 (the script's has a sign slip in element
(2,3), docs/thesis.md slip 2). The compiled kernels below do the arithmetic; the public
functions validate and call them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from kambara_env.vehicle.params import VehicleParams

STATE_NAMES = ("x", "dx", "y", "dy", "z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
THRUSTER_NAMES = ("T1", "T2", "T3", "T4", "T5")
N_STATE = 12
N_THRUST = 5

# Indices into the state, named so that sensor and task code reads clearly.
X, DX, Y, DY, Z, DZ, PHI, DPHI, THETA, DTHETA, PSI, DPSI = range(N_STATE)
POSITION = (X, Y, Z)
VELOCITY = (DX, DY, DZ)
ANGLES = (PHI, THETA, PSI)
RATES = (DPHI, DTHETA, DPSI)
DDX_ROWS = (DX, DY, DZ)  # rows of ds/dt holding the linear accelerations x'', y'', z''

# Layout of VehicleParams.kernel_constants().
_M, _IXX, _IYY, _IZZ, _L1, _L2, _L3, _L4, _L5, _L6 = range(10)
_MUX, _MUY, _MUZ, _MUPHI, _MUTHETA, _MUPSI, _G = range(10, 17)


@numba.njit(cache=True, fastmath=False)
def derivative_kernel(s, u, c, out):
    """Write ds/dt into ``out``; ``c`` is ``VehicleParams.kernel_constants()``."""
    sphi, cphi = math.sin(s[6]), math.cos(s[6])
    sth, cth = math.sin(s[8]), math.cos(s[8])
    spsi, cpsi = math.sin(s[10]), math.cos(s[10])
    fwd = u[0] + u[1]
    up = u[2] + u[3] + u[4]
    m = c[_M]
    # Columns 1 and 3 of R = Rz Ry Rx applied to body force [fwd, 0, -up].
    fx = fwd * cth * cpsi - up * (sphi * spsi + sth * cphi * cpsi)
    fy = fwd * cth * spsi - up * (sth * cphi * spsi - sphi * cpsi)
    fz = -fwd * sth - up * cth * cphi
    restoring = m * c[_G] * c[_L6]
    out[0] = s[1]
    out[1] = (fx - c[_MUX] * s[1]) / m
    out[2] = s[3]
    out[3] = (fy - c[_MUY] * s[3]) / m
    out[4] = s[5]
    out[5] = (fz - c[_MUZ] * s[5]) / m
    out[6] = s[7]
    out[7] = ((u[2] - u[3]) * c[_L1] - restoring * sphi * cth - c[_MUPHI] * s[7]) / c[_IXX]
    out[8] = s[9]
    out[9] = (
        (u[2] + u[3]) * c[_L3] - u[4] * c[_L4] - fwd * c[_L5]
        - restoring * cphi * sth - c[_MUTHETA] * s[9]
    ) / c[_IYY]
    out[10] = s[11]
    out[11] = ((u[0] - u[1]) * c[_L2] - c[_MUPSI] * s[11]) / c[_IZZ]


@numba.njit(cache=True)
def rk4_kernel(s, u, c, h, work):
    """One classical RK4 step of length ``h`` in place on ``s``, thrust held constant.

    ``work`` is a (5, 12) scratch array (k1..k4 and the stage state) so that the
    env's hot path allocates nothing.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    derivative_kernel(s, u, c, k1)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * h * k1[i]
    derivative_kernel(tmp, u, c, k2)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * h * k2[i]
    derivative_kernel(tmp, u, c, k3)
    for i in range(12):
        tmp[i] = s[i] + h * k3[i]
    derivative_kernel(tmp, u, c, k4)
    for i in range(12):
        s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True)
def integrate_nodes_kernel(s, u, c, h, nodes, derivs, work):
    """``nodes.shape[0] - 1`` RK4 steps of ``h`` in place on ``s``, thrust held, recording
    the state and its derivative at every node (node 0 = the start): what the sensor
    suite interpolates between."""
    nodes[0, :] = s
    derivative_kernel(s, u, c, derivs[0])
    for j in range(1, nodes.shape[0]):
        rk4_kernel(s, u, c, h, work)
        nodes[j, :] = s
        derivative_kernel(s, u, c, derivs[j])


def _as_vector(value, length: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (length,):
        raise ValueError(f"{name} has shape {arr.shape}, expected ({length},)")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        labels = STATE_NAMES if length == N_STATE and name == "state" else THRUSTER_NAMES
        entries = ", ".join(f"{labels[i]}={float(arr[i])!r}" for i in bad)
        raise ValueError(f"{name} has non-finite entries: {entries}")
    return arr


def check_state(state) -> np.ndarray:
    """Validate a state vector: shape (12,), all finite; returns it as float64."""
    return _as_vector(state, N_STATE, "state")


def check_thrust(thrust) -> np.ndarray:
    """Validate a thrust vector: shape (5,) newtons, all finite; returns float64."""
    return _as_vector(thrust, N_THRUST, "thrust")


@numba.njit(cache=True, inline="always")
def _rotation_entries(sf, cf, st, ct, sp, cp):
    """The nine entries of R = Rz(psi) Ry(theta) Rx(phi), row by row, from the sines and
    cosines of phi, theta, psi."""
    return (ct * cp, st * sf * cp - cf * sp, sf * sp + st * cf * cp,
            ct * sp, cf * cp + st * sf * sp, st * cf * sp - sf * cp,
            -st, ct * sf, ct * cf)


@numba.njit(cache=True)
def rotation_kernel(phi, theta, psi, rot):
    """Body-to-ground R = Rz(psi) Ry(theta) Rx(phi) into ``rot`` (3, 3)."""
    e = _rotation_entries(math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
                          math.sin(psi), math.cos(psi))
    for k in range(9):
        rot[k // 3, k % 3] = e[k]


@numba.njit(cache=True)
def rotation_partials_kernel(phi, theta, psi, out):
    """R and its partials into ``out`` (4, 3, 3): ``out[0]`` = R = Rz Ry Rx, ``out[1:4]``
    = dR/dphi = Rz Ry dRx, dR/dtheta = Rz dRy Rx and dR/dpsi = dRz Ry Rx. The angles are
    taken as float64 (a no-op for float64): float32 angles (a float32 fusion record,
    ``benchmarks/float32_fusion.py``) would mix float32 and float64 entries in the tuples
    below, which numba cannot index."""
    phi, theta, psi = np.float64(phi), np.float64(theta), np.float64(psi)
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    e = _rotation_entries(sf, cf, st, ct, sp, cp)
    d_phi = (0.0, st * cf * cp + sf * sp, -st * sf * cp + cf * sp,
             0.0, -sf * cp + st * cf * sp, -st * sf * sp - cf * cp,
             0.0, ct * cf, -ct * sf)
    d_theta = (-st * cp, ct * sf * cp, ct * cf * cp,
               -st * sp, ct * sf * sp, ct * cf * sp,
               -ct, -st * sf, -st * cf)
    d_psi = (-ct * sp, -st * sf * sp - cf * cp, sf * cp - st * cf * sp,
             ct * cp, -cf * sp + st * sf * cp, sf * sp + st * cf * cp,
             0.0, 0.0, 0.0)
    for k in range(9):
        p, q = k // 3, k % 3
        out[0, p, q] = e[k]
        out[1, p, q] = d_phi[k]
        out[2, p, q] = d_theta[k]
        out[3, p, q] = d_psi[k]


@numba.njit(cache=True)
def jacobian_kernel(s, u, c, rot, a, b):
    """Analytic Jacobians of :func:`derivative_kernel` into ``a`` = d(ds/dt)/ds (12, 12)
    and ``b`` = d(ds/dt)/du (12, 5); ``rot`` (4, 3, 3) is scratch for R and its partials.

    The translational rows are M p'' = R [fwd, 0, -up] - mu p', so their angle columns
    are (fwd dR[:, 0]/d(angle) - up dR[:, 2]/d(angle)) / M and their thrust columns
    R[:, 0] / M (T1, T2) and -R[:, 2] / M (T3..T5); the rotational rows differentiate the
    restoring moments M g l6 sin(phi) cos(theta) and M g l6 cos(phi) sin(theta).
    """
    m = c[_M]
    ixx, iyy, izz = c[_IXX], c[_IYY], c[_IZZ]
    k = m * c[_G] * c[_L6]
    fwd = u[0] + u[1]
    up = u[2] + u[3] + u[4]
    rotation_partials_kernel(s[6], s[8], s[10], rot)
    for i in range(12):
        for j in range(12):
            a[i, j] = 0.0
        for j in range(5):
            b[i, j] = 0.0
    for pos in range(0, 12, 2):
        a[pos, pos + 1] = 1.0
    a[1, 1] = -c[_MUX] / m
    a[3, 3] = -c[_MUY] / m
    a[5, 5] = -c[_MUZ] / m
    for q in range(3):  # angle q -> state column 6 + 2 q; partial rot[q + 1]
        for p in range(3):
            a[1 + 2 * p, 6 + 2 * q] = (fwd * rot[q + 1, p, 0] - up * rot[q + 1, p, 2]) / m
    sf, cf = math.sin(s[6]), math.cos(s[6])
    st, ct = math.sin(s[8]), math.cos(s[8])
    a[7, 6] = -k * cf * ct / ixx
    a[7, 8] = k * sf * st / ixx
    a[7, 7] = -c[_MUPHI] / ixx
    a[9, 6] = k * sf * st / iyy
    a[9, 8] = -k * cf * ct / iyy
    a[9, 9] = -c[_MUTHETA] / iyy
    a[11, 11] = -c[_MUPSI] / izz
    for p in range(3):
        b[1 + 2 * p, 0] = b[1 + 2 * p, 1] = rot[0, p, 0] / m
        for j in range(2, 5):
            b[1 + 2 * p, j] = -rot[0, p, 2] / m
    b[7, 2] = c[_L1] / ixx
    b[7, 3] = -c[_L1] / ixx
    b[9, 0] = b[9, 1] = -c[_L5] / iyy
    b[9, 2] = b[9, 3] = c[_L3] / iyy
    b[9, 4] = -c[_L4] / iyy
    b[11, 0] = c[_L2] / izz
    b[11, 1] = -c[_L2] / izz


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-ground rotation R = Rz(psi) Ry(theta) Rx(phi) (thesis section 2.1.2).

    Column j is body axis j expressed in the ground frame; v_ground = R @ v_body.
    """
    rot = np.empty((3, 3))
    rotation_kernel(float(phi), float(theta), float(psi), rot)
    return rot


def ground_frame_derivative(state, thrust, params: VehicleParams) -> np.ndarray:
    """ds/dt of the ground-frame model (module docstring), shape (12,).

    Raises
    ------
    ValueError
        If ``state`` is not (12,) or ``thrust`` not (5,), or either has NaN/inf; the
        message names the offending entries.
    """
    s = check_state(state)
    u = check_thrust(thrust)
    out = np.empty(N_STATE)
    derivative_kernel(s, u, params.kernel_constants(), out)
    return out


def check_step(dt, substeps) -> None:
    """``ValueError`` unless ``dt`` is a positive finite time step [s] and ``substeps`` an
    integer >= 1 (the arguments of every RK4 stepper)."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}; expected a positive, finite time step in seconds")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ValueError(f"substeps = {substeps!r}; expected an integer >= 1")


def rk4_step(state, thrust, params: VehicleParams, dt: float, substeps: int = 1) -> np.ndarray:
    """Advance ``state`` by ``dt`` seconds with ``substeps`` RK4 steps, thrust held.

    Returns a new array; the input is not modified. A non-finite result (the model blew
    up, e.g. an absurd dt) raises ``ValueError`` instead of returning NaN.
    """
    check_step(dt, substeps)
    s = check_state(state).copy()
    u = check_thrust(thrust)
    c = params.kernel_constants()
    work = np.empty((5, N_STATE))
    h = dt / substeps
    for _ in range(substeps):
        rk4_kernel(s, u, c, h, work)
    if not np.all(np.isfinite(s)):
        raise ValueError(f"rk4_step produced a non-finite state from dt={dt}, "
                         f"substeps={substeps}: {s}")
    return s


def mechanical_energy(state, params: VehicleParams) -> float:
    """Kinetic plus buoyancy-moment potential energy (thesis section 2.1.3) [J].

    V = M g l6 (1 - cos(theta) cos(phi)) is the Lagrangian's potential (the thesis'
    constant '1' dropped). With no thrust, friction makes this decrease monotonically.
    """
    s = check_state(state)
    ixx, iyy, izz = params.inertia
    m = params.mass
    kinetic = 0.5 * m * (s[DX] ** 2 + s[DY] ** 2 + s[DZ] ** 2) + 0.5 * (
        ixx * s[DPHI] ** 2 + iyy * s[DTHETA] ** 2 + izz * s[DPSI] ** 2
    )
    potential = m * params.g * params.l6 * (1.0 - math.cos(s[THETA]) * math.cos(s[PHI]))
    return float(kinetic + potential)
