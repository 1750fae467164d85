"""The hydrodynamic plant against independent computations: the thesis model where the two
model the same physics, hand-derived dropped terms, Fossen's matrix forms, closed-form
terminal speeds and time constants, energy, currents and RK4's order."""

import math

import numpy as np
import pytest

from kambara_env.vehicle import hydro
from kambara_env.vehicle.dynamics import ground_frame_derivative, rotation_matrix
from kambara_env.vehicle.hydro_params import HydroParams
from kambara_env.vehicle.hydro_plant import DEFAULT_HYDRO
from kambara_env.vehicle.params import VehicleParams

P = VehicleParams.thesis()
THESIS_LIKE = HydroParams(linear_damping=(10.0,) * 6, r_b=(0.0, 0.0, -P.l6))
FULL = HydroParams.from_yaml(DEFAULT_HYDRO)
TRANSLATION_ROWS = [0, 1, 2, 3, 4, 5]


def simulate(state, thrust, hp, t_end, h=0.01, current=(0.0, 0.0, 0.0), vehicle=P, every=None):
    """RK4 with the compiled step; returns the final state (and the path if ``every``)."""
    s = np.array(state, dtype=float)
    k = hydro.hydro_constants(vehicle, hp)
    u, vc, work = np.asarray(thrust, float), np.asarray(current, float), np.empty((5, 12))
    path = [s.copy()]
    for _ in range(int(round(t_end / h))):
        hydro.hydro_rk4_kernel(s, u, k, vc, h, work)
        if every:
            path.append(s.copy())
    return (s, np.array(path)) if every else s


def random_state(rng, level=False):
    s = rng.uniform(-0.5, 0.5, 12)
    s[[6, 8]] = 0.0 if level else rng.uniform(-0.8, 0.8, 2)
    s[10] = rng.uniform(-math.pi, math.pi)
    return s


def test_translation_equals_thesis_model_at_any_state():
    """M_A = 0, D_q = 0, r_g = 0, r_b = (0, 0, -l6), no current: the linear rows are
    Newton's law in the ground frame, as the thesis writes it (C_RB's m w x v is exactly
    what turns R v' into p''; isotropic friction commutes with R)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        s, u = random_state(rng), rng.uniform(-5, 5, 5)
        ours = hydro.hydro_derivative(s, u, P, THESIS_LIKE)
        np.testing.assert_allclose(ours[TRANSLATION_ROWS],
                                   ground_frame_derivative(s, u, P)[TRANSLATION_ROWS],
                                   rtol=1e-12, atol=1e-12)


def test_rotation_equals_thesis_model_where_the_dropped_terms_vanish():
    """Level attitude and one rate at a time: T(Theta) = I, no gyroscopic or Euler-rate
    products, and both restoring moments agree (they differ by cos(phi) in pitch)."""
    rng = np.random.default_rng(2)
    for axis in (7, 9, 11):
        s = random_state(rng, level=True)
        s[[7, 9, 11]] = 0.0
        s[axis] = rng.uniform(-1, 1)
        u = rng.uniform(-5, 5, 5)
        np.testing.assert_allclose(hydro.hydro_derivative(s, u, P, THESIS_LIKE),
                                   ground_frame_derivative(s, u, P), rtol=1e-12, atol=1e-12)
    # roll only, or pitch only: restoring and the Euler kinematics agree with the thesis
    for angle in (6, 8):
        s = np.zeros(12)
        s[angle] = 0.4
        np.testing.assert_allclose(hydro.hydro_derivative(s, np.zeros(5), P, THESIS_LIKE),
                                   ground_frame_derivative(s, np.zeros(5), P), atol=1e-12)


def test_terms_the_thesis_drops_match_the_hand_derivation():
    """At level attitude with rates (p, q, r): hydro - thesis = T_dot w - I^-1 (w x I w)
    = [qr - (Izz - Iyy) qr / Ixx, -pr - (Ixx - Izz) pr / Iyy, pq - (Iyy - Ixx) pq / Izz]."""
    ixx, iyy, izz = P.inertia
    s = np.zeros(12)
    p, q, r = 0.3, -0.5, 0.7
    s[[7, 9, 11]] = p, q, r
    diff = hydro.hydro_derivative(s, np.zeros(5), P, THESIS_LIKE) - ground_frame_derivative(
        s, np.zeros(5), P)
    expected = [q * r - (izz - iyy) * q * r / ixx, -p * r - (ixx - izz) * p * r / iyy,
                p * q - (iyy - ixx) * p * q / izz]
    np.testing.assert_allclose(diff[[7, 9, 11]], expected, rtol=1e-12)
    np.testing.assert_allclose(diff[TRANSLATION_ROWS], 0.0, atol=1e-12)
    # roll and pitch together: the thesis' pitch restoring has cos(phi), Fossen's has not
    s = np.zeros(12)
    s[6], s[8] = 0.3, 0.2
    ours = hydro.hydro_derivative(s, np.zeros(5), P, THESIS_LIKE)
    b_l6 = P.mass * P.g * P.l6
    w_dot = np.array([-b_l6 * math.cos(0.2) * math.sin(0.3) / ixx,
                      -b_l6 * math.sin(0.2) / iyy, 0.0])
    sp, cp, tt, ct = math.sin(0.3), math.cos(0.3), math.tan(0.2), math.cos(0.2)
    t_mat = np.array([[1, sp * tt, cp * tt], [0, cp, -sp], [0, sp / ct, cp / ct]])
    np.testing.assert_allclose(ours[[7, 9, 11]], t_mat @ w_dot, rtol=1e-12)


def test_without_coriolis_translation_matches_the_thesis_when_not_rotating():
    hp = HydroParams(linear_damping=(10.0,) * 6, r_b=(0.0, 0.0, -P.l6), coriolis=False)
    rng = np.random.default_rng(3)
    s, u = random_state(rng), rng.uniform(-5, 5, 5)
    s[[7, 9, 11]] = 0.0
    np.testing.assert_allclose(hydro.hydro_derivative(s, u, P, hp)[TRANSLATION_ROWS],
                               ground_frame_derivative(s, u, P)[TRANSLATION_ROWS], atol=1e-12)


def coriolis_matrix(vehicle, hp, nu):
    """C_RB (Fossen 2011, eq. 3.57) + C_A (eq. 6.43) built as matrices, independently of
    the kernel's cross products."""
    m, s = vehicle.mass, hydro.skew
    w = nu[3:]
    i_o = hydro.rigid_body_mass(vehicle, hp)[3:, 3:]
    rg = np.array(hp.r_g)
    c_rb = np.block([[m * s(w), -m * s(w) @ s(rg)], [m * s(rg) @ s(w), -s(i_o @ w)]])
    a = hp.added_mass @ nu
    c_a = np.block([[np.zeros((3, 3)), -s(a[:3])], [-s(a[:3]), -s(a[3:])]])
    return c_rb + c_a


def test_coriolis_is_skew_symmetric_and_the_kernel_applies_it():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(6, 6))
    hp = HydroParams(added_mass=a @ a.T + np.eye(6), r_g=(0.02, -0.01, 0.03), r_b=(0, 0, 0))
    k = hydro.hydro_constants(P, hp)
    for _ in range(20):
        nu = rng.normal(size=6)
        c = coriolis_matrix(P, hp, nu)
        np.testing.assert_allclose(c + c.T, 0.0, atol=1e-12)
        out = np.empty(6)
        hydro.body_rhs_kernel(nu, np.eye(3), np.zeros(5), k, out, np.empty(6))
        # no thrust or damping; at level the restoring moment is r_g x [0, 0, W]
        wt = P.mass * P.g
        restoring = np.concatenate([np.zeros(3), np.cross(hp.r_g, [0, 0, wt])])
        np.testing.assert_allclose(out - restoring, -c @ nu, rtol=1e-10, atol=1e-10)
        assert abs(nu @ (out - restoring)) < 1e-9 * np.abs(c @ nu).max()


def test_mass_matrix_is_spd_and_has_fossens_blocks():
    rg = np.array([0.01, -0.02, 0.05])
    hp = HydroParams(added_mass=FULL.added_mass, r_g=tuple(rg))
    m_rb = hydro.rigid_body_mass(P, hp)
    m = P.mass
    np.testing.assert_allclose(m_rb[:3, 3:], m * np.array([[0, rg[2], -rg[1]],
                                                           [-rg[2], 0, rg[0]],
                                                           [rg[1], -rg[0], 0]]))
    # parallel axis: I_o = I_g + m (|r|^2 I - r r')
    np.testing.assert_allclose(m_rb[3:, 3:], np.diag(P.inertia) + m * (rg @ rg * np.eye(3)
                                                                       - np.outer(rg, rg)))
    mass = hydro.mass_matrix(P, hp)
    np.testing.assert_allclose(mass, mass.T)
    assert np.linalg.eigvalsh(mass).min() > 0


def test_energy_is_conserved_without_damping_and_decreases_with_it():
    hp = HydroParams(added_mass=FULL.added_mass, r_g=(0.01, 0.0, 0.02), r_b=(0.0, 0.0, -0.15))
    s0 = np.array([0, 0.3, 0, -0.2, 1, 0.1, 0.2, 0.4, -0.1, -0.3, 0.5, 0.6])
    e0 = hydro.hydro_energy(s0, P, hp)
    drift = []
    for h in (0.02, 0.01):
        s = simulate(s0, np.zeros(5), hp, 5.0, h=h)
        drift.append(abs(hydro.hydro_energy(s, P, hp) - e0))
    assert drift[1] < 1e-6 * abs(e0)
    assert drift[1] < drift[0] / 8  # fourth order (16x), with margin
    damped = HydroParams(added_mass=FULL.added_mass, linear_damping=FULL.linear_damping,
                         quadratic_damping=FULL.quadratic_damping, r_b=(0.0, 0.0, -0.15))
    _, path = simulate(s0, np.zeros(5), damped, 5.0, h=0.01, every=1)
    energy = np.array([hydro.hydro_energy(s, P, damped) for s in path])
    assert np.all(np.diff(energy) <= 1e-12) and energy[-1] < 0.2 * energy[0]


def surge_thrust(force):
    """T1 = T2 = F/2 with T3..T5 cancelling the pitch moment -(T1+T2) l5 and the heave force:
    (T3 + T4)(l3 + l4) = F l5, T5 = -(T3 + T4)."""
    t34 = force * P.l5 / (P.l3 + P.l4)
    return np.array([force / 2, force / 2, t34 / 2, t34 / 2, -t34])


def test_terminal_surge_speed_is_the_damping_closed_form():
    force = 20.0
    s = simulate(np.zeros(12), surge_thrust(force), FULL, 40.0, h=0.02)
    d_l, d_q = FULL.linear_damping[0], FULL.quadratic_damping[0]
    u_inf = (-d_l + math.sqrt(d_l**2 + 4 * d_q * force)) / (2 * d_q)
    assert s[1] == pytest.approx(u_inf, rel=1e-6)
    np.testing.assert_allclose(s[[3, 5, 6, 7, 8, 9, 11]], 0.0, atol=1e-9)


def test_surge_rise_shows_the_added_mass_time_constant():
    """Linear damping only: u(t) = F/d (1 - exp(-t d / (m + X_udot)))."""
    hp = HydroParams(added_mass=FULL.added_mass, linear_damping=FULL.linear_damping,
                     r_b=(0.0, 0.0, -0.15))
    force, d = 8.0, FULL.linear_damping[0]
    tau = (P.mass + FULL.added_mass[0, 0]) / d
    _, path = simulate(np.zeros(12), surge_thrust(force), hp, 20.0, h=0.01, every=1)
    t = np.arange(len(path)) * 0.01
    np.testing.assert_allclose(path[:, 1], force / d * (1 - np.exp(-t / tau)), atol=1e-9)
    assert tau > 1.4 * P.mass / d  # the thesis plant's time constant is m/d


def test_passive_vehicle_drifts_with_a_constant_current():
    current = np.array([0.3, -0.2, 0.05])
    s = simulate(np.zeros(12) + np.eye(12)[10] * 0.7, np.zeros(5), FULL, 300.0, h=0.1,
                 current=current)
    np.testing.assert_allclose(s[[1, 3, 5]], current, atol=1e-4)
    # level and at rest relative to the water; the heading has turned a little (the Munk
    # moment u v (Y_vdot - X_udot) of the added mass while the vehicle was accelerated)
    np.testing.assert_allclose(s[[6, 7, 8, 9, 11]], 0.0, atol=1e-6)
    assert 0.0 < abs(s[10] - 0.7) < 0.1


def test_current_is_relative_velocity_only():
    """Moving with the current is the same as resting in still water (nu_r = nu - nu_c)."""
    rng = np.random.default_rng(5)
    s = random_state(rng)
    current = rng.normal(size=3) * 0.3
    moved = s.copy()
    moved[[1, 3, 5]] += current
    u = rng.uniform(-5, 5, 5)
    still = hydro.hydro_derivative(s, u, P, FULL)
    with_current = hydro.hydro_derivative(moved, u, P, FULL, current=current)
    # ground acceleration differs only by d/dt of the current's body components turning,
    # which is zero in the ground frame: the accelerations are equal
    np.testing.assert_allclose(with_current[[1, 3, 5, 7, 9, 11]], still[[1, 3, 5, 7, 9, 11]],
                               rtol=1e-10, atol=1e-10)


def rk4_orders(hp, s0, u, current, t_end=1.0):
    ref = simulate(s0, u, hp, t_end, h=0.0005, current=current)
    errors = [np.abs(simulate(s0, u, hp, t_end, h=h, current=current) - ref).max()
              for h in (0.1, 0.05, 0.025, 0.0125)]
    return np.log2(np.array(errors[:-1]) / np.array(errors[1:]))


def test_rk4_is_fourth_order_on_the_hydrodynamic_plant():
    """Added mass, Coriolis, CG offset, net buoyancy, linear damping and a current: order 4.
    The quadratic damping's |nu| nu is only C^1 where a velocity crosses zero, which caps
    the observed order of any fixed-step method on such a trajectory: with it the error
    still falls, at least second order on average over three halvings."""
    s0 = np.array([0, 0.6, 0, 0.3, 1, 0.2, 0.2, 0.5, -0.1, 0.4, 0.0, 0.8])
    u = np.array([8.0, 2.0, -3.0, -4.0, 2.0])
    smooth = HydroParams(added_mass=FULL.added_mass, linear_damping=FULL.linear_damping,
                         r_g=(0.01, 0.0, 0.02), r_b=(0.0, 0.0, -0.15), buoyancy_ratio=1.02)
    orders = rk4_orders(smooth, s0, u, (0.2, 0.1, 0.0))
    assert np.all((orders > 3.8) & (orders < 4.2)), orders
    rough = rk4_orders(FULL, s0, u, (0.2, 0.1, 0.0))
    assert np.all(rough > 1.0) and rough.mean() > 2.0, rough


def test_kinematics_round_trip_and_rotation_is_shared():
    rng = np.random.default_rng(6)
    s = random_state(rng)
    nu = hydro.body_velocity(s)
    r = rotation_matrix(s[6], s[8], s[10])
    np.testing.assert_allclose(r @ nu[:3], s[[1, 3, 5]], atol=1e-14)
    sp, cp, tt, ct = math.sin(s[6]), math.cos(s[6]), math.tan(s[8]), math.cos(s[8])
    t_mat = np.array([[1, sp * tt, cp * tt], [0, cp, -sp], [0, sp / ct, cp / ct]])
    np.testing.assert_allclose(t_mat @ nu[3:], s[[7, 9, 11]], atol=1e-14)
