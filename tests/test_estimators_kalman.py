"""Linear Kalman filter: each test compares two independent computations."""

import numpy as np
import pytest
import scipy.linalg

from estimators import KalmanFilter, kernels


def _random_model(rng, n=4, m=2, l=3):
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    H = rng.standard_normal((l, n))
    D = rng.standard_normal((l, m))
    A = rng.standard_normal((n, n))
    Q = 0.1 * A @ A.T + 0.01 * np.eye(n)
    C = rng.standard_normal((l, l))
    R = 0.2 * C @ C.T + 0.1 * np.eye(l)
    return F, B, H, D, Q, R


def test_static_problem_equals_batch_weighted_least_squares():
    rng = np.random.default_rng(1)
    n = 3
    x_true = rng.standard_normal(n)
    x0 = np.zeros(n)
    P0 = 4.0 * np.eye(n)
    kf = KalmanFilter(np.eye(n), None, np.zeros((2, n)), np.zeros((n, n)), np.eye(2), x0, P0)
    info = np.linalg.inv(P0)
    rhs = info @ x0
    for _ in range(30):
        H = rng.standard_normal((2, n))
        C = rng.standard_normal((2, 2))
        R = C @ C.T + 0.5 * np.eye(2)
        z = H @ x_true + rng.multivariate_normal(np.zeros(2), R)
        kf.predict()
        kf.update(z, H=H, R=R)
        Ri = np.linalg.inv(R)
        info += H.T @ Ri @ H
        rhs += H.T @ Ri @ z
    P_wls = np.linalg.inv(info)
    np.testing.assert_allclose(kf.x, P_wls @ rhs, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(kf.P, P_wls, rtol=1e-9, atol=1e-12)


def test_sequence_equals_gaussian_conditioning_of_the_joint():
    """x_T | z_1..z_T from the stacked joint Gaussian of (x0, w, v)."""
    rng = np.random.default_rng(2)
    n, m, l, q, T = 3, 2, 2, 2, 4
    F, B, H, D, _, R = _random_model(rng, n, m, l)
    G = rng.standard_normal((n, q))
    Q = np.diag([0.3, 0.7])
    x0 = rng.standard_normal(n)
    P0 = np.diag([1.0, 2.0, 0.5])
    us = rng.standard_normal((T, m))
    # noise vector xi = [x0 - mean (n), w_0..w_{T-1} (q each), v_1..v_T (l each)]
    N = n + T * q + T * l
    Sigma = scipy.linalg.block_diag(P0, *[Q] * T, *[R] * T)
    # x_k = a_k + A_k xi  (affine in xi)
    a, A = x0.copy(), np.zeros((n, N))
    A[:, :n] = np.eye(n)
    z_mean, z_map = [], []
    for k in range(T):
        a = F @ a + B @ us[k]
        A = F @ A
        A[:, n + k * q : n + (k + 1) * q] += G
        E = np.zeros((l, N))
        E[:, n + T * q + k * l : n + T * q + (k + 1) * l] = np.eye(l)
        z_mean.append(H @ a + D @ us[k])
        z_map.append(H @ A + E)
    z_mean = np.concatenate(z_mean)
    Z = np.vstack(z_map)
    xi = rng.multivariate_normal(np.zeros(N), Sigma)
    z_all = z_mean + Z @ xi
    Szz = Z @ Sigma @ Z.T
    Sxz = A @ Sigma @ Z.T
    x_cond = a + Sxz @ np.linalg.solve(Szz, z_all - z_mean)
    P_cond = A @ Sigma @ A.T - Sxz @ np.linalg.solve(Szz, Sxz.T)

    kf = KalmanFilter(F, B, H, Q, R, x0, P0, D=D, G=G)
    for k in range(T):
        kf.predict(us[k])
        assert kf.update(z_all[k * l : (k + 1) * l], us[k])
    np.testing.assert_allclose(kf.x, x_cond, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(kf.P, P_cond, rtol=1e-9, atol=1e-10)


def test_sequential_partial_updates_equal_one_stacked_update():
    rng = np.random.default_rng(3)
    n = 5
    F, B, _, _, Q, _ = _random_model(rng, n, 2, 3)
    H1, H2 = rng.standard_normal((2, n)), rng.standard_normal((3, n))
    D1, D2 = rng.standard_normal((2, 2)), rng.standard_normal((3, 2))
    R1, R2 = np.diag([0.5, 0.2]), np.diag([1.0, 0.3, 0.7])
    z1, z2, u = rng.standard_normal(2), rng.standard_normal(3), rng.standard_normal(2)
    Hs, Ds, Rs = np.vstack([H1, H2]), np.vstack([D1, D2]), scipy.linalg.block_diag(R1, R2)
    a = KalmanFilter(F, B, Hs, Q, Rs, np.ones(n), np.eye(n), D=Ds)
    b = KalmanFilter(F, B, Hs, Q, Rs, np.ones(n), np.eye(n), D=Ds)
    for kf in (a, b):
        kf.predict(u)
    a.update(z1, u, H=H1, R=R1, D=D1)
    a.update(z2, u, H=H2, R=R2, D=D2)
    b.update(np.concatenate([z1, z2]), u)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-10, atol=1e-12)
    assert a.y.shape == (3,) and b.y.shape == (5,)


def test_joseph_and_simple_forms_agree_with_a_numpy_reference():
    rng = np.random.default_rng(4)
    F, B, H, D, Q, R = _random_model(rng, 6, 2, 3)
    x, P = rng.standard_normal(6), np.eye(6)
    kfs = [KalmanFilter(F, B, H, Q, R, x, P, D=D, joseph=j) for j in (True, False)]
    for _ in range(10):
        u, z = rng.standard_normal(2), rng.standard_normal(3)
        # plain numpy reference
        x = F @ x + B @ u
        P = F @ P @ F.T + Q
        y = z - H @ x - D @ u
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ y
        P = (np.eye(6) - K @ H) @ P
        for kf in kfs:
            kf.predict(u)
            kf.update(z, u)
            np.testing.assert_allclose(kf.S, S, rtol=1e-10)
            np.testing.assert_allclose(kf.K, K, rtol=1e-8, atol=1e-12)
            assert kf.nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-10)
    for kf in kfs:
        np.testing.assert_allclose(kf.x, x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(kf.P, P, rtol=1e-8, atol=1e-12)


def test_raw_kernels_equal_the_textbook_recursion():
    # The compiled kernels against the plain-NumPy textbook filter (predict: F x + B u,
    # F P F' + Q; update: y = z - H x - D u, S = H P H' + R, K = P H' S^-1, Joseph form
    # (I - K H) P (I - K H)' + K R K'), on a 12-state, 7-output model.
    rng = np.random.default_rng(5)
    F, B, H, D, Q, R = _random_model(rng, 12, 5, 7)
    kf = KalmanFilter(F, B, H, Q, R, np.zeros(12), np.eye(12), D=D)
    x, P = np.zeros(12), np.eye(12)
    x_ref, P_ref = np.zeros(12), np.eye(12)
    y, S, K = np.zeros(7), np.zeros((7, 7)), np.zeros((12, 7))
    work = kernels.make_work(12, 7)
    I = np.eye(12)
    for _ in range(5):
        u, z = rng.standard_normal(5), rng.standard_normal(7)
        x_ref = F @ x_ref + B @ u
        P_ref = F @ P_ref @ F.T + Q
        y_ref = z - H @ x_ref - D @ u
        S_ref = H @ P_ref @ H.T + R
        K_ref = P_ref @ H.T @ np.linalg.inv(S_ref)
        x_ref = x_ref + K_ref @ y_ref
        IKH = I - K_ref @ H
        P_ref = IKH @ P_ref @ IKH.T + K_ref @ R @ K_ref.T
        assert kernels.kf_predict(x, P, F, B, u, Q, work) == 0
        nis, status = kernels.kf_update(x, P, z, H, D, u, R, y, S, K, work, np.inf, True, True)
        assert status == 0
        np.testing.assert_allclose(S, S_ref, rtol=1e-10)
        np.testing.assert_allclose(K, K_ref, rtol=1e-8, atol=1e-12)
        assert nis == pytest.approx(y_ref @ np.linalg.solve(S_ref, y_ref), rel=1e-10)
        kf.predict(u)                     # an extra: the class runs the same kernels
        kf.update(z, u)
        assert nis == pytest.approx(kf.nis, rel=1e-12)
    np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(x, kf.x, rtol=1e-12, atol=1e-12)


def test_seeded_runs_are_deterministic():
    def run(seed):
        rng = np.random.default_rng(seed)
        F, B, H, D, Q, R = _random_model(rng)
        kf = KalmanFilter(F, B, H, Q, R, np.zeros(4), np.eye(4), D=D)
        out = []
        for _ in range(20):
            u = rng.standard_normal(2)
            kf.predict(u)
            kf.update(rng.standard_normal(3), u)
            out.append(kf.x.copy())
        return np.array(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


# ---------------------------------------------------------------- bad input
def _args(n=12, m=5, l=7):
    return dict(
        F=np.eye(n), B=np.zeros((n, m)), H=np.zeros((l, n)), Q=np.eye(n), R=np.eye(l),
        x0=np.zeros(n), P0=np.eye(n),
    )


@pytest.mark.parametrize(
    "change, pattern",
    [
        (dict(F=np.zeros((12, 11))), r"F must be square.*\(12, 11\)"),
        (dict(F=np.eye(11)), r"F has shape \(11, 11\), expected \(12, 12\)"),
        (dict(H=np.zeros((7, 11))), r"H has 11 columns, expected n=12 \(the length of x0\)"),
        (dict(R=np.array([[1.0, 0.5], [0.0, 1.0]])), r"R has shape|R must be symmetric"),
        (dict(R=np.triu(np.ones((7, 7)))), r"R must be symmetric"),
        (dict(R=-np.eye(7)), r"R must be positive semi-definite.*-1"),
        (dict(Q=np.eye(10)), r"Q has shape \(10, 10\), expected \(12, 12\)"),
        (dict(x0=np.zeros((3, 4))), r"x0 must be a vector.*\(3, 4\)"),
        (dict(P0=np.eye(11)), r"P0 has shape \(11, 11\), expected \(12, 12\)"),
        (dict(B=np.zeros((11, 5))), r"B has 11 rows, expected 12"),
        (dict(x0=np.r_[np.zeros(11), np.nan]), r"x0 contains non-finite"),
    ],
)
def test_bad_constructor_arguments_name_the_argument(change, pattern):
    args = _args()
    args.update(change)
    with pytest.raises(ValueError, match=pattern):
        KalmanFilter(**args)


def test_bad_update_and_predict_arguments():
    kf = KalmanFilter(**_args(), D=np.zeros((7, 5)))
    with pytest.raises(ValueError, match=r"z has length 6, expected 7"):
        kf.update(np.zeros(6))
    with pytest.raises(ValueError, match=r"z contains non-finite.*\[3\]"):
        kf.update(np.array([0, 0, 0, np.nan, 0, 0, 0.0]))
    with pytest.raises(ValueError, match=r"u contains non-finite"):
        kf.predict(np.array([0, np.inf, 0, 0, 0.0]))
    with pytest.raises(ValueError, match=r"u has length 4, expected 5"):
        kf.predict(np.zeros(4))
    with pytest.raises(ValueError, match=r"D has 4 columns, expected 5"):
        kf.update(np.zeros(7), D=np.zeros((7, 4)))
    with pytest.raises(ValueError, match=r"H has 3 rows but no R"):
        kf.update(np.zeros(3), H=np.zeros((3, 12)))
    # a rejected call leaves the filter untouched
    np.testing.assert_array_equal(kf.x, np.zeros(12))
    np.testing.assert_array_equal(kf.P, np.eye(12))


def test_strided_inputs_and_list_inputs_give_the_same_result():
    rng = np.random.default_rng(6)
    F, B, H, D, Q, R = _random_model(rng)
    a = KalmanFilter(F, B, H, Q, R, np.zeros(4), np.eye(4), D=D)
    b = KalmanFilter(F, B, H, Q, R, np.zeros(4), np.eye(4), D=D)
    U = rng.standard_normal((2, 2)).T.copy(order="C").T  # Fortran order: strided rows
    Z = np.asfortranarray(rng.standard_normal((2, 3)))
    for k in range(2):
        a.predict(U[k])
        a.update(Z[k], U[k])
        b.predict(U[k].tolist())
        b.update(Z[k].tolist(), U[k].tolist())
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
