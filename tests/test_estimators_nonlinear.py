"""EKF and UKF: linear-model equivalence with the KF, angle handling, Jacobians, errors."""

import numpy as np
import pytest

from estimators import (
    CovarianceNotPositiveDefinite,
    ExtendedKalmanFilter,
    KalmanFilter,
    UnscentedKalmanFilter,
    circular_mean,
    numerical_jacobian,
    wrap_angles,
)


def _linear(rng, n=4, m=2, l=3):
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    H = rng.standard_normal((l, n))
    D = rng.standard_normal((l, m))
    A = rng.standard_normal((n, n))
    Q = 0.1 * A @ A.T + 0.05 * np.eye(n)
    R = np.diag(rng.uniform(0.2, 1.0, l))
    return F, B, H, D, Q, R


def _run_against_kf(make, steps=15, rtol=1e-9, atol=1e-10):
    rng = np.random.default_rng(11)
    F, B, H, D, Q, R = _linear(rng)
    x0, P0 = rng.standard_normal(4), np.eye(4)
    kf = KalmanFilter(F, B, H, Q, R, x0, P0, D=D)
    other = make(lambda x, u: F @ x + B @ u, lambda x, u: H @ x + D @ u, Q, R, x0, P0)
    for _ in range(steps):
        u, z = rng.standard_normal(2), rng.standard_normal(3)
        kf.predict(u)
        other.predict(u)
        kf.update(z, u)
        other.update(z, u)
        np.testing.assert_allclose(other.x, kf.x, rtol=rtol, atol=atol)
        np.testing.assert_allclose(other.P, kf.P, rtol=rtol, atol=atol)
        assert other.nis == pytest.approx(kf.nis, rel=1e-5, abs=1e-8)


def test_ekf_on_a_linear_model_equals_the_kf():
    _run_against_kf(ExtendedKalmanFilter, rtol=1e-7, atol=1e-8)  # finite differences


def test_ekf_with_analytic_jacobians_equals_the_kf_tightly():
    rng = np.random.default_rng(11)
    F, B, H, D, Q, R = _linear(rng)
    _run_against_kf(
        lambda f, h, Q, R, x0, P0: ExtendedKalmanFilter(
            f, h, Q, R, x0, P0, F_jac=lambda x, u: F, H_jac=lambda x, u: H
        )
    )


@pytest.mark.parametrize("alpha", [1e-3, 0.5, 1.0])
def test_ukf_on_a_linear_model_equals_the_kf(alpha):
    tol = 1e-6 if alpha == 1e-3 else 1e-9  # alpha=1e-3 has weights of order 1e6
    _run_against_kf(
        lambda *a: UnscentedKalmanFilter(*a, alpha=alpha), rtol=tol, atol=tol
    )


def test_ekf_wrapped_heading_innovation_is_two_degrees():
    """Heading estimate 359 deg, measurement 1 deg: the innovation is +2 deg."""
    x0 = np.array([np.deg2rad(359.0), 0.0])
    ekf = ExtendedKalmanFilter(
        lambda x, u: x, lambda x, u: x[:1], np.eye(2) * 1e-4, np.array([[0.01]]), x0,
        np.eye(2) * 0.01, residual=wrap_angles([0]),
    )
    ekf.update(np.array([np.deg2rad(1.0)]))
    assert np.rad2deg(ekf.y[0]) == pytest.approx(2.0, abs=1e-9)
    # and without the residual hook the naive difference is -358 deg
    naive = ExtendedKalmanFilter(
        lambda x, u: x, lambda x, u: x[:1], np.eye(2) * 1e-4, np.array([[0.01]]), x0,
        np.eye(2) * 0.01,
    )
    naive.update(np.array([np.deg2rad(1.0)]))
    assert np.rad2deg(naive.y[0]) == pytest.approx(-358.0, abs=1e-9)


def test_wrap_residual_range_and_circular_mean():
    r = wrap_angles([1])
    d = r(np.array([5.0, np.pi]), np.array([1.0, -np.pi]))
    assert d[0] == 4.0 and -np.pi <= d[1] < np.pi and abs(d[1]) < 1e-12
    m = circular_mean([0])(np.deg2rad([[359.0, 1.0], [1.0, 3.0]]), np.array([0.5, 0.5]))
    assert m[0] == pytest.approx(0.0, abs=1e-12)
    assert m[1] == pytest.approx(np.deg2rad(2.0))


def test_ukf_heading_wraps_with_residual_and_mean_hooks():
    x0 = np.array([np.deg2rad(359.0)])
    ukf = UnscentedKalmanFilter(
        lambda x, u: x, lambda x, u: x, [[1e-4]], [[0.01]], x0, [[0.01]], alpha=0.5,
        residual_x=wrap_angles([0]), residual_z=wrap_angles([0]),
        mean_x=circular_mean([0]), mean_z=circular_mean([0]),
    )
    ukf.predict()
    ukf.update(np.array([np.deg2rad(1.0)]))
    assert np.rad2deg(ukf.y[0]) == pytest.approx(2.0, abs=1e-6)
    # estimate moves towards 1 deg across 0, i.e. to 0 deg (half way, equal variances)
    assert np.rad2deg(np.arctan2(np.sin(ukf.x[0]), np.cos(ukf.x[0]))) == pytest.approx(
        0.0, abs=0.05)


def test_ukf_non_positive_definite_covariance_raises_clear_error():
    ukf = UnscentedKalmanFilter(
        lambda x, u: x, lambda x, u: x, np.eye(3) * 0.1, np.eye(3), np.zeros(3), np.eye(3),
        on_divergence="raise",
    )
    ukf.P[:] = np.diag([1.0, -0.5, 1.0])
    with pytest.raises(CovarianceNotPositiveDefinite, match=r"predict.*smallest eigenvalue -0.5"):
        ukf.predict()
    with pytest.raises(ValueError):  # it is a ValueError, not a LinAlgError
        ukf.update(np.zeros(3))


def test_ukf_non_pd_covariance_is_reset_by_default():
    ukf = UnscentedKalmanFilter(
        lambda x, u: x, lambda x, u: x, np.eye(3) * 0.1, np.eye(3), np.ones(3), np.eye(3) * 2,
    )
    ukf.P[:] = np.diag([1.0, -0.5, 1.0])
    ukf.predict()
    assert ukf.n_resets == 1
    assert "smallest eigenvalue -0.5" in ukf.last_reset.reason
    np.testing.assert_allclose(ukf.P, np.eye(3) * 2 + np.eye(3) * 0.1, atol=1e-9)
    np.testing.assert_allclose(ukf.x, np.ones(3))


def test_finite_difference_jacobian_matches_analytic():
    def f(x, u):
        return np.array([np.sin(x[0]) * x[1], x[1] ** 3 + np.exp(0.5 * x[2]), x[0] * x[2] + u])

    def J(x, u):
        return np.array([
            [np.cos(x[0]) * x[1], np.sin(x[0]), 0.0],
            [0.0, 3 * x[1] ** 2, 0.5 * np.exp(0.5 * x[2])],
            [x[2], 0.0, x[0]],
        ])

    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.standard_normal(3) * 2
        np.testing.assert_allclose(numerical_jacobian(f, x, 0.3), J(x, 0.3), rtol=1e-8,
                                   atol=1e-9)


def test_ekf_per_call_measurement_function_subset():
    F = np.eye(2)
    ekf = ExtendedKalmanFilter(lambda x, u: F @ x, lambda x, u: x, np.eye(2) * 0.01, np.eye(2),
                               np.zeros(2), np.eye(2))
    kf = KalmanFilter(F, None, np.eye(2), np.eye(2) * 0.01, np.eye(2), np.zeros(2), np.eye(2))
    ekf.update(np.array([0.7]), h=lambda x, u: x[1:], R=[[0.3]])
    kf.update(np.array([0.7]), H=[[0.0, 1.0]], R=[[0.3]])
    np.testing.assert_allclose(ekf.x, kf.x, atol=1e-9)
    np.testing.assert_allclose(ekf.P, kf.P, atol=1e-9)
