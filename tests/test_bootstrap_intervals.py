"""The consistency table's intervals (issue 11 section 3): the bootstrap-t against the
Student t interval where that is exact, and the coverage of a known mean by each 95 %
interval on a skewed closed-form case (chi-square), where the percentile interval is
known to under-cover (README *Consistency*, ``scripts/bootstrap_coverage.py``)."""

import math

import numpy as np
import pytest
from scipy import stats

from agents.stats import bootstrap_ci, bootstrap_t_ci, interval_coverage


def _student_t(x, _rng):
    x = np.asarray(x)
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return x.mean(), x.mean() - half, x.mean() + half


def test_bootstrap_t_ci_is_the_student_t_interval_for_normal_values():
    # For normal values t* follows Student's t with n - 1 dof, so the studentized
    # interval's ends come to mean -+ t_{0.975, n-1} s / sqrt(n) up to resampling noise.
    x = np.random.default_rng(3).normal(2.0, 0.5, size=200)
    mean, lo, hi = bootstrap_t_ci(x, np.random.default_rng(4), n_boot=8000)
    _, t_lo, t_hi = _student_t(x, None)
    half = (t_hi - t_lo) / 2
    assert mean == pytest.approx(x.mean())
    assert lo == pytest.approx(t_lo, abs=0.06 * half)
    assert hi == pytest.approx(t_hi, abs=0.06 * half)


def test_bootstrap_t_ci_degenerate_input():
    rng = np.random.default_rng(0)
    assert all(math.isnan(v) for v in bootstrap_t_ci([], rng))
    assert bootstrap_t_ci([2.0, math.nan], rng) == (2.0, 2.0, 2.0)
    assert bootstrap_t_ci([0.7] * 20, rng) == pytest.approx((0.7, 0.7, 0.7))
    # one value apart from 19 equal ones: a resample without it (probability
    # (19/20)^20 = 0.36) has se* = 0 and m* below m, so t* = -inf and the upper end is
    # unbounded; five apart: finite ends on either side of the mean 1.25
    _, lo, hi = bootstrap_t_ci([1.0] * 19 + [2.0], rng)
    assert lo < 1.05 and hi == math.inf
    _, lo, hi = bootstrap_t_ci([1.0] * 15 + [2.0] * 5, rng)
    assert 1.0 < lo < 1.25 < hi < 2.0


def test_interval_coverage_of_the_exact_interval_is_its_level():
    # The oracle for the coverage count itself: Student's t interval is exact for normal
    # values, so it covers the mean in 95 % of samples (binomial se 0.0069 over 1000).
    cov, below, above = interval_coverage(lambda r: r.normal(1.0, 1.0, 20), _student_t,
                                          1.0, 1000, np.random.default_rng(5))
    assert cov == pytest.approx(0.95, abs=0.021)
    assert below + cov + above == pytest.approx(1.0)
    assert below == pytest.approx(0.025, abs=0.015) and above == pytest.approx(0.025, abs=0.015)


def test_bootstrap_t_covers_a_skewed_mean_where_the_percentile_interval_does_not():
    # 20 draws of chi-square(2)/2: mean 1, skewness 2, the shape of an episode's NEES at
    # rest (a mean of a few chi-square draws). The percentile interval is too short on
    # the long tail's side (covers 0.89-0.91, 1 above it in 7-9 % of samples); the
    # bootstrap-t covers 0.95 (here 0.912 and 0.960 on the same 1000 samples).
    # Tolerance: 3 binomial se (0.007 at 0.95) around 0.95, which the percentile
    # interval fails; the paired difference is 7 of its se (about 0.007).
    draw = lambda r: r.chisquare(2, 20) / 2  # noqa: E731
    cov_t, _, above_t = interval_coverage(draw, bootstrap_t_ci, 1.0, 1000,
                                          np.random.default_rng(6))
    cov_p, _, above_p = interval_coverage(draw, bootstrap_ci, 1.0, 1000,
                                          np.random.default_rng(6))
    assert cov_t == pytest.approx(0.95, abs=0.021)
    assert cov_p < 0.929 and cov_t - cov_p > 0.025
    assert above_p > 0.05 and above_t < above_p
