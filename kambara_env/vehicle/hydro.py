"""The hydrodynamic plant: Fossen's body-frame 6-DOF model behind the thesis' 12-state layout.

Body frame (Fossen 2011, *Handbook of Marine Craft Hydrodynamics and Motion Control*,
eqs. 3.55-3.57, 6.43-6.44, 8.3, 10.138)::

    M nu_r' + C(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau,     nu_r = nu - nu_c

* ``M = M_RB + M_A``; ``M_RB = [[m I, -m S(r_g)], [m S(r_g), I_o]]`` with
  ``I_o = I_g - m S(r_g)^2`` (``I_g`` the thesis' inertia about the CG).
* ``C_RB(nu) nu = [m w x v + m w x (w x r_g);  w x I_o w + m r_g x (w x v)]`` (the
  parametrisation of eq. 3.57 that does not depend on the linear velocity, so that with
  an irrotational current ``M_RB nu' + C_RB(nu) nu = M_RB nu_r' + C_RB(nu_r) nu_r``,
  Fossen's Property 8.1); ``C_A(nu) nu = [w x a1;  v x a1 + w x a2]`` with
  ``[a1; a2] = M_A nu`` (eq. 6.43). Both are skew-symmetric: ``nu' C(nu) nu = 0``.
* ``D(nu_r) = D_l + D_q |nu_r|`` (diagonal).
* ``g(eta) = -[f_g + f_b;  r_g x f_g + r_b x f_b]``, ``f_g = R' [0, 0, W]``,
  ``f_b = -R' [0, 0, B]``, ``W = m g``, ``B = buoyancy_ratio W`` (eq. 4.6).
* ``tau``: the thesis' thrusters, force ``[T1+T2, 0, -(T3+T4+T5)]`` and moments
  ``[(T3-T4) l1, (T3+T4) l3 - T5 l4 - (T1+T2) l5, (T1-T2) l2]``.

Kinematics ``eta' = J(eta) nu``: ``p' = R v`` with R from
:func:`kambara_env.vehicle.dynamics.rotation_kernel`, and the Euler rates
``Theta' = T(Theta) w``. ``T`` has ``1/cos(theta)``: it is singular at pitch +-90 deg,
where roll and yaw rates are undefined (gimbal lock); the env's attitude limit (60 deg)
ends episodes long before.

The state at the boundary is the thesis' ``[x, dx, y, dy, z, dz, phi, dphi, theta,
dtheta, psi, dpsi]`` (ground velocities, Euler rates): the kernel converts to nu, solves
for ``nu_r'``, adds the current's apparent acceleration ``nu_c' = [v_c x w; 0]`` (the
ground current is held constant over a step, so in body axes it only turns) and
converts back: ``p'' = R (v' + w x v)`` and the derivative of ``Theta' = T w``.

The ocean current (ground frame, held over a control step) is advanced by
:class:`kambara_env.vehicle.hydro_plant.HydroPlant`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from kambara_env.vehicle.dynamics import (
    N_STATE,
    check_state,
    check_step,
    check_thrust,
    rotation_kernel,
)
from kambara_env.vehicle.hydro_params import HydroParams
from kambara_env.vehicle.params import VehicleParams

# Layout of HydroConstants.scalars.
_MASS, _W, _B, _L1, _L2, _L3, _L4, _L5, _CORIOLIS = range(9)


class HydroConstants(NamedTuple):
    """What the compiled kernel reads (built by :func:`hydro_constants`)."""

    mass_inv: np.ndarray   # (6, 6) inverse of M = M_RB + M_A
    added: np.ndarray      # (6, 6) M_A
    inertia_o: np.ndarray  # (3, 3) I_o, inertia about the body origin
    r_g: np.ndarray        # (3,)
    r_b: np.ndarray        # (3,)
    linear: np.ndarray     # (6,) diag D_l
    quadratic: np.ndarray  # (6,) diag D_q
    scalars: np.ndarray    # m, W, B, l1..l5, coriolis flag


CONSTANTS_DTYPE = np.dtype([
    ("mass_inv", "f8", (6, 6)), ("added", "f8", (6, 6)), ("inertia_o", "f8", (3, 3)),
    ("r_g", "f8", (3,)), ("r_b", "f8", (3,)), ("linear", "f8", (6,)),
    ("quadratic", "f8", (6,)), ("scalars", "f8", (_CORIOLIS + 1,)),
], align=True)
""":class:`HydroConstants` as a record (same field names, so the kernels read either):
the form the compiled env step holds them in."""


def skew(a) -> np.ndarray:
    """S(a), with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rigid_body_mass(vehicle: VehicleParams, hydro: HydroParams) -> np.ndarray:
    """M_RB (6, 6) about the body origin (Fossen 2011, eq. 3.44)."""
    m = vehicle.mass
    s_rg = skew(hydro.r_g)
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -m * s_rg
    out[3:, :3] = m * s_rg
    out[3:, 3:] = np.diag(vehicle.inertia) - m * s_rg @ s_rg
    return out


def mass_matrix(vehicle: VehicleParams, hydro: HydroParams) -> np.ndarray:
    """M = M_RB + M_A (6, 6)."""
    return rigid_body_mass(vehicle, hydro) + hydro.added_mass


def hydro_constants(vehicle: VehicleParams, hydro: HydroParams) -> HydroConstants:
    """Pack the kernel's constants; raises if M is not positive definite."""
    rigid = rigid_body_mass(vehicle, hydro)
    mass = rigid + hydro.added_mass
    sym = 0.5 * (mass + mass.T)
    if np.linalg.eigvalsh(sym).min() <= 0.0:
        raise ValueError("M = M_RB + M_A is not positive definite; check added_mass and r_g")
    w = vehicle.mass * vehicle.g
    scalars = np.array([vehicle.mass, w, w * hydro.buoyancy_ratio, vehicle.l1, vehicle.l2,
                        vehicle.l3, vehicle.l4, vehicle.l5, 1.0 if hydro.coriolis else 0.0])
    return HydroConstants(np.linalg.inv(sym), np.array(hydro.added_mass, dtype=np.float64),
                          rigid[3:, 3:].copy(), np.array(hydro.r_g), np.array(hydro.r_b),
                          np.array(hydro.linear_damping), np.array(hydro.quadratic_damping),
                          scalars)


@numba.njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def body_rhs_kernel(nu, rot, u, k, out, a):
    """``tau - C(nu) nu - D(nu) nu - g(eta)`` into ``out`` (6,), ``nu`` relative velocity,
    ``rot`` the body-to-ground rotation; ``a`` is (6,) scratch for ``M_A nu``."""
    sc = k.scalars
    m = sc[_MASS]
    v0, v1, v2, w0, w1, w2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    fwd = u[0] + u[1]
    out[0] = fwd
    out[1] = 0.0
    out[2] = -(u[2] + u[3] + u[4])
    out[3] = (u[2] - u[3]) * sc[_L1]
    out[4] = (u[2] + u[3]) * sc[_L3] - u[4] * sc[_L4] - fwd * sc[_L5]
    out[5] = (u[0] - u[1]) * sc[_L2]
    for i in range(6):
        out[i] -= (k.linear[i] + k.quadratic[i] * abs(nu[i])) * nu[i]
    # -g(eta): f_g + f_b = (W - B) R' e3, moment r_g x (W R' e3) - r_b x (B R' e3)
    e0, e1, e2 = rot[2, 0], rot[2, 1], rot[2, 2]
    wt, bu = sc[_W], sc[_B]
    rg, rb = k.r_g, k.r_b
    out[0] += (wt - bu) * e0
    out[1] += (wt - bu) * e1
    out[2] += (wt - bu) * e2
    g3, g4, g5 = _cross(rg[0], rg[1], rg[2], wt * e0, wt * e1, wt * e2)
    b3, b4, b5 = _cross(rb[0], rb[1], rb[2], bu * e0, bu * e1, bu * e2)
    out[3] += g3 - b3
    out[4] += g4 - b4
    out[5] += g5 - b5
    if sc[_CORIOLIS] == 0.0:
        return
    # C_RB(nu) nu (eq. 3.57 form)
    c0, c1, c2 = _cross(w0, w1, w2, v0, v1, v2)
    x0, x1, x2 = _cross(w0, w1, w2, rg[0], rg[1], rg[2])
    y0, y1, y2 = _cross(w0, w1, w2, x0, x1, x2)
    io = k.inertia_o
    i0 = io[0, 0] * w0 + io[0, 1] * w1 + io[0, 2] * w2
    i1 = io[1, 0] * w0 + io[1, 1] * w1 + io[1, 2] * w2
    i2 = io[2, 0] * w0 + io[2, 1] * w1 + io[2, 2] * w2
    h0, h1, h2 = _cross(w0, w1, w2, i0, i1, i2)
    r0, r1, r2 = _cross(rg[0], rg[1], rg[2], c0, c1, c2)
    out[0] -= m * (c0 + y0)
    out[1] -= m * (c1 + y1)
    out[2] -= m * (c2 + y2)
    out[3] -= h0 + m * r0
    out[4] -= h1 + m * r1
    out[5] -= h2 + m * r2
    # C_A(nu) nu (eq. 6.43): [w x a1; v x a1 + w x a2], [a1; a2] = M_A nu
    ma = k.added
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += ma[i, j] * nu[j]
        a[i] = acc
    p0, p1, p2 = _cross(w0, w1, w2, a[0], a[1], a[2])
    q0, q1, q2 = _cross(v0, v1, v2, a[0], a[1], a[2])
    s0, s1, s2 = _cross(w0, w1, w2, a[3], a[4], a[5])
    out[0] -= p0
    out[1] -= p1
    out[2] -= p2
    out[3] -= q0 + s0
    out[4] -= q1 + s1
    out[5] -= q2 + s2


@numba.njit(cache=True)
def hydro_derivative_kernel(s, u, k, current, out):
    """ds/dt of the 12-state layout into ``out``; ``current`` is the ground-frame current
    velocity (3,), held constant."""
    phi, theta = s[6], s[8]
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    rot = np.empty((3, 3))
    rotation_kernel(phi, theta, s[10], rot)
    dphi, dth, dpsi = s[7], s[9], s[11]
    scratch = np.empty((4, 6))  # nu_r, the right-hand side, nu_r', M_A nu_r
    nu, rhs, acc, vc = scratch[0], scratch[1], scratch[2], np.empty(3)
    for i in range(3):
        nu[i] = rot[0, i] * s[1] + rot[1, i] * s[3] + rot[2, i] * s[5]
        vc[i] = rot[0, i] * current[0] + rot[1, i] * current[1] + rot[2, i] * current[2]
    # w = T(Theta)^-1 Theta'
    w0 = dphi - sth * dpsi
    w1 = cphi * dth + sphi * cth * dpsi
    w2 = -sphi * dth + cphi * cth * dpsi
    nu[3], nu[4], nu[5] = w0, w1, w2
    for i in range(3):
        nu[i] -= vc[i]
    body_rhs_kernel(nu, rot, u, k, rhs, scratch[3])
    for i in range(6):
        total = 0.0
        for j in range(6):
            total += k.mass_inv[i, j] * rhs[j]
        acc[i] = total
    # nu' = nu_r' + nu_c', nu_c' = [v_c x w; 0]; then p'' = R (v' + w x v)
    c0, c1, c2 = _cross(vc[0], vc[1], vc[2], w0, w1, w2)
    v0, v1, v2 = nu[0] + vc[0], nu[1] + vc[1], nu[2] + vc[2]
    t0, t1, t2 = _cross(w0, w1, w2, v0, v1, v2)
    b0, b1, b2 = acc[0] + c0 + t0, acc[1] + c1 + t1, acc[2] + c2 + t2
    for i in range(3):
        out[2 * i] = s[2 * i + 1]
        out[2 * i + 1] = rot[i, 0] * b0 + rot[i, 1] * b1 + rot[i, 2] * b2
    # d/dt of Theta' = T(Theta) w (module docstring); a = q sin(phi) + r cos(phi)
    pd, qd, rd = acc[3], acc[4], acc[5]
    a = w1 * sphi + w2 * cphi
    ad = qd * sphi + rd * cphi + dphi * dth
    out[6] = dphi
    out[7] = pd + ad * sth / cth + a * dth / (cth * cth)
    out[8] = dth
    out[9] = qd * cphi - rd * sphi - dphi * a
    out[10] = dpsi
    out[11] = (ad + a * sth * dth / cth) / cth


@numba.njit(cache=True)
def hydro_rk4_kernel(s, u, k, current, h, work):
    """One classical RK4 step of ``h`` in place on ``s`` (thrust and current held);
    ``work`` is (5, 12) scratch."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    hydro_derivative_kernel(s, u, k, current, k1)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * h * k1[i]
    hydro_derivative_kernel(tmp, u, k, current, k2)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * h * k2[i]
    hydro_derivative_kernel(tmp, u, k, current, k3)
    for i in range(12):
        tmp[i] = s[i] + h * k3[i]
    hydro_derivative_kernel(tmp, u, k, current, k4)
    for i in range(12):
        s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True)
def hydro_integrate_nodes_kernel(s, u, k, current, h, nodes, derivs, work):
    """As :func:`kambara_env.vehicle.dynamics.integrate_nodes_kernel`, on this plant."""
    nodes[0, :] = s
    hydro_derivative_kernel(s, u, k, current, derivs[0])
    for j in range(1, nodes.shape[0]):
        hydro_rk4_kernel(s, u, k, current, h, work)
        nodes[j, :] = s
        hydro_derivative_kernel(s, u, k, current, derivs[j])


def _current(current) -> np.ndarray:
    vc = np.zeros(3) if current is None else np.asarray(current, dtype=np.float64)
    if vc.shape != (3,) or not np.all(np.isfinite(vc)):
        raise ValueError(f"current = {current!r}; expected 3 finite ground-frame velocities "
                         "[m/s]")
    return vc


def hydro_derivative(state, thrust, vehicle: VehicleParams, hydro: HydroParams,
                     current=None) -> np.ndarray:
    """ds/dt (12,) of the hydrodynamic plant in the thesis' state layout."""
    out = np.empty(N_STATE)
    hydro_derivative_kernel(check_state(state), check_thrust(thrust),
                            hydro_constants(vehicle, hydro), _current(current), out)
    return out


def hydro_rk4_step(state, thrust, vehicle: VehicleParams, hydro: HydroParams, dt: float,
                   substeps: int = 1, current=None) -> np.ndarray:
    """Advance by ``dt`` with ``substeps`` RK4 steps (thrust and current held)."""
    check_step(dt, substeps)
    s = check_state(state).copy()
    u = check_thrust(thrust)
    k = hydro_constants(vehicle, hydro)
    vc = _current(current)
    work = np.empty((5, N_STATE))
    for _ in range(substeps):
        hydro_rk4_kernel(s, u, k, vc, dt / substeps, work)
    if not np.all(np.isfinite(s)):
        raise ValueError(f"hydro_rk4_step produced a non-finite state: {s}")
    return s


def body_velocity(state) -> np.ndarray:
    """nu = [R' p', T(Theta)^-1 Theta'] (6,) from the 12-state layout."""
    s = check_state(state)
    rot = np.empty((3, 3))
    rotation_kernel(s[6], s[8], s[10], rot)
    sphi, cphi, sth, cth = math.sin(s[6]), math.cos(s[6]), math.sin(s[8]), math.cos(s[8])
    w = [s[7] - sth * s[11], cphi * s[9] + sphi * cth * s[11], -sphi * s[9] + cphi * cth * s[11]]
    return np.concatenate([rot.T @ s[[1, 3, 5]], w])


def hydro_energy(state, vehicle: VehicleParams, hydro: HydroParams) -> float:
    """0.5 nu' M nu + V [J], ``V = (B - W) z + (R' e3) . (B r_b - W r_g)`` (z down),
    the potential of g(eta); conserved without damping, current and thrust."""
    s = check_state(state)
    nu = body_velocity(s)
    rot = np.empty((3, 3))
    rotation_kernel(s[6], s[8], s[10], rot)
    w = vehicle.mass * vehicle.g
    b = w * hydro.buoyancy_ratio
    potential = (b - w) * s[4] + rot[2] @ (b * np.array(hydro.r_b) - w * np.array(hydro.r_g))
    return float(0.5 * nu @ mass_matrix(vehicle, hydro) @ nu + potential)
