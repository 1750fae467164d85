"""Linear model vs the nonlinear model's Jacobians, finite differences and expm."""

import numpy as np
import pytest
import scipy.linalg

from kambara_env.vehicle import dynamics as dyn
from kambara_env.vehicle.linear import discretize, linear_model, linearize
from kambara_env.vehicle.params import VehicleParams

P = VehicleParams.thesis()


def finite_difference_jacobians(state, thrust, eps=1e-6):
    a = np.zeros((12, 12))
    b = np.zeros((12, 5))
    for j in range(12):
        d = np.zeros(12)
        d[j] = eps
        a[:, j] = (dyn.ground_frame_derivative(state + d, thrust, P)
                   - dyn.ground_frame_derivative(state - d, thrust, P)) / (2 * eps)
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        b[:, j] = (dyn.ground_frame_derivative(state, thrust + d, P)
                   - dyn.ground_frame_derivative(state, thrust - d, P)) / (2 * eps)
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linearize_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    state = rng.normal(scale=0.6, size=12)
    thrust = rng.normal(scale=5.0, size=5)
    a, b = linearize(P, state, thrust)
    a_fd, b_fd = finite_difference_jacobians(state, thrust)
    np.testing.assert_allclose(a, a_fd, atol=1e-8)
    np.testing.assert_allclose(b, b_fd, atol=1e-8)


def test_linearize_at_level_hover_is_the_linear_model():
    a_lin, b_lin, _, _ = linear_model(P)
    a, b = linearize(P, np.zeros(12), np.zeros(5))
    np.testing.assert_allclose(a, a_lin, atol=1e-15)
    np.testing.assert_allclose(b, b_lin, atol=1e-15)


def test_linearize_with_thrust_differs_only_where_thrust_turns_with_the_body():
    # Section 2.2.2's model keeps thrust along fixed axes; the ground-frame model turns it
    # with the body. With thrust at the level state (fwd = T1+T2, up = T3+T4+T5) exactly
    # four entries gain a term proportional to thrust: x''/theta = -up/M (tilting the
    # vertical thrust forward), y''/phi = up/M, y''/psi = fwd/M (yawing the forward
    # thrust), z''/theta = -fwd/M (pitching it down). Every other entry is equal.
    fwd, up = 3.0, 2.0
    thrust = np.array([1.0, 2.0, 0.5, 0.5, 1.0])
    a, b = linearize(P, np.zeros(12), thrust)
    a_lin, b_lin, _, _ = linear_model(P)
    diff = a - a_lin
    expected = np.zeros((12, 12))
    expected[dyn.DX, dyn.THETA] = -up / P.mass
    expected[dyn.DY, dyn.PSI] = fwd / P.mass
    expected[dyn.DY, dyn.PHI] = up / P.mass
    expected[dyn.DZ, dyn.THETA] = -fwd / P.mass
    np.testing.assert_allclose(diff, expected, atol=1e-15)
    np.testing.assert_allclose(b, b_lin, atol=1e-15)  # B is evaluated at the level state


def test_script_compat_reproduces_exactly_the_listed_slips():
    a, b, c, d = linear_model(P)
    a_s, b_s, c_s, d_s = linear_model(P, script_compat=True)
    changed_a = {tuple(i) for i in np.argwhere(a != a_s)}
    changed_c = {tuple(i) for i in np.argwhere(c != c_s)}
    changed_b = {tuple(i) for i in np.argwhere(b != b_s)}
    assert changed_a == {(dyn.DY, dyn.DY)}
    assert a_s[dyn.DY, dyn.DY] == -P.mu_y  # slip 1: not over M
    assert changed_c == {(1, dyn.DY)}
    assert changed_b == {(dyn.DTHETA, j) for j in range(5)}  # slip 4: pitch inputs gone
    assert np.all(b_s[dyn.DTHETA] == 0)
    np.testing.assert_array_equal(d, d_s)


def test_measurement_rows_read_accelerations_and_angles():
    a, b, c, d = linear_model(P)
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=12), rng.normal(size=5)
    z = c @ x + d @ u
    xdot = a @ x + b @ u
    np.testing.assert_allclose(z[:3], xdot[[dyn.DX, dyn.DY, dyn.DZ]])
    np.testing.assert_allclose(z[3:], x[[dyn.PHI, dyn.THETA, dyn.PSI, dyn.Z]])


def test_discretize_is_zero_order_hold():
    a, b, c, d = linear_model(P)
    dt = 0.05
    ad, bd, cd, dd = discretize(a, b, c, d, dt)
    # The augmented-matrix exponential gives Ad and Bd independently of scipy.signal.
    aug = np.zeros((17, 17))
    aug[:12, :12], aug[:12, 12:] = a, b
    e = scipy.linalg.expm(aug * dt)
    np.testing.assert_allclose(ad, e[:12, :12], atol=1e-13)
    np.testing.assert_allclose(bd, e[:12, 12:], atol=1e-13)
    np.testing.assert_array_equal(cd, c)
    np.testing.assert_array_equal(dd, d)
    with pytest.raises(ValueError, match="dt"):
        discretize(a, b, c, d, -1.0)


def test_discrete_model_tracks_nonlinear_model_at_small_angles():
    a, b, c, d = linear_model(P)
    ad, bd, _, _ = discretize(a, b, c, d, 0.05)
    x_lin = np.zeros(12)
    x_nl = np.zeros(12)
    thrust = np.array([0.5, 0.5, 0.2, 0.1, 0.2])
    for _ in range(100):
        x_lin = ad @ x_lin + bd @ thrust
        x_nl = dyn.rk4_step(x_nl, thrust, P, 0.05, substeps=2)
    np.testing.assert_allclose(x_lin, x_nl, atol=2e-3)
