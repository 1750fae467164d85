"""Consistency (NEES/NIS), gating and divergence recovery."""

import math

import numpy as np
import pytest

from estimators import (
    FilterDivergedError,
    KalmanFilter,
    chi2_bounds,
    gate_threshold,
    in_bounds,
    nees,
    nis,
)

F = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.95]])
H = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
Q = np.diag([1e-3, 1e-3, 1e-2])
R = np.diag([0.05, 0.1])


def _simulate(rng, steps, x0, P0, q_scale=1.0, runs=1):
    """Monte Carlo: per run, the NEES at every step and the NIS at every step."""
    all_nees, all_nis = np.zeros((runs, steps)), np.zeros((runs, steps))
    for r in range(runs):
        x = rng.multivariate_normal(x0, P0)
        kf = KalmanFilter(F, None, H, Q * q_scale, R, x0, P0)
        for k in range(steps):
            x = F @ x + rng.multivariate_normal(np.zeros(3), Q)
            z = H @ x + rng.multivariate_normal(np.zeros(2), R)
            kf.predict()
            kf.update(z)
            all_nis[r, k] = kf.nis
            all_nees[r, k] = nees(x, kf.x, kf.P)
    return all_nees, all_nis


def test_chi2_bounds_against_monte_carlo_of_chi2_means():
    rng = np.random.default_rng(0)
    lo, hi = chi2_bounds(3, 50, 0.95)
    means = rng.chisquare(3, size=(20000, 50)).mean(axis=1)
    inside = np.mean((means >= lo) & (means <= hi))
    assert inside == pytest.approx(0.95, abs=0.01)
    assert gate_threshold(2, 0.99) == pytest.approx(-2 * np.log(0.01))  # chi2(2) closed form


def test_nees_and_nis_functions_match_explicit_inverse():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((3, 3))
    P = A @ A.T + np.eye(3)
    e = rng.standard_normal(3)
    assert nees(e + 1.0, np.ones(3), P) == pytest.approx(e @ np.linalg.inv(P) @ e)
    assert nis(e, P) == pytest.approx(e @ np.linalg.inv(P) @ e)


def test_long_run_nis_and_monte_carlo_nees_inside_95_percent_bounds():
    rng = np.random.default_rng(12345)
    x0, P0 = np.zeros(3), np.eye(3) * 0.5
    # NIS of a consistent filter is white: time-average of one long run
    _, nis_run = _simulate(rng, 3000, x0, P0)
    assert in_bounds(nis_run[0], dof=2)
    # NEES is correlated in time: average over independent runs at fixed times
    nees_mc, nis_mc = _simulate(rng, 40, x0, P0, runs=100)
    lo, hi = chi2_bounds(3, 100)
    assert lo <= nees_mc[:, -1].mean() <= hi
    assert lo <= nees_mc[:, 9].mean() <= hi
    # and the same checks detect an inconsistent (over-confident) filter
    nees_bad, nis_bad = _simulate(rng, 40, x0, P0, q_scale=0.01, runs=100)
    assert not lo <= nees_bad[:, -1].mean() <= hi
    assert not in_bounds(nis_bad[:, -1], dof=2)


def test_gating_rejects_exactly_the_injected_outliers():
    rng = np.random.default_rng(3)
    kf = KalmanFilter(F, None, H, Q, R, np.zeros(3), np.eye(3) * 0.1, gate_probability=0.9999)
    x = np.zeros(3)
    outliers = set(range(50, 1000, 37))
    errs = []
    for k in range(1000):
        x = F @ x + rng.multivariate_normal(np.zeros(3), Q)
        z = H @ x + rng.multivariate_normal(np.zeros(2), R)
        if k in outliers:
            z = z + np.array([50.0, -80.0])
        kf.predict()
        x_before, P_before = kf.x.copy(), kf.P.copy()
        accepted = kf.update(z)
        assert accepted == (k not in outliers)
        if not accepted:
            np.testing.assert_array_equal(kf.x, x_before)
            np.testing.assert_array_equal(kf.P, P_before)
            assert kf.nis > gate_threshold(2, 0.9999)
        errs.append(np.abs(kf.x - x).max())
    assert kf.n_gated == len(outliers)
    assert max(errs) < 2.0
    # without the gate the outliers drag the estimate far away
    plain = KalmanFilter(F, None, H, Q, R, np.zeros(3), np.eye(3) * 0.1)
    plain.update(np.array([50.0, -80.0]))
    assert np.abs(plain.x).max() > 10


@pytest.mark.parametrize("poison", ["nan", "negative"])
def test_divergence_recovery_resets_and_never_returns_nan(poison):
    P0_reset = np.eye(3) * 2.0
    kf = KalmanFilter(F, None, H, Q, R, np.zeros(3), np.eye(3), P0_reset=P0_reset)
    rng = np.random.default_rng(4)
    for _ in range(5):
        kf.predict()
        kf.update(rng.standard_normal(2) * 0.1)
    good = kf.x.copy()
    if poison == "nan":
        kf.P[1, 1] = np.nan
    else:
        kf.P[:] = np.diag([1.0, -5.0, 1.0])
    kf.predict()
    assert kf.n_resets == 1
    assert kf.last_reset.step == "predict"
    assert ("not finite" if poison == "nan" else "positive semi-definite") in kf.last_reset.reason
    np.testing.assert_array_equal(kf.x, good)  # re-initialised around the last good estimate
    np.testing.assert_array_equal(kf.P, P0_reset)
    for _ in range(20):
        kf.predict()
        kf.update(rng.standard_normal(2) * 0.1)
        assert np.all(np.isfinite(kf.x)) and np.all(np.isfinite(kf.P))
    assert kf.n_resets == 1


def test_divergence_in_update_and_raise_mode():
    kf = KalmanFilter(F, None, H, Q, R, np.zeros(3), np.eye(3))
    kf.x[0] = np.inf  # poisoned state
    assert kf.update(np.zeros(2)) is False
    assert kf.n_resets == 1 and np.all(np.isfinite(kf.x))
    strict = KalmanFilter(F, None, H, Q, R, np.zeros(3), np.eye(3), on_divergence="raise")
    strict.P[:] = np.diag([1.0, -5.0, 1.0])
    with pytest.raises(FilterDivergedError, match=r"KalmanFilter.predict.*-5"):
        strict.predict()


def _chi2_even_cdf(x: float, k: int) -> float:
    """Closed form for even k = 2m: 1 - exp(-x/2) sum_{j<m} (x/2)^j / j!."""
    term, total = 1.0, 0.0
    for j in range(k // 2):
        total += term
        term *= (x / 2.0) / (j + 1)
    return 1.0 - math.exp(-x / 2.0) * total


def _chi2_even_ppf(p: float, k: int) -> float:
    lo, hi = 0.0, 10.0 * k + 100.0
    for _ in range(200):                 # bisection of the closed-form CDF
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chi2_even_cdf(mid, k) < p else (lo, mid)
    return 0.5 * (lo + hi)


def test_chi2_bounds_reference_values():
    # chi2 with 2 dof is exponential with mean 2: the quantile of p is -2 ln(1 - p).
    lo, hi = chi2_bounds(2, 1, 0.95)
    assert (lo, hi) == pytest.approx((-2.0 * math.log(0.975), -2.0 * math.log(0.025)),
                                     rel=1e-12)
    assert (lo, hi) == pytest.approx((0.0506356, 7.3777589), abs=1e-7)
    # the mean of N values: N mean ~ chi2(N dof), here 3 x 2 = 6 and 1 x 10 dof
    lo, hi = chi2_bounds(2, 3, 0.9)
    assert (lo, hi) == pytest.approx((_chi2_even_ppf(0.05, 6) / 3, _chi2_even_ppf(0.95, 6) / 3),
                                     rel=1e-9)
    lo, hi = chi2_bounds(10, 1, 0.99)
    assert (lo, hi) == pytest.approx((_chi2_even_ppf(0.005, 10), _chi2_even_ppf(0.995, 10)),
                                     rel=1e-9)
