"""Ground-frame dynamics against closed-form results and conservation laws."""

import math

import numpy as np
import pytest

from kambara_env.vehicle import dynamics as dyn
from kambara_env.vehicle.params import VehicleParams

P = VehicleParams.thesis()


def simulate(state, thrust, t_end, dt=0.01, params=P):
    s = np.array(state, dtype=float)
    for _ in range(int(round(t_end / dt))):
        s = dyn.rk4_step(s, thrust, params, dt)
    return s


def test_rotation_matrix_is_rz_ry_rx_and_orthonormal():
    phi, theta, psi = 0.3, -0.4, 2.0
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    r = dyn.rotation_matrix(phi, theta, psi)
    np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    # Section 2.1.2's element (2,3), which the script gets wrong (docs/thesis.md slip 2).
    assert r[1, 2] == pytest.approx(s(theta) * c(phi) * s(psi) - s(phi) * c(psi))


def test_terminal_surge_speed():
    # Forward thrust also pitches the vehicle by -(T1+T2) l5: the restoring moment balances
    # it at sin(theta) = -(T1+T2) l5 / (M g l6); the horizontal speed is then
    # (T1+T2) cos(theta) / mu_x and the heave speed -(T1+T2) sin(theta) / mu_z.
    t1 = t2 = 2.0
    fwd = t1 + t2
    end = simulate(np.zeros(12), [t1, t2, 0, 0, 0], t_end=200.0, dt=0.05)
    theta = math.asin(-fwd * P.l5 / (P.mass * P.g * P.l6))
    assert end[dyn.THETA] == pytest.approx(theta, rel=1e-6)
    assert end[dyn.DX] == pytest.approx(fwd * math.cos(theta) / P.mu_x, rel=1e-6)
    assert end[dyn.DZ] == pytest.approx(-fwd * math.sin(theta) / P.mu_z, rel=1e-5)
    # Without the pitch coupling the textbook (T1+T2)/mu_x holds.
    assert fwd / P.mu_x == pytest.approx(end[dyn.DX], rel=2e-5)


@pytest.mark.parametrize("axis,inertia_index", [(dyn.PHI, 0), (dyn.THETA, 1)])
def test_roll_and_pitch_natural_frequencies(axis, inertia_index):
    # Small oscillation: I q'' + mu q' + M g l6 q = 0, so the damped frequency is
    # sqrt(w0^2 - (mu / 2I)^2) with w0 = sqrt(M g l6 / I). Measured from zero crossings.
    inertia = P.inertia[inertia_index]
    w0 = math.sqrt(P.mass * P.g * P.l6 / inertia)
    wd = math.sqrt(w0**2 - (10.0 / (2 * inertia)) ** 2)
    s = np.zeros(12)
    s[axis] = 0.01
    dt, angles = 0.002, []
    for _ in range(int(6.0 / dt)):
        s = dyn.rk4_step(s, np.zeros(5), P, dt)
        angles.append(s[axis])
    a = np.array(angles)
    idx = np.flatnonzero(np.sign(a[1:]) != np.sign(a[:-1]))
    # Linear interpolation of each crossing time.
    times = [(i + a[i] / (a[i] - a[i + 1])) * dt for i in idx]
    half_period = np.mean(np.diff(times))
    assert math.pi / half_period == pytest.approx(wd, rel=1e-4)
    # The envelope decays as exp(-mu t / 2I): successive positive peaks (one damped
    # period 2 pi / wd apart) shrink by exp(-mu pi / (I wd)).
    peaks = [a[i] for i in range(1, len(a) - 1) if a[i - 1] < a[i] >= a[i + 1] and a[i] > 0]
    assert len(peaks) >= 3
    ratios = np.array(peaks[1:]) / np.array(peaks[:-1])
    np.testing.assert_allclose(ratios, math.exp(-10.0 * math.pi / (inertia * wd)), rtol=1e-3)


def test_rk4_global_error_falls_sixteen_fold_when_dt_halves():
    s0 = np.array([0, 0.3, 0, -0.1, 1.0, 0.05, 0.2, 0.1, -0.15, 0.0, 0.5, 0.2])
    thrust = np.array([3.0, 1.0, 2.0, -1.0, 0.5])
    reference = simulate(s0, thrust, 4.0, dt=0.0025)
    errors = [np.linalg.norm(simulate(s0, thrust, 4.0, dt=dt) - reference) for dt in (0.2, 0.1)]
    assert 13.0 < errors[0] / errors[1] < 19.0


def test_zero_thrust_from_rest_stays_at_rest():
    end = simulate(np.zeros(12), np.zeros(5), 10.0, dt=0.05)
    assert np.array_equal(end, np.zeros(12))


def test_energy_decays_monotonically_without_thrust():
    s = np.array([0, 0.5, 0, -0.3, 1, 0.2, 0.3, -0.5, -0.2, 0.4, 1.0, 0.8])
    energies = [dyn.mechanical_energy(s, P)]
    for _ in range(2000):
        s = dyn.rk4_step(s, np.zeros(5), P, 0.01)
        energies.append(dyn.mechanical_energy(s, P))
    e = np.array(energies)
    assert np.all(np.diff(e) < 0)
    assert e[-1] < 0.05 * e[0]


def test_pure_yaw_moment_keeps_ground_velocity_direction():
    s = np.zeros(12)
    s[dyn.DX] = 0.5
    course = []
    for _ in range(200):
        s = dyn.rk4_step(s, [2.0, -2.0, 0, 0, 0], P, 0.05)
        course.append(math.atan2(s[dyn.DY], s[dyn.DX]))
    assert s[dyn.PSI] > 0.5  # the body turned by more than 28 degrees
    assert max(abs(c) for c in course) < 1e-12  # the velocity did not


@pytest.mark.parametrize("bad_index,bad_value", [(4, np.nan), (11, np.inf)])
def test_non_finite_state_is_rejected_naming_entries(bad_index, bad_value):
    s = np.zeros(12)
    s[bad_index] = bad_value
    with pytest.raises(ValueError, match=dyn.STATE_NAMES[bad_index]):
        dyn.ground_frame_derivative(s, np.zeros(5), P)
    with pytest.raises(ValueError, match="non-finite"):
        dyn.rk4_step(s, np.zeros(5), P, 0.05)


def test_non_finite_thrust_and_wrong_shapes_are_rejected():
    with pytest.raises(ValueError, match="T3=nan"):
        dyn.ground_frame_derivative(np.zeros(12), [0, 0, np.nan, 0, 0], P)
    with pytest.raises(ValueError, match=r"thrust has shape \(4,\), expected \(5,\)"):
        dyn.rk4_step(np.zeros(12), np.zeros(4), P, 0.05)
    with pytest.raises(ValueError, match=r"state has shape \(3, 4\)"):
        dyn.rk4_step(np.zeros((3, 4)), np.zeros(5), P, 0.05)
    with pytest.raises(ValueError, match="dt"):
        dyn.rk4_step(np.zeros(12), np.zeros(5), P, 0.0)


def test_blow_up_raises_instead_of_returning_nan():
    s = np.zeros(12)
    s[dyn.DPSI] = 1e200
    with pytest.raises(ValueError, match="non-finite"):
        dyn.rk4_step(s, np.zeros(5), P, 1e120)
