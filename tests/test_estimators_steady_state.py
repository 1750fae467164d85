"""Steady-state gain (DARE) and observability."""

import numpy as np
import pytest
import scipy.linalg

from estimators import KalmanFilter, NoSteadyStateError, observability, steady_state_gain

THESIS_NAMES = ["x", "dx", "y", "dy", "z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi"]


def thesis_model(Ts=0.05):
    """The thesis' linearised Kambara model, built locally (no project import)."""
    M, mu, g, l6 = 110.0, 10.0, 9.81, 0.15
    Ixx, Iyy, Izz = 9.9294, 10.4955, 26.1265
    A = np.zeros((12, 12))
    for i in range(0, 12, 2):
        A[i, i + 1] = 1.0
    A[1, 1] = A[3, 3] = A[5, 5] = -mu / M
    A[7, 6], A[7, 7] = -M * g * l6 / Ixx, -mu / Ixx
    A[9, 8], A[9, 9] = -M * g * l6 / Iyy, -mu / Iyy
    A[11, 11] = -mu / Izz
    C = np.zeros((7, 12))
    C[0], C[1], C[2] = A[1], A[3], A[5]
    C[3, 6] = C[4, 8] = C[5, 10] = C[6, 4] = 1.0
    return scipy.linalg.expm(A * Ts), C


def test_steady_state_gain_equals_the_limit_of_the_iterated_filter():
    rng = np.random.default_rng(21)
    n, l = 4, 2
    F = np.array([[1.0, 0.1, 0, 0], [0, 1.0, 0, 0], [0, 0, 0.9, 0.2], [0, 0, -0.2, 0.9]])
    H = rng.standard_normal((l, n))
    G = rng.standard_normal((n, 2))
    Q, R = np.diag([0.5, 0.2]), np.diag([0.3, 0.1])
    M, P, Z = steady_state_gain(F, H, Q, R, G=G)
    kf = KalmanFilter(F, None, H, Q, R, np.zeros(n), 10 * np.eye(n), G=G)
    for _ in range(2000):
        kf.predict()
        P_prior = kf.P.copy()
        kf.update(np.zeros(l))
    np.testing.assert_allclose(P, P_prior, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(M, kf.K, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(Z, kf.P, rtol=1e-8, atol=1e-10)
    # the DARE residual itself
    S = H @ P @ H.T + R
    rhs = F @ P @ F.T - F @ P @ H.T @ np.linalg.solve(S, H @ P @ F.T) + G @ Q @ G.T
    np.testing.assert_allclose(P, rhs, rtol=1e-9, atol=1e-11)


def test_undetectable_system_raises_naming_the_states_before_scipy():
    # a double integrator in "x" with only the velocity measured, plus a measured "y"
    F = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]])
    H = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(NoSteadyStateError, match=r"states x are unobservable") as ei:
        steady_state_gain(F, H, np.eye(3), np.eye(2), names=["x", "v", "y"])
    assert ei.value.undetectable == ["x"]
    assert "Failed to find a finite solution" not in str(ei.value)
    # a stable unobservable mode is detectable: a solution exists
    F2 = F.copy()
    F2[0, 0] = 0.9
    M, P, Z = steady_state_gain(F2, H, np.eye(3), np.eye(2))
    assert np.all(np.isfinite(P))


def test_thesis_model_observability_names_x_and_y():
    F, C = thesis_model()
    res = observability(F, C, names=THESIS_NAMES)
    assert (res.rank, res.n) == (10, 12)
    assert res.unobservable == ["x", "y"]
    assert "x, y" in res.report() and "rank 10 of 12" in res.report()
    # independent check: the basis is annihilated by C F^k, and e_x, e_y lie in it
    for k in range(12):
        np.testing.assert_allclose(C @ np.linalg.matrix_power(F, k) @ res.unobservable_basis,
                                   0, atol=1e-9)
    proj = res.unobservable_basis @ res.unobservable_basis.T
    np.testing.assert_allclose(np.diag(proj)[[0, 2]], 1.0, atol=1e-9)
    with pytest.raises(NoSteadyStateError, match=r"x, y"):
        steady_state_gain(F, C, np.eye(12), np.diag([1.5, 1.5, 1.5, 1, 1, 1, 0.1]),
                          names=THESIS_NAMES)


def test_observability_mixed_direction_is_readable():
    # only x - y is invisible: z measures x + y
    F = np.eye(2)
    res = observability(F, np.array([[1.0, 1.0]]), names=["x", "y"])
    assert res.rank == 1
    assert res.unobservable == ["0.707*x - 0.707*y"]
    full = observability(np.eye(2), np.eye(2), names=["x", "y"])
    assert full.observable and full.unobservable == []
