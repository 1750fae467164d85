"""The ``DERIVED`` tuning's process-noise floor (issue 11 section 3, README *Consistency*):
its closed form against the filter's own covariance, its share of the posterior over the
longest episode, the numerical health of the covariance over long runs, and the ``kf``'s
thrust turned at the interval's midpoint attitude against the plant's integration.

``KAMBARA_LONG_RUN_STEPS`` (default 20000, 1000 s of simulated time: past the 700 s at
which roll's variance would leave the normal doubles without a floor) sets the length of
the compiled long runs (the ``ekf``/``ukf`` run a quarter of it); any length runs (the
env's clock is the step count times dt, ``tests/test_env_step.py``)."""

import math
import os

import numpy as np
import pytest

from agents.registry import make_controller
from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.estimation import EstimatorSettings, StateEstimator
from kambara_env.fusion.settings import DERIVED
from kambara_env.sensors.suite import SensorSuite
from kambara_env.vehicle.dynamics import DX, DY, PSI, rk4_step
from kambara_env.vehicle.params import VehicleParams

LONG_RUN_STEPS = int(os.environ.get("KAMBARA_LONG_RUN_STEPS", "20000"))


def _rest_covariance(config, steps, sensors="thesis", seed=0):
    """The kf's full covariance after ``steps`` zero-thrust steps (the plant at rest)."""
    env = KambaraEnv(task="Waypoint", sensors=sensors, observation="filtered",
                     estimator_config=config)
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        env.step(np.zeros(5))
        out.append(env.estimator.P.copy())
    return np.array(out)


def test_the_floor_holds_the_stable_modes_at_their_stationary_variance():
    # With white angular acceleration of density q and no information (the compass adds
    # 1/R = 1e6 per sample to an information of 1/P > 1e30), P of a damped mode settles
    # at the model's stationary variance: for I phi'' = -k phi - mu phi' + w,
    # var(phi) = q I^2 / (2 mu k), var(phi') = q I / (2 mu) (a Lyapunov equation in
    # closed form); for the heading rate, var(psi') = q I_zz / (2 mu_psi). q = 1e-30
    # reaches it in 60 s at rest; the filter's P at 90 s matches to a few per cent (the
    # discretised white-noise Q differs from the continuous one by O(h mu / I)).
    q = 1e-30
    P = _rest_covariance({**DERIVED, "q_linear": q, "q_angular": q}, 1800)[-1]
    p = VehicleParams()
    ixx, iyy, izz = p.inertia
    k = p.mass * p.g * p.l6
    expected = {6: q * ixx**2 / (2 * p.mu_phi * k), 7: q * ixx / (2 * p.mu_phi),
                8: q * iyy**2 / (2 * p.mu_theta * k), 9: q * iyy / (2 * p.mu_theta),
                11: q * izz / (2 * p.mu_psi)}
    for i, v in expected.items():
        assert P[i, i] == pytest.approx(v, rel=0.05), (i, P[i, i], v)


def test_without_a_floor_the_stable_modes_covariance_decays_with_the_mode():
    # No process noise, no information: P_roll(t) = (Phi P Phi')_roll, whose envelope
    # decays like the mode's energy, exp(-mu_phi / I_xx t). Over 30 s at rest the
    # filter's roll variance falls by that factor (within its oscillation at 2 omega).
    # This is why any constant floor ends up dominating roll's P at rest.
    P = _rest_covariance({**DERIVED, "q_linear": 1e-300, "q_angular": 1e-300}, 1200)
    p = VehicleParams()
    rate = math.log(P[1199, 6, 6] / P[599, 6, 6]) / 30.0
    assert rate == pytest.approx(-p.mu_phi / p.inertia[0], rel=0.1), rate


@pytest.mark.parametrize("sensors", ["thesis", "positioning"])
def test_the_derived_floor_is_below_a_few_per_cent_of_the_posterior_over_90_s(sensors):
    # The longest episode (Waypoint, 90 s) at rest: with DERIVED's floor every state's
    # variance is within 3 % of the filter's with no white noise at all (1e-300).
    # With the old floor (1e-15) roll's was 1e29 times too high at the end.
    floor = np.diag(_rest_covariance(DERIVED, 1800, sensors)[-1])
    none = np.diag(_rest_covariance({**DERIVED, "q_linear": 1e-300, "q_angular": 1e-300},
                                    1800, sensors)[-1])
    np.testing.assert_allclose(floor[:12], none[:12], rtol=0.03)
    old = np.diag(_rest_covariance({**DERIVED, "q_linear": 1e-15, "q_angular": 1e-15},
                                   1800, sensors)[-1])
    assert old[6] > 1e20 * none[6]


def _check_covariance(P, where):
    """P finite, exactly symmetric, positive definite: the Cholesky factor of its
    correlation matrix exists (scale-free: P's diagonal spans 1e-52 to 1e-1 here)."""
    assert np.all(np.isfinite(P)), where
    assert np.array_equal(P, P.T), where
    d = np.diag(P)
    assert np.all(d > 0.0) and np.all(d > 1e-300), (where, d.min())
    s = 1.0 / np.sqrt(d)
    np.linalg.cholesky(P * s[:, None] * s[None, :])  # raises if not positive definite


def _long_run(estimator, steps, thrusting, compiled=True, initial_std=None):
    env = KambaraEnv(task="DepthHeading", sensors="thesis", observation="truth",
                     estimator=estimator, estimator_config=DERIVED)
    options = {"target": [1.5, 1.0]}
    if initial_std is not None:
        options["initial_std"] = initial_std
    obs, info = env.reset(seed=11, options=options)
    env.estimator.use_compiled = compiled
    ctrl = make_controller("pid", env)
    ctrl.reset(11)
    rng = np.random.default_rng(1)
    for step in range(steps):
        action = np.zeros(5)
        if thrusting:  # depth and heading held by PID, every thruster jittered
            action = np.clip(ctrl.act(obs, info) + rng.uniform(-0.2, 0.2, 5), -1.0, 1.0)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        if step % 50 == 0 or step == steps - 1:
            _check_covariance(env.estimator.filter.P, (estimator, step))
    assert info["counters"]["divergence_resets"] == 0
    return env


@pytest.mark.parametrize("thrusting", [False, True])
def test_the_compiled_kf_covariance_stays_positive_definite_over_long_runs(thrusting):
    # At rest roll's P settles near 3e-52 (the floor; without it it would leave the
    # normal doubles after about 700 s); under random thrust the q_thrusting floor holds.
    env = _long_run("kf", LONG_RUN_STEPS, thrusting)
    assert env.estimator.filter.P[6, 6] > 1e-60


@pytest.mark.parametrize("estimator", ["ekf", "ukf"])
def test_the_compiled_ekf_ukf_covariance_stays_positive_definite_at_rest(estimator):
    _long_run(estimator, LONG_RUN_STEPS // 4, False)


def test_the_python_kf_covariance_stays_positive_definite_at_the_floors_level():
    # The Python reference (Joseph form), started with attitude and rate sigmas of 1e-24
    # so that roll's P reaches the floor's level (3e-52) within 20 s (2 ms per step).
    std = np.array(EstimatorSettings().initial_std)
    std[6:12] = 1e-24
    env = _long_run("kf", 400, False, compiled=False, initial_std=std)
    assert env.estimator.filter.P[6, 6] < 1e-50


def _predicted(settings, x0, thrust, h):
    params = VehicleParams()
    est = StateEstimator("kf", SensorSuite("thesis", params=params), params, settings)
    est.reset(x0)
    est.predict(thrust, h)
    return est.x.copy()


def test_the_kf_turns_the_thrust_at_the_intervals_midpoint_attitude():
    # Turning at 0.5 rad/s with 30 N of surge: the plant (RK4, 1000 substeps, the truth
    # to 1e-15 here) turns its thrust with the attitude as it changes; the kf holds it
    # over the interval. Held at the start attitude, the velocity error is, to leading
    # order, h^2 / 2 * psi' * |T| / M across the thrust (closed form); at the midpoint
    # it is O(h^3), here below 1 % of that.
    params = VehicleParams()
    x0 = np.zeros(12)
    x0[4], x0[1], x0[3], x0[PSI], x0[11] = 1.5, 0.4, 0.1, 0.3, 0.5
    thrust = np.array([18.0, 12.0, 0.0, 0.0, 0.0])
    h = 0.005
    truth = rk4_step(x0, thrust, params, h, substeps=1000)
    start = _predicted(EstimatorSettings(thrust_direction="off"), x0, thrust, h)
    mid = _predicted(EstimatorSettings(**DERIVED), x0, thrust, h)
    across = h**2 / 2 * x0[11] * thrust[:2].sum() / params.mass
    err_start = np.hypot(*(start - truth)[[DX, DY]])
    err_mid = np.hypot(*(mid - truth)[[DX, DY]])
    assert err_start == pytest.approx(across, rel=0.1), (err_start, across)
    assert err_mid < 0.01 * across, (err_mid, across)


@pytest.mark.parametrize("kind", ["kf", "ekf"])
def test_q_thrusting_adds_white_acceleration_only_while_thrusting(kind):
    # One predict of h from the same prior: with thrust the covariance gains exactly the
    # white-acceleration block q [[h^3/3, h^2/2], [h^2/2, h]] on each (position, rate)
    # pair (hand-written here), with zero thrust nothing.
    params = VehicleParams()
    suite = SensorSuite("thesis", params=params)
    x0 = np.zeros(12)
    x0[4], x0[PSI], x0[11] = 1.5, 0.3, 0.2
    h, q = 0.005, 1e-6

    def after(thrust, q_thrusting):
        est = StateEstimator(kind, suite, params,
                             EstimatorSettings(**{**DERIVED, "q_thrusting": q_thrusting}))
        est.reset(x0)
        est.predict(np.asarray(thrust, dtype=float), h)
        return est.filter.P.copy()

    block = q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]])
    expected = np.zeros_like(after(np.zeros(5), 0.0))
    for i in range(0, 12, 2):
        expected[i:i + 2, i:i + 2] = block
    thrust = [10.0, 8.0, 3.0, 3.0, 2.0]
    # atol: the rounding of P's largest entries (0.09), eps x 0.09 = 2e-17
    np.testing.assert_allclose(after(thrust, q) - after(thrust, 0.0), expected,
                               rtol=1e-9, atol=1e-16)
    np.testing.assert_array_equal(after(np.zeros(5), q), after(np.zeros(5), 0.0))


def test_a_negative_q_thrusting_is_refused_with_its_name_and_value():
    with pytest.raises(ValueError, match=r"'q_thrusting' = -1e-22; expected a number >= 0"):
        EstimatorSettings(q_thrusting=-1e-22)
    with pytest.raises(ValueError, match=r"estimator_config.q_thrusting"):
        KambaraEnv(task="DepthHeading", estimator_config={"q_thrusting": float("nan")})
