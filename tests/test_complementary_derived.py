"""``COMPLEMENTARY_DERIVED``, the complementary's consistent tuning (issue 11 section 3),
against independent computations: one interval update of a quantised reading against a
Monte Carlo of the fixed-gain estimator's error from a Gaussian prior; a still vehicle on
a quantised depth grid, where the white model of the step is overconfident and the
interval model is not; the USBL's latency against the plant integrated over it; and NEES
in the env against the old tuning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.complementary import ComplementaryFilter
from kambara_env.fusion.protocol import SensorDescription, describe_sensors
from kambara_env.fusion.settings import COMPLEMENTARY_DERIVED
from kambara_env.sensors import SensorSuite
from kambara_env.vehicle.dynamics import rk4_kernel
from kambara_env.vehicle.params import VehicleParams

X, DX, Z, DZ = 0, 1, 4, 5
DELTA, SIGMA, RATE = 0.01, 0.0025, 50.0  # the TCM2's ratio: noise a quarter of the step
PARAMS = VehicleParams.thesis()
STILL = {"q_linear": 1e-50, "q_angular": 1e-50, "gate_probability": None,
         "depth_tau_s": 0.2}


def _quantised_depth():
    def h(x, u):
        return np.array([x[Z]])

    def jac(x, u):
        J = np.zeros((1, 12))
        J[0, Z] = 1.0
        return J

    return SensorDescription(
        "depth", "depth", 1, ("z",), RATE, 0.0, h, jac,
        np.array([[SIGMA**2 + DELTA**2 / 12]]), (), np.zeros(1), None,
        np.array([[-1e9, 1e9]]), resolution=np.array([DELTA]),
        noise_var=np.array([SIGMA**2]))


def _reading(depth, rng):
    return np.array([DELTA * np.round((depth + SIGMA * rng.standard_normal()) / DELTA)])


def test_one_interval_update_matches_a_monte_carlo_of_its_error():
    """From the prior N(x_hat, P) (depth sd a third of the step), a fixed-gain update on
    the interval's conditional mean innovation: the empirical covariance of (z, dz)'s
    error over 5000 draws equals the mean of the filter's P+
    (P - K_o (s - v) K_o' + (K - K_o)(s - v)(K - K_o)'), each entry within its chi-square
    (variances) or normal (covariance) 99.99 % band; the gain is the fixed one (past the
    start-up), not the Kalman gain, so this is not Curry's update itself."""
    d, rng, n = _quantised_depth(), np.random.default_rng(3), 5000
    f = ComplementaryFilter([d], PARAMS, {**STILL, "quantisation": "interval",
                                          "depth_tau_s": 0.05})  # alpha 0.33
    x_hat = np.zeros(12)
    x_hat[Z] = 1.0 + 0.3 * DELTA
    P = np.eye(12) * 1e-6
    P[Z, Z], P[DZ, DZ], P[Z, DZ] = (DELTA / 3) ** 2, 1e-5, 0.3 * DELTA / 3 * 10**-2.5
    P[DZ, Z] = P[Z, DZ]
    chol = np.linalg.cholesky(P[np.ix_([Z, DZ], [Z, DZ])])
    errors, posts = [], []
    for _ in range(n):
        truth = x_hat.copy()
        truth[[Z, DZ]] += chol @ rng.standard_normal(2)
        f.reset(x_hat, P)
        f._count["depth"] = 10**6  # past the least-squares start-up: the fixed gain
        f.predict(np.zeros(5), 0.0)
        f.update("depth", _reading(truth[Z], rng), 0.0)
        errors.append(f.x[[Z, DZ]] - truth[[Z, DZ]])
        posts.append(f.P[np.ix_([Z, DZ], [Z, DZ])])
    E, Pm = np.array(errors), np.mean(posts, axis=0)
    assert Pm[0, 0] < 0.8 * P[Z, Z]  # the update did reduce the depth's variance
    lo, hi = chi2.ppf(5e-5, n) / n, chi2.isf(5e-5, n) / n
    for i in range(2):
        assert lo < np.mean(E[:, i] ** 2) / Pm[i, i] < hi
    cov = np.mean(E[:, 0] * E[:, 1])
    sd = np.sqrt((Pm[0, 0] * Pm[1, 1] + Pm[0, 1] ** 2) / n)
    assert abs(cov - Pm[0, 1]) < 3.9 * sd


@pytest.mark.parametrize(("mode", "band"), [("interval", (0.8, 1.25)), ("white", (1.3, 9.0))])
def test_still_vehicle_on_a_quantised_grid(mode, band):
    """A still vehicle at a depth drawn uniformly within one grid step, read 100 times
    (2 s, ten time constants) on a grid of step Delta with noise Delta / 4: over 200 runs
    the error's mean square over the filter's mean P. The reading's error is a fixed
    function of the depth there, which a fixed gain does not average away: the white
    Delta^2 / 12 model is overconfident (1.9), the interval model consistent (1.1;
    1.09 over 600 runs of 200 samples)."""
    d, rng = _quantised_depth(), np.random.default_rng(0)
    errors, Ps = [], []
    for _ in range(200):
        f = ComplementaryFilter([d], PARAMS, {**STILL, "quantisation": mode})
        truth = 1.0 + DELTA * rng.uniform()
        x0 = np.zeros(12)
        x0[Z] = truth + 0.003 * rng.standard_normal()
        P0 = np.eye(12) * 1e-4
        P0[Z, Z] = 0.003**2
        f.reset(x0, P0)
        for k in range(100):
            f.predict(np.zeros(5), 1.0 / RATE)
            f.update("depth", _reading(truth, rng), (k + 1) / RATE)
        errors.append(f.x[Z] - truth)
        Ps.append(f.P[Z, Z])
    ratio = np.mean(np.square(errors)) / np.mean(Ps)
    assert band[0] < ratio < band[1], ratio


def test_usbl_latency_reads_the_state_it_was_measured_at():
    """A fix measured L = 0.5 s before delivery, of a vehicle coasting at (0.6, -0.3) m/s
    while it turns (the plant integrated over L with 100 RK4 steps), fused by a filter
    that knows the present state exactly: with ``latency: backward`` the innovation is
    under 2 % of the 0.31 m the vehicle moved (the linear model's e^{-A L} against the
    nonlinear drag); with ``ignore`` it is the whole displacement."""
    suite = SensorSuite("positioning", params=PARAMS)
    usbl = [d for d in describe_sensors(suite) if d.name == "usbl"]
    latency = usbl[0].latency_s
    assert latency == 0.5
    x = np.zeros(12)
    x[Z], x[DX], x[3], x[10], x[11] = 1.0, 0.6, -0.3, 0.4, 0.05
    past, work = x.copy(), np.empty((5, 12))
    for _ in range(100):
        rk4_kernel(x, np.zeros(5), PARAMS.kernel_constants(), latency / 100, work)
    z, moved = usbl[0].h(past, np.zeros(5)), x[[0, 2]] - past[[0, 2]]
    y = {}
    for mode in ("ignore", "backward"):
        f = ComplementaryFilter(usbl, PARAMS, {"latency": mode, "gate_probability": None})
        f.reset(x, np.eye(12) * 1e-4)
        f.predict(np.zeros(5), 0.0)
        y[mode] = f.update("usbl", z, 0.0).innovation[:2]
    assert np.linalg.norm(moved) > 0.3
    np.testing.assert_allclose(y["ignore"], -moved, atol=1e-9)
    assert np.linalg.norm(y["backward"]) < 0.02 * np.linalg.norm(moved)


@pytest.mark.parametrize(("task", "suite", "controller", "old"), [
    ("DepthHeading", "thesis", "zero", (0.0, 0.5)),
    ("Waypoint", "positioning", "pid", (1.3, 10.0))])
def test_nees_in_the_env_against_the_old_tuning(task, suite, controller, old):
    """NEES/dof over the observable states, 3 seeds x 300 steps: in [0.7, 1.4] with
    COMPLEMENTARY_DERIVED; the defaults' pessimism at rest (white q, white quantisation)
    and overconfidence in x, y under PID (the USBL's 0.5 s-old fix read as the present
    one) lie outside it."""
    from agents.registry import make_controller

    obs_idx = [i for i in range(12) if suite != "thesis" or i not in (0, 2)]
    means = {}
    for name, cfg in (("derived", COMPLEMENTARY_DERIVED), ("default", None)):
        nees = []
        for seed in range(3):
            env = KambaraEnv(task=task, estimator="complementary", sensors=suite,
                             observation="filtered", estimator_config=cfg)
            ctrl = make_controller(controller, env, None)
            obs, info = env.reset(seed=seed)
            ctrl.reset(seed)
            for _ in range(300):
                obs, _, _, _, info = env.step(ctrl.act(obs, info))
                e = info["estimation_error"][obs_idx]
                P = env.estimator.P[np.ix_(obs_idx, obs_idx)]
                nees.append(e @ np.linalg.solve(P, e) / len(obs_idx))
            env.close()
        means[name] = float(np.mean(nees))
    assert 0.7 < means["derived"] < 1.4, means
    assert old[0] < means["default"] < old[1], means


def test_bad_settings_name_the_field():
    for key, value, expected in (("latency", "later", r"one of \['ignore', 'backward'\]"),
                                 ("quantisation", "exact", r"one of \['white', 'interval'\]"),
                                 ("model_error_time_s", (0.1, 0.2), "six"),
                                 ("plant_step_s", -1.0, "a number >= 0")):
        with pytest.raises(ValueError, match=rf"'complementary'.*'{key}' = .*{expected}"):
            ComplementaryFilter([], PARAMS, {key: value})
    with pytest.raises(ValueError, match=r"plant_step_s' = 0.01; expected this env's RK4 "):
        KambaraEnv(estimator="complementary", estimator_config={"plant_step_s": 0.01})
