"""The interval model of quantised channels (:mod:`estimators.quantised`) against
independent computations: the truncated normal's moments against numerical integration
and a Monte Carlo, the scalar update against brute-force Bayes on a grid, the NIS
definition's mean by Monte Carlo, and a level vehicle's compass in the env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from estimators import ExtendedKalmanFilter, KalmanFilter, UnscentedKalmanFilter
from estimators.quantised import interval_innovation, interval_nis_per_output, truncated_moments


def _quad_moments(a, b):
    """Mean and variance of N(0, 1) truncated to [a, b] by quadrature."""
    mass = integrate.quad(stats.norm.pdf, a, b)[0]
    m = integrate.quad(lambda u: u * stats.norm.pdf(u), a, b)[0] / mass
    second = integrate.quad(lambda u: u * u * stats.norm.pdf(u), a, b)[0] / mass
    return m, second - m * m


@pytest.mark.parametrize("a, b", [(-0.3, 0.4), (-2.0, -1.0), (1.5, 2.5), (4.0, 4.5),
                                  (-7.5, -6.0), (-0.01, 0.02), (-math.inf, 0.5),
                                  (0.5, math.inf)])
def test_truncated_moments_match_quadrature(a, b):
    m, v, ok = truncated_moments(a, b)
    assert ok
    qa, qb = max(a, -40.0), min(b, 40.0)  # quad on a finite span (the rest is < 1e-300)
    qm, qv = _quad_moments(qa, qb)
    assert m == pytest.approx(qm, abs=1e-9)
    assert v == pytest.approx(qv, rel=1e-6, abs=1e-10)


def test_truncated_moments_fall_back_where_the_interval_says_nothing_new():
    assert not truncated_moments(9.0, 10.0)[2]  # beyond TAIL sigma: an outlier
    assert not truncated_moments(0.2, 0.2 + 1e-4)[2]  # narrower than NARROW sigma
    assert not truncated_moments(-60.0, 60.0)[2]  # v = 1: the reading says nothing


def test_truncated_moments_match_a_monte_carlo_of_quantised_readings():
    """Group draws u ~ N(mu, s) by their reading z = D round(u / D): the sample mean and
    variance of u in each group are the truncated moments around z - mu."""
    rng = np.random.default_rng(3)
    mu, sd, delta = 0.37, 0.5, 0.8
    u = rng.normal(mu, sd, 400_000)
    z = delta * np.round(u / delta)
    for zk in np.unique(z)[1:-1]:
        sel = u[z == zk]
        if len(sel) < 20_000:
            continue
        m, v, ok = truncated_moments((zk - delta / 2 - mu) / sd, (zk + delta / 2 - mu) / sd)
        assert ok
        se = sel.std() / math.sqrt(len(sel))
        assert abs(mu + sd * m - sel.mean()) < 4 * se
        assert sd * sd * v == pytest.approx(sel.var(), rel=0.03)


def _grid_posterior(x0, P, sigma, delta, z):
    """Brute-force Bayes on a grid: prior N(x0, P), likelihood P(z | x) =
    Phi((z + D/2 - x) / sigma) - Phi((z - D/2 - x) / sigma)."""
    x = np.linspace(x0 - 12 * math.sqrt(P), x0 + 12 * math.sqrt(P), 200_001)
    lik = (stats.norm.cdf((z + delta / 2 - x) / sigma)
           - stats.norm.cdf((z - delta / 2 - x) / sigma))
    w = stats.norm.pdf(x, x0, math.sqrt(P)) * lik
    w /= w.sum()
    mean = w @ x
    return mean, w @ (x - mean) ** 2


@pytest.mark.parametrize("x0, P, sigma, z", [(0.03, 0.02**2, 0.05, 0.0),
                                             (0.11, 0.1**2, 0.05, 0.2),
                                             (-0.05, 0.05**2, 0.2, 0.0),
                                             (0.09, 0.03**2, 0.01, 0.2)])
def test_scalar_update_equals_bayes_on_a_grid(x0, P, sigma, z):
    """For u = x + n, the moment-matched update is the exact posterior's mean and variance
    (Curry 1970): the KalmanFilter's, EKF's and UKF's with ``quantum``."""
    delta = 0.2
    mean, var = _grid_posterior(x0, P, sigma, delta, z)
    R = np.array([[sigma**2 + delta**2 / 12]])
    quantum = (np.array([delta]), np.array([sigma**2]))
    kf = KalmanFilter(np.eye(1), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)), R,
                      np.array([x0]), np.array([[P]]), gate_probability=None)
    ekf = ExtendedKalmanFilter(lambda x, u: x, lambda x, u: x, np.zeros((1, 1)), R,
                               np.array([x0]), np.array([[P]]),
                               F_jac=lambda x, u: np.eye(1),
                               H_jac=lambda x, u: np.eye(1), gate_probability=None)
    ukf = UnscentedKalmanFilter(lambda x, u: x, lambda x, u: x, np.zeros((1, 1)), R,
                                np.array([x0]), np.array([[P]]), gate_probability=None)
    for f in (kf, ekf, ukf):
        assert f.update(np.array([z]), quantum=quantum)
        assert f.x[0] == pytest.approx(mean, abs=1e-7 * math.sqrt(P))
        assert f.P[0, 0] == pytest.approx(var, rel=1e-5)
    # the white model is the posterior only where the noise dithers the grid (sigma >=
    # D / 2, Widrow and Kollar 2008): off by > 1 % of sigma or of P below that, and by
    # < 1e-3 above it
    white = KalmanFilter(np.eye(1), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)), R,
                         np.array([x0]), np.array([[P]]), gate_probability=None)
    white.update(np.array([z]))
    off = abs(white.x[0] - mean) / math.sqrt(var) + abs(white.P[0, 0] - var) / var
    assert off > 1e-2 if sigma < delta / 2 else off < 1e-3


def test_rotated_rows_read_the_body_axes():
    """A filter that measures T u (a body vector turned into the ground frame, as the
    kf's accelerometer rows) with the quantised body axes u = x + n, P diagonal: the
    update equals three independent scalar moment matches in the body frame, computed
    here from scipy's truncated normal (x_i + P_i m_i / s_i, P_i - P_i^2 (s_i - v_i) / s_i^2)."""
    from kambara_env.vehicle.dynamics import rotation_matrix

    T = rotation_matrix(0.1, -0.2, 2.0)
    P = np.diag([0.02, 0.05, 0.01]) ** 2
    sigma, delta = np.array([0.01, 0.02, 0.005]), 0.05
    x0 = np.array([0.011, -0.03, 0.004])
    z_body = np.array([0.0, -0.05, 0.0])
    R_body = np.diag(sigma**2 + delta**2 / 12)
    kf = KalmanFilter(np.eye(3), np.zeros((3, 1)), T, np.zeros((3, 3)), T @ R_body @ T.T,
                      x0, P, gate_probability=None)
    assert kf.update(T @ z_body, quantum=(np.full(3, delta), sigma**2, (0, T)))
    s = np.diag(P) + sigma**2
    lo, hi = (z_body - delta / 2 - x0) / np.sqrt(s), (z_body + delta / 2 - x0) / np.sqrt(s)
    m, v = (np.array(t) * f for t, f in zip(stats.truncnorm.stats(lo, hi, moments="mv"),
                                            (np.sqrt(s), s), strict=True))
    np.testing.assert_allclose(kf.x, x0 + np.diag(P) * m / s, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kf.P, np.diag(np.diag(P) - np.diag(P) ** 2 * (s - v) / s**2),
                               rtol=1e-9, atol=1e-14)


def _nis_draws(mu_offset, hph, sigma, delta, n, rng):
    """NIS of n readings of u ~ N(mu, hph + sigma^2) with mu = mu_offset on the grid
    (fixed, as for a level vehicle): interval and white."""
    s = hph + sigma**2
    u = mu_offset + rng.normal(0.0, math.sqrt(s), n)
    z = delta * np.round(u / delta)
    r = sigma**2 + delta**2 / 12
    out = np.empty(n)
    dl, nv = np.array([delta]), np.array([sigma**2])
    R = np.array([[r]])
    for k in range(n):
        y = np.array([z[k] - mu_offset])
        S = np.array([[hph + r]])
        corr = interval_innovation(y, S, R, dl, nv, 1)
        out[k] = y[0] ** 2 / S[0, 0] + corr
    return out, (z - mu_offset) ** 2 / (hph + r)


@pytest.mark.parametrize("offset", [0.0, 0.03, 0.1])
@pytest.mark.parametrize("hph", [0.0, 0.02**2])
def test_interval_nis_has_mean_one_under_the_model(offset, hph):
    """NIS = (m^2 + v) / s: mean 1 at every position of the prediction on the grid
    (sigma = D / 4, the TCM2's 0.05 deg on 0.2 deg), where the white NIS is biased."""
    rng = np.random.default_rng(11)
    nis, white = _nis_draws(offset, hph, 0.05, 0.2, 20_000, rng)
    # (on a grid boundary every likely reading gives the same NIS: se 0, and the readings
    # 6 sigma out that restore the exact mean 1 are not drawn, hence the floor)
    se = nis.std() / math.sqrt(len(nis))
    assert abs(nis.mean() - 1.0) < max(4 * se, 5e-3), (nis.mean(), se)
    assert nis.var() <= 2.0  # no wider than chi-square(1): the windows keep their alarms
    if offset == 0.0 and hph == 0.0:  # a level vehicle on a grid point: white reads 0.25
        assert white.mean() < 0.5


def test_bad_quantum_names_the_field():
    kf = KalmanFilter(np.eye(1), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)), np.eye(1),
                      np.zeros(1), np.eye(1))
    with pytest.raises(ValueError, match="quantum delta"):
        kf.update(np.zeros(1), quantum=(np.zeros(2), np.zeros(1)))


def _env(kind, quantisation, compiled, task="StationKeeping"):
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from kambara_env.fusion.settings import DERIVED

    env = gym.make(f"Kambara-{task}-v0", sensors="thesis", estimator=kind,
                   estimator_config={**DERIVED, "quantisation": quantisation}).unwrapped
    env.estimator.use_compiled = compiled
    return env


def _compass_nis_per_dof(quantisation, seed, steps):
    """NIS/dof of the compass samples the ``kf`` fused over ``steps`` steps at rest."""
    env = _env("kf", quantisation, False)
    est = env.estimator
    compass = [s.TYPE for s in est.suite.sensors].index("tcm2")
    total = [0.0, 0]
    fuse = est.update_index

    def recorded(index, z, thrust):
        ok = fuse(index, z, thrust)
        if index == compass and ok:
            total[0] += est.filter.nis
            total[1] += 3
        return ok

    est.update_index = recorded
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.zeros(5, np.float32))
    return total[0] / total[1], total[1]


def test_level_vehicle_compass_nis_is_chi_square_with_the_interval_model():
    """StationKeeping at rest (thesis suite, DERIVED, seed 0, 10 s): the TCM2's roll and
    pitch sit on one 0.2 deg grid point. The white model's compass NIS/dof falls below
    the chi-square 99 % interval (about 0.5, README *Consistency*); the interval model's
    lies inside it."""
    lo_hi = None
    for quantisation, inside in (("white", False), ("interval", True)):
        nis, dof = _compass_nis_per_dof(quantisation, 0, 200)
        lo_hi = stats.chi2.ppf([0.005, 0.995], dof) / dof
        assert (lo_hi[0] < nis < lo_hi[1]) == inside, (quantisation, nis, lo_hi)


@pytest.mark.parametrize("kind", ["kf", "ekf", "ukf"])
def test_compiled_interval_update_equals_the_python_path(kind):
    """The interval model in the compiled kernels (kf, EKF, UKF) and in the Python
    reference: the same estimate and covariance to 1e-10, the same NIS."""
    fast, ref = _env(kind, "interval", True), _env(kind, "interval", False)
    fast.reset(seed=5)
    ref.reset(seed=5)
    rng = np.random.default_rng(2)
    for k in range(30):
        action = rng.uniform(-0.3, 0.3, 5).astype(np.float32)
        info_a, info_b = fast.step(action)[4], ref.step(action)[4]
        fa, fb = fast.estimator.filter, ref.estimator.filter
        assert info_a["counters"] == info_b["counters"], k
        assert info_a["nis"] == pytest.approx(info_b["nis"], rel=1e-9), k
        sd = np.sqrt(np.diag(fb.P))
        assert np.max(np.abs(fa.x - fb.x) / (np.abs(fb.x) + sd)) < 1e-10, k
        assert np.max(np.abs(fa.P - fb.P) / (np.abs(fb.P) + np.outer(sd, sd))) < 1e-10, k
    assert fast.estimator._fusion[1] is not None or fast._compiled_why is None


def test_bad_quantisation_setting_names_the_field():
    from kambara_env.fusion.settings import EstimatorSettings

    with pytest.raises(ValueError, match="'quantisation' = 'dither'"):
        EstimatorSettings(quantisation="dither")


def _still_suite_interval_nis(shift_steps: float, steps: int = 3000):
    """Per quantised output of the thesis suite (drift off) on a still vehicle, 1 m deep,
    pitched 1.234 deg, roll and heading on a grid point of the TCM2's 0.2 deg: each
    reading's interval NIS (m^2 + v) / s with the true prior (mu = the noise-free reading,
    s = the noise variance; :func:`interval_nis_per_output`), by (sensor, output).
    ``shift_steps`` moves mu by that many quantisation steps (a wrong grid)."""
    from kambara_env._config import load_yaml_mapping
    from kambara_env.sensors.suite import SensorSuite, resolve_config

    cfg = load_yaml_mapping(resolve_config("thesis"))
    for s in cfg["sensors"].values():
        s["bias_walk_deg" if s["type"] == "tcm2" else "bias_walk"] = 0.0
    suite = SensorSuite(cfg)
    x = np.zeros(12)
    x[4], x[8] = 1.0, math.radians(1.234)
    nodes, derivs, u = np.tile(x, (2, 1)), np.zeros((2, 12)), np.zeros(5)
    rng = np.random.default_rng(7)
    suite.reset(0.0)
    out: dict[tuple[str, int], list[float]] = {}
    for k in range(steps):
        for smp in suite.step(0.1 * k, 0.1, nodes, derivs, u, rng):
            d = suite[smp.sensor]
            mu = d.true_reading(x, np.zeros(12), u)[0] + d.filter_bias[:d.dim]
            y = smp.value - mu - shift_steps * d.resolution
            nis = interval_nis_per_output(y, d.R, d.R, d.resolution, d.noise_var)
            for p in np.flatnonzero(d.resolution > 0):
                out.setdefault((smp.sensor, int(p)), []).append(nis[p])
    return {key: np.asarray(v) for key, v in out.items()}


def test_suite_readings_have_interval_nis_mean_one_with_the_true_prior():
    """The tower property on the suite's own readings: with the true prior each quantised
    output's interval NIS has mean 1 (module docstring of :mod:`estimators.quantised`),
    wherever the truth sits on the grid (the compass's roll and heading on a grid
    point, its pitch and the A/D outputs off it). Checks that the quantiser that makes the
    data (the depth sensor's and accelerometer's A/D with its offset grid, the TCM2's
    0.2 deg) and the interval the filters read agree, and that R's noise part is the
    plant's. Each mean within 4.5 standard errors of 1 (its samples' own spread); the same
    readings against a grid shifted by half a step (floor for round) miss it by more than
    that, every one (5.5-16 standard errors with these seeded draws)."""
    right = _still_suite_interval_nis(0.0)
    assert {s for s, _ in right} == {"depth", "accelerometer", "compass"}
    for key, v in right.items():
        se = v.std(ddof=1) / math.sqrt(len(v))
        assert abs(v.mean() - 1.0) < 4.5 * se, (key, v.mean(), se, len(v))
    wrong = _still_suite_interval_nis(0.5, steps=600)
    held = [key for key, v in wrong.items()
            if abs(v.mean() - 1.0) <= 4.5 * v.std(ddof=1) / math.sqrt(len(v))]
    assert len(wrong) == len(right) and not held, held


def test_interval_nis_per_output_against_scipy_truncnorm():
    """Output 0 white (delta 0): y^2 / S_00. Output 1 quantised: (m^2 + v) / s with m, v
    the moments of N(0, s) truncated to [y - delta/2, y + delta/2] (scipy), s = S_11 -
    R_11 + noise_var; S's cross term ignored (the diagonal only)."""
    y = np.array([0.3, 0.05])
    R = np.diag([0.04, 0.01**2 + 0.1**2 / 12])
    S = R + np.array([[0.02, 0.001], [0.001, 0.0004]])
    delta, noise_var = np.array([0.0, 0.1]), np.array([0.04, 0.01**2])
    nis = interval_nis_per_output(y, S, R, delta, noise_var)
    s = S[1, 1] - R[1, 1] + noise_var[1]
    sd = math.sqrt(s)
    lo, hi = (y[1] - 0.05) / sd, (y[1] + 0.05) / sd
    m, v = stats.truncnorm.stats(lo, hi, loc=0.0, scale=sd, moments="mv")
    assert nis[0] == pytest.approx(y[0] ** 2 / S[0, 0], rel=1e-12)
    assert nis[1] == pytest.approx((m**2 + v) / s, rel=1e-9)
