"""The ``complementary`` built-in against closed forms: the alpha-beta filter's
steady-state error variance (Kalata) against the discrete Lyapunov equation and against a
Monte Carlo run of the filter itself, the first-order step response exp(-t/tau), the
least-squares start-up gains against a least-squares line fit, the full covariance
against a Monte Carlo of the filter's error, and the filter in the env on the thesis
suite."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.complementary import ComplementaryFilter, alpha_beta
from kambara_env.fusion.protocol import SensorDescription
from kambara_env.fusion.steady_gains import alpha_beta_variance
from kambara_env.vehicle.params import VehicleParams

Z, PSI = 4, 10
WIDE = np.array([[-1e9, 1e9]] * 6)


def _desc(name, typ, rate, h, R, angles=()):
    dim = len(R)

    def jac(x, u):
        eps = 1e-7
        return np.stack([(h(x + eps * e, u) - h(x - eps * e, u)) / (2 * eps)
                         for e in np.eye(12)], axis=1)

    return SensorDescription(name, typ, dim, tuple(f"o{i}" for i in range(dim)), rate, 0.0,
                             h, jac, np.diag(R), tuple(angles), np.zeros(dim), None,
                             WIDE[:dim])


@pytest.mark.parametrize("alpha", [0.05, 0.2, 0.6])
def test_alpha_beta_variance_solves_the_lyapunov_equation(alpha):
    T, r = 0.01, 4e-6
    beta = alpha**2 / (2 - alpha)
    K = np.array([[alpha], [beta / T]])
    A = (np.eye(2) - K @ np.array([[1.0, 0.0]])) @ np.array([[1.0, T], [0.0, 1.0]])
    P = solve_discrete_lyapunov(A, r * K @ K.T)  # e+ = A e+ - K v
    value, rate_T2 = alpha_beta_variance(alpha, beta, r)
    assert P[0, 0] == pytest.approx(value, rel=1e-9)
    assert P[1, 1] * T**2 == pytest.approx(rate_T2, rel=1e-9)
    # beta = 0: the first-order complementary filter, r alpha / (2 - alpha)
    assert alpha_beta_variance(alpha, 0.0, r)[0] == pytest.approx(r * alpha / (2 - alpha))


def test_depth_channel_variance_matches_the_closed_form():
    """White depth noise into the alpha-beta depth channel: the filter's P after
    convergence and the empirical error variance both equal Kalata's closed form."""
    rate, sigma, tau = 200.0, 0.002, 0.02
    depth = _desc("depth", "depth", rate, lambda x, u: np.array([x[Z]]), [sigma**2])
    f = ComplementaryFilter([depth], VehicleParams.thesis(),
                            {"depth_tau_s": tau, "q_linear": 1e-14, "q_angular": 1e-14,
                             "gate_probability": None})
    x0 = np.zeros(12)
    x0[Z] = 1.0
    f.reset(x0, np.eye(12) * 1e-2)
    rng = np.random.default_rng(0)
    errors = []
    for k in range(30000):
        f.predict(np.zeros(5), 1.0 / rate)
        f.update("depth", np.array([1.0 + sigma * rng.standard_normal()]), (k + 1) / rate)
        errors.append(f.x[Z] - 1.0)
    alpha, beta = alpha_beta(1.0 / rate, tau)
    value, _ = alpha_beta_variance(alpha, beta, sigma**2)
    assert f.P[Z, Z] == pytest.approx(value, rel=1e-3)
    assert np.var(errors[2000:]) == pytest.approx(value, rel=0.1)


def test_first_order_step_response_time_constant():
    """With a gyro (rates measured, zero here) the heading channel is a first-order
    complementary filter: a heading step decays as exp(-t / tau) (once past its
    least-squares start: 40 samples of heading 0 first, where 1 / k < alpha)."""
    tau, rate = 0.5, 20.0
    gyro = _desc("mp", "motionpak", 100.0,
                 lambda x, u: np.array([x[7], x[9], x[11], 0.0, 0.0, -9.81]), [1e-12] * 6)
    compass = _desc("compass", "tcm2", rate, lambda x, u: x[[6, 8, PSI]].copy(),
                    [1e-6] * 3, angles=(0, 1, 2))
    f = ComplementaryFilter([gyro, compass], VehicleParams.thesis(),
                            {"attitude_tau_s": tau, "gate_probability": None})
    x0 = np.zeros(12)
    x0[Z] = 1.0
    f.reset(x0, np.eye(12))
    step = 0.5
    n = int(round(tau * rate))  # compass samples in one time constant
    t = 0.0
    alpha = alpha_beta(1.0 / rate, tau)[0]
    for k in range(40 + n):
        for _ in range(5):  # gyro at 100 Hz between the 20 Hz compass samples
            f.predict(np.zeros(5), 0.01)
            t += 0.01
            f.update("mp", np.array([0.0, 0.0, 0.0, 0.0, 0.0, -9.81]), t)
        f.update("compass", np.array([0.0, 0.0, step if k >= 40 else 0.0]), t)
        if k == 39:
            assert 1.0 / 40 < alpha and abs(f.x[PSI]) < 1e-12  # past the start-up
    assert step - f.x[PSI] == pytest.approx(step * math.exp(-1.0), rel=1e-9)


def test_in_the_env_on_the_thesis_suite():
    from agents.registry import make_controller

    env = KambaraEnv(task="DepthHeading", estimator="complementary", sensors="thesis")
    ctrl = make_controller("pid", env, None)
    obs, info = env.reset(seed=2)
    ctrl.reset(2)
    err, nees = [], []
    for _ in range(300):
        obs, _, term, trunc, info = env.step(ctrl.act(obs, info))
        e = info["estimation_error"]
        err.append(e)
        nees.append(e @ np.linalg.solve(env.estimator.P, e) / 12)
        assert not term
    err = np.array(err)
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert rms[Z] < 0.01 and rms[PSI] < math.radians(1.0)  # depth and heading observed
    assert 0.05 < np.mean(nees) < 3.0  # P is an honest order of magnitude
    std = info["estimate_std"]
    assert np.all(np.abs(err[-1]) < 4 * std)


def test_bad_config_names_the_key():
    with pytest.raises(ValueError, match=r"'complementary'.*\['depth_tau'\] unknown"):
        KambaraEnv(estimator="complementary", estimator_config={"depth_tau": 1.0})
    with pytest.raises(ValueError, match=r"'tilt_tau_s' = -1.0; expected a positive number"):
        KambaraEnv(estimator="complementary", estimator_config={"tilt_tau_s": -1.0})


def test_covariance_matches_a_monte_carlo_of_its_own_error():
    """P- = F P F' + Q, P+ = (I - K H) P (I - K H)' + K R K' is the exact covariance of
    any fixed-gain estimator's (linearised) error: 200 runs of the filter on the believed
    model (thrusting: dive and surge), thesis sensors at 20 Hz, drifting biases drawn as
    random walks, no process noise (q -> 0); at t = 1 s the sample variance of every
    state's error (bias states included) lies in its chi-square 99.99 % interval around
    P's, and the NEES over all states in chi-square(N n)'s 99.9 % one."""
    from scipy.stats import chi2

    from kambara_env.fusion.protocol import describe_sensors
    from kambara_env.sensors import SensorSuite
    from kambara_env.vehicle.dynamics import rk4_kernel

    params = VehicleParams.thesis()
    suite = SensorSuite({"include": "thesis", "sensors": {
        "depth": {"rate_hz": 20}, "accelerometer": {"rate_hz": 20}}}, params=params)
    desc = describe_sensors(suite)
    chol = {d.name: np.linalg.cholesky(d.R) for d in desc}
    n_runs, dt, steps = 200, 0.05, 20
    thrust = np.array([8.0, 4.0, -6.0, -4.0, -4.0])
    truth0 = np.zeros(12)
    truth0[Z] = 1.0
    std0 = np.full(12, 0.01)
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(n_runs):
        f = ComplementaryFilter(desc, params, {"q_linear": 1e-12, "q_angular": 1e-12,
                                               "gate_probability": None})
        x, work = truth0.copy(), np.empty((5, 12))
        f.reset(x + std0 * rng.standard_normal(12), np.diag(std0**2))
        bias = {d.name: np.zeros(d.dim) for d in desc}
        for k in range(steps):
            f.predict(thrust, dt)
            rk4_kernel(x, thrust, params.kernel_constants(), dt, work)
            for d in desc:
                bias[d.name] += d.bias_walk * math.sqrt(dt) * rng.standard_normal(d.dim)
                z = d.h(x, thrust) + bias[d.name] + chol[d.name] @ rng.standard_normal(d.dim)
                f.update(d.name, z, (k + 1) * dt)
        drift = np.concatenate([bias[d.name][d.bias_walk > 0] for d in desc])
        errors.append(f.x - np.concatenate([x, drift]))
    E = np.array(errors)
    n = E.shape[1]
    assert n == 12 + 4  # depth and the accelerometer's three outputs drift
    lo, hi = chi2.ppf(5e-5, n_runs) / n_runs, chi2.isf(5e-5, n_runs) / n_runs
    ratio = np.mean(E**2, axis=0) / np.diag(f.P)  # the runs differ in P only through
    # the Jacobians at their estimates: the last run's P stands for all
    assert np.all((lo < ratio) & (ratio < hi)), ratio
    nees = np.mean([e @ np.linalg.solve(f.P, e) for e in E])
    assert chi2.ppf(5e-4, n_runs * n) / n_runs < nees < chi2.isf(5e-4, n_runs * n) / n_runs


def test_startup_gains_are_the_least_squares_line_fit():
    """With the alpha-beta recursion on a constant-velocity model, the start-up gains
    reproduce, sample by sample, the least-squares line through all samples so far
    (numpy's polyfit, an independent computation), whatever the prior."""
    from kambara_env.fusion.complementary import startup_gains

    T = 0.1
    rng = np.random.default_rng(3)
    z = 0.3 + 0.8 * T * np.arange(12) + 0.01 * rng.standard_normal(12)
    value, rate = 5.0, -2.0  # a wrong prior: the first two samples erase it
    for k in range(1, 13):
        if k > 1:
            value += rate * T  # predict to sample k
        a, b = startup_gains(k, True)
        y = z[k - 1] - value
        value, rate = value + a * y, rate + b / T * y
        if k >= 2:
            slope, icpt = np.polyfit(T * np.arange(k), z[:k], 1)
            assert value == pytest.approx(icpt + slope * T * (k - 1), abs=1e-9)
            assert rate == pytest.approx(slope, abs=1e-7)
    assert startup_gains(4, False) == (0.25, 0.0)  # first order: the running mean
