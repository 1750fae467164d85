"""The process noise from the models' errors (kambara_env.fusion.model_error), against
independent computations: the plant's RK4 step against a fine RK4 reference, the ekf's
own steps against the plant's, the linear model's error against the closed form of the
restoring moments, and zero at rest."""

from __future__ import annotations

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.estimation import EstimatorSettings, StateEstimator
from kambara_env.fusion.model_error import (
    add_model_error,
    coherence_factors,
    model_error_vector,
)
from kambara_env.fusion.settings import DERIVED
from kambara_env.sensors import SensorSuite
from kambara_env.vehicle.dynamics import rk4_step
from kambara_env.vehicle.linear import linear_model
from kambara_env.vehicle.params import VehicleParams

HP = 0.025
PARAMS = VehicleParams()
A, B, _, _ = linear_model(PARAMS)
ROWS = [7, 9, 11]


def _w(x, u, h, own_rk4=False, linear=False, fac=None):
    work = np.zeros((4, 12))
    steps = model_error_vector(x, u, PARAMS.kernel_constants(), A[ROWS], B[ROWS], HP, h,
                               own_rk4, linear, np.ones(12) if fac is None else fac, work,
                               np.zeros((12, 12)), np.zeros((12, 5)), np.zeros((4, 3, 3)))
    return steps, work[3].copy()


def _manoeuvring_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = np.zeros(12)
        x[[1, 3, 5]] = rng.uniform(-0.5, 0.5, 3)
        x[[6, 8]] = rng.uniform(-0.1, 0.1, 2)
        x[10] = rng.uniform(-3.0, 3.0)
        x[[7, 9, 11]] = rng.uniform(-0.3, 0.3, 3)
        yield x, rng.uniform(-30.0, 30.0, 5)


def test_the_truncation_term_is_the_plants_rk4_error_against_a_fine_reference():
    # One RK4 step of the plant's 25 ms minus the step integrated with 200 substeps (its
    # own error 200^-4 smaller): the leading term h^5/120 J^4 f must carry it, within
    # 15 % in norm (the left-out elementary differentials of f'') on seeded manoeuvres.
    for x, u in _manoeuvring_states(8):
        err = rk4_step(x, u, PARAMS, HP) - rk4_step(x, u, PARAMS, HP, substeps=200)
        steps, w = _w(x, u, HP)
        assert steps == 1.0
        assert np.linalg.norm(w - err) < 0.15 * np.linalg.norm(err), (w, err)


def test_an_rk4_filter_keeps_only_the_difference_from_its_own_steps():
    # The ekf predicting over h = h_p / 2 makes two RK4 steps where the plant makes one:
    # plant minus filter is RK4(h_p) - 2 x RK4(h_p / 2), and the two predicts' errors,
    # steps x w each, must add up to it (15 %).
    for x, u in _manoeuvring_states(6, seed=1):
        diff = rk4_step(x, u, PARAMS, HP) - rk4_step(x, u, PARAMS, HP, substeps=2)
        steps, w = _w(x, u, HP / 2, own_rk4=True)
        assert steps == 0.5
        half = rk4_step(x, u, PARAMS, HP / 2)
        steps2, w2 = _w(half, u, HP / 2, own_rk4=True)
        total = steps * w + steps2 * w2
        assert np.linalg.norm(total - diff) < 0.15 * np.linalg.norm(diff), (total, diff)


def test_the_kf_term_is_the_small_angle_restoring_moments_error():
    # Closed form: the plant's roll and pitch moments are M g l6 sin(phi) cos(theta) and
    # M g l6 cos(phi) sin(theta), the linear model's M g l6 phi and M g l6 theta; the
    # rate error over a plant step is h_p times their difference over the inertia, the
    # angle's h_p^2 / 2 times it, the heading's zero.
    k = PARAMS.mass * PARAMS.g * PARAMS.l6
    ixx, iyy, _ = PARAMS.inertia
    for x, u in _manoeuvring_states(5, seed=2):
        _, w_off = _w(x, u, HP)
        _, w_on = _w(x, u, HP, linear=True)
        phi, theta = x[6], x[8]
        d_roll = -k * (np.sin(phi) * np.cos(theta) - phi) / ixx
        d_pitch = -k * (np.cos(phi) * np.sin(theta) - theta) / iyy
        expected = np.zeros(12)
        expected[[6, 7, 8, 9]] = [HP**2 / 2 * d_roll, HP * d_roll,
                                  HP**2 / 2 * d_pitch, HP * d_pitch]
        np.testing.assert_allclose(w_on - w_off, expected, rtol=1e-9, atol=1e-18)


def test_the_noise_is_zero_at_rest_and_added_as_steps_w_w():
    steps, w = _w(np.zeros(12), np.zeros(5), 0.005, linear=True)
    assert steps == pytest.approx(0.2)
    np.testing.assert_array_equal(w, np.zeros(12))
    x, u = next(_manoeuvring_states(1, seed=3))
    steps, w = _w(x, u, 0.01)
    P = np.zeros((14, 14))
    add_model_error(P, w, steps)
    np.testing.assert_allclose(P[:12, :12], steps * np.outer(w, w), rtol=1e-15)
    assert np.array_equal(P, P.T) and not P[12:].any()


@pytest.mark.parametrize("kind", ["kf", "ekf"])
def test_a_predict_adds_it_to_the_covariance_and_nothing_at_rest(kind):
    # One Python predict from the same prior, with the setting and without: the difference
    # is the noise of the module's formula (h / h_p) w w' at the prior estimate, each
    # entry times its coherence factor; at the equilibrium with no thrust the two
    # covariances are equal.
    suite = SensorSuite("thesis", params=PARAMS)
    x0, thrust = next(_manoeuvring_states(1, seed=4))
    h = 0.005

    def after(x, u, hp):
        est = StateEstimator(kind, suite, PARAMS,
                             EstimatorSettings(**{**DERIVED, "plant_step_s": hp}))
        est.reset(x)
        est.predict(np.asarray(u, dtype=float), h)
        return est.filter.P.copy()

    steps, w = _w(x0, thrust, h, own_rk4=kind != "kf", linear=kind == "kf",
                  fac=coherence_factors(A, HP, DERIVED["model_error_time_s"]))
    extra = np.zeros_like(after(x0, thrust, 0.0))
    extra[:12, :12] = steps * np.outer(w, w)
    np.testing.assert_allclose(after(x0, thrust, HP) - after(x0, thrust, 0.0), extra,
                               rtol=1e-6, atol=1e-17)
    rest = np.zeros(12)
    np.testing.assert_array_equal(after(rest, np.zeros(5), HP), after(rest, np.zeros(5), 0.0))


def test_the_compiled_and_python_paths_add_the_same_noise():
    # A PID run of depth and heading with jittered thrust (the model error large): the
    # env's compiled step and the Python reference end with the same estimate.
    def run(kind, compiled):
        env = KambaraEnv(task="DepthHeading", sensors="thesis", estimator=kind,
                         estimator_config=DERIVED)
        env.reset(seed=5)
        env.estimator.use_compiled = compiled
        rng = np.random.default_rng(0)
        for _ in range(30):
            env.step(rng.uniform(-1.0, 1.0, 5))
        return env.estimator.filter.x.copy(), env.estimator.filter.P.copy()

    for kind in ("kf", "ekf"):
        xc, Pc = run(kind, True)
        xp, Pp = run(kind, False)
        np.testing.assert_allclose(xc, xp, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Pc, Pp, rtol=1e-8, atol=1e-20)


def test_coherence_factor_is_the_variance_of_a_mode_driven_by_correlated_error():
    # A mode y' = phi y + e with e of correlation rho^|k| per step: its stationary variance,
    # by the double sum sum_ij phi^i phi^j rho^|i - j| (truncated, numerically), over the
    # independent-error one 1 / (1 - phi^2), is the squared factor of every pair.
    taus = (0.4, 0.3, 0.0, 0.1, 0.1, 0.5)
    fac = coherence_factors(A, HP, taus)
    k = np.arange(3000)
    lag = np.abs(k[:, None] - k[None, :])
    for pair, tau in enumerate(taus):
        r = 2 * pair + 1
        decay = -A[r, r] / (2.0 if A[r, r - 1] != 0.0 else 1.0)
        phi = np.exp(-decay * HP)
        rho = np.exp(-HP / tau) if tau > 0 else 0.0
        var = (phi ** k[:, None] * phi ** k[None, :] * rho ** lag).sum()
        white = (phi ** (2 * k)).sum()
        assert fac[r] ** 2 == pytest.approx(var / white, rel=2e-3), (pair, fac[r] ** 2)
        assert fac[r - 1] == fac[r]
    np.testing.assert_array_equal(coherence_factors(A, HP, 0.0), np.ones(12))


def test_a_plant_step_that_is_not_the_envs_is_refused_with_the_field_and_value():
    with pytest.raises(ValueError, match=r"'plant_step_s' = -0.01; expected a number >= 0"):
        EstimatorSettings(plant_step_s=-0.01)
    with pytest.raises(ValueError, match=r"'model_error_time_s' = \(0.1, 0.2\); expected a "
                                         r"number >= 0 of seconds or six"):
        EstimatorSettings(model_error_time_s=(0.1, 0.2))
    with pytest.raises(ValueError, match=r"'linear_error' = 'yes'; expected one of"):
        EstimatorSettings(linear_error="yes")
    with pytest.raises(ValueError, match=r"estimator_config.plant_step_s' = 0.025; expected "
                                         r"this env's RK4 step .* = 0.005 s"):
        KambaraEnv(task="DepthHeading", substeps=10, estimator_config=DERIVED)
    KambaraEnv(task="DepthHeading", substeps=10,
               estimator_config={**DERIVED, "plant_step_s": 0.005})
