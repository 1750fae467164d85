"""Bad configurations get a clear error naming the field; valid ones that were refused are
accepted (issue 9, items 2 and 3)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

from kambara_env.envs import state_checks
from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv
from kambara_env.fusion.estimation import ESTIMATORS
from kambara_env.vehicle.dynamics import DPHI, DPSI, DZ, PSI, Z

ALL_DISABLED = {"include": "thesis", "sensors": {
    name: {"enabled": False} for name in ("depth", "accelerometer", "compass")}}


# ---- numbers: numpy scalars are numbers -------------------------------------------------
def test_numpy_scalars_are_accepted():
    env = KambaraEnv(control_period=np.float32(0.05), substeps=np.int64(2),
                     randomize={"initial_position_m": np.float32(0.25)},
                     estimator_config={"q_linear": np.float64(1e-3),
                                       "initial_std": np.full(12, 0.1, np.float32)},
                     thruster_failures=[{"thruster": np.int64(1), "mode": "scaled",
                                         "value": np.float32(0.5)}],
                     sensors={"include": "thesis",
                              "sensors": {"depth": {"rate_hz": np.int64(100)}}})
    assert env.dt == pytest.approx(0.05, rel=1e-7) and env.substeps == 2
    assert env.h == env.dt / 2
    assert env.suite["depth"].rate_hz == 100.0
    assert env.plant_thrusters.scale.tolist() == [1.0, 0.5, 1.0, 1.0, 1.0]
    assert env.estimator.settings.initial_std == pytest.approx((0.1,) * 12)
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(5, np.float32))
    assert np.all(np.isfinite(obs))


def test_vector_env_takes_numpy_integers():
    vec = KambaraVectorEnv(num_envs=np.int64(2), max_episode_steps=np.int64(5))
    assert vec.num_envs == 2 and vec.max_episode_steps == 5
    assert vec.reset(seed=0)[0].shape == (2, 14)


# ---- kwargs that were accepted silently or failed obscurely ---------------------------
@pytest.mark.parametrize("kwargs,match", [
    ({"randomize": {"initial_position_m": float("inf")}}, r"randomize\.initial_position_m"),
    ({"randomize": {"initial_heading_deg": 720}}, r"initial_heading_deg.*180"),
    ({"thruster_failures": [{"thruster": True, "mode": "dead"}]}, r"thruster = True"),
    ({"thruster_failures": [{"thruster": 0, "mode": "scaled", "valu": 0.5}]},
     r"unknown key.*'valu'"),
    ({"thruster_failures": [{"thruster": 0, "mode": "scaled", "value": "half"}]},
     r"value = 'half'"),
    ({"thruster_failures": [{"thruster": 0, "mode": "dead", "value": 3.0}]}, r"takes no value"),
    ({"estimator_config": {"gate_probability": "high"}}, r"gate_probability' = 'high'"),
    ({"estimator_config": {"gate_probability": 1.0}}, r"gate_probability"),
    ({"estimator_config": {"q_angular": "x"}}, r"q_angular"),
    ({"estimator_config": {"thrust_direction": "on"}},
     r"'thrust_direction' = 'on'; expected one of \['off', 'consider', 'linearised'\]"),
    ({"estimator_config": {"accel_coupling": "true"}}, r"'accel_coupling' = 'true'"),
    ({"estimator_config": {"speed": 1}}, r"estimator_config.*unknown key.*speed"),
    ({"sensors": {"include": "thesis", "sensors": {"depth": {"latency_s": 5000}}}},
     r"'depth': key 'latency_s' = 5000; expected a number in \[0.0, 10.0\]"),
    ({"sensors": {"include": "thesis", "sensors": {"depth": {"rate_hz": 1e7}}}},
     r"'rate_hz' = 10000000.0; expected a number <= 1000"),
    ({"substeps": 10**9}, r"'substeps' = 1000000000; expected a positive integer <= 1000"),
    ({"control_period": 1e6}, r"'control_period' = 1000000.0; expected a number in \[0.001, 1\]"),
    ({"control_period": 0.5, "substeps": 1}, r"control_period / substeps = 0.5 s.*substeps >= 5"),
    ({"attitude_limit_deg": 90.0}, r"attitude_limit_deg.*85"),
    ({"randomize": {"mass_scale": [1e-9, 1.0]}}, r"mass_scale.*0.1 <= low"),
    ({"estimator_mismatch": {"inertia_scale": 1e9}}, r"estimator_mismatch.inertia_scale"),
    ({"sensors": {"noise_scale": 1e9, "include": "thesis"}}, r"noise_scale"),
])
def test_bad_kwargs_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KambaraEnv(**kwargs)


@pytest.mark.parametrize("observation", ["filtered", "filtered_uncertainty", "sensors"])
@pytest.mark.parametrize("sensors", [{}, {"sensors": {}}, ALL_DISABLED])
def test_no_sensor_needs_the_truth_observation(sensors, observation):
    with pytest.raises(ValueError, match=rf"no enabled sensor; observation '{observation}'"):
        KambaraEnv(sensors=sensors, observation=observation)


@pytest.mark.parametrize("sensors", [{}, ALL_DISABLED])
def test_no_sensor_is_valid_with_the_truth(sensors):
    env = KambaraEnv(sensors=sensors, observation="truth", task="StationKeeping")
    assert len(env.suite) == 0
    s0 = np.zeros(12)
    s0[Z] = 1.5
    obs, _ = env.reset(seed=0, options={"initial_state": s0, "target": [0, 0, 1.5, 0]})
    for _ in range(10):
        obs, _, terminated, _, info = env.step(np.zeros(5, np.float32))
    assert info["counters"]["sensor_samples"] == 0
    # neutrally buoyant at rest, no thrust: the vehicle stays where it is
    np.testing.assert_allclose(info["state"], s0, atol=1e-12)
    assert not terminated


# ---- actions and the episode protocol -----------------------------------------------
def test_complex_actions_are_rejected():
    env = KambaraEnv()
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning on the way
        with pytest.raises(ValueError, match=r"action = .*expected 5 real numbers.*complex"):
            env.step(np.array([0.1 + 0.5j, 0, 0, 0, 0]))
        with pytest.raises(ValueError, match=r"action = .*real numbers"):
            env.step(["a", 0, 0, 0, 0])


def test_step_before_reset_says_call_reset_first():
    with pytest.raises(gym.error.ResetNeeded, match=r"call reset\(\) first"):
        KambaraEnv().step(np.zeros(5, np.float32))


def test_stepping_after_termination_warns_once():
    env = KambaraEnv(task="DepthHeading", observation="truth")
    s = np.zeros(12)
    s[Z], s[DZ] = 0.02, -1.0  # rising fast just below the surface: terminates at step 1
    env.reset(seed=0, options={"initial_state": s})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.step(np.zeros(5))[2]
        assert not caught
        for _ in range(3):
            env.step(np.zeros(5))
        env.reset(seed=0, options={"initial_state": s})
        env.step(np.zeros(5))
        env.step(np.zeros(5))  # the new episode warns again, once
    texts = [str(w.message) for w in caught]
    assert len(texts) == 2 and all("after the episode terminated" in t for t in texts)


# ---- reset options -------------------------------------------------------------------
def test_waypoint_target_needs_a_waypoint():
    with pytest.raises(ValueError, match=r"Waypoint: target has shape \(0, 3\).*n >= 1"):
        KambaraEnv(task="Waypoint").reset(seed=0, options={"target": np.zeros((0, 3))})


@pytest.mark.parametrize("options,match", [
    ({"target": ["a", 1.0]}, r"reset option 'target' = \['a', 1.0\]; expected finite"),
    ({"target": [1e300, 0.0]}, r"reset option 'target'.*<= 1000"),
    ({"initial_state": [0.0] * 11 + [1j]}, r"reset option 'initial_state'"),
    ({"initial_std": [0.1] * 11 + [None]}, r"reset option 'initial_std'"),
])
def test_bad_reset_values_name_the_option(options, match):
    with pytest.raises(ValueError, match=match):
        KambaraEnv().reset(seed=0, options=options)


def test_huge_initial_estimate_names_the_option_and_the_bound():
    env = KambaraEnv()
    env.reset(seed=0)
    x0 = env.state.copy()
    x0[DPHI] = 1e200
    match = r"reset option 'initial_estimate': dphi = 1e\+200; expected .*rate 10 rad/s"
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"initial_estimate": x0})


def test_huge_initial_std_is_refused_at_make():
    with pytest.raises(ValueError, match=r"estimator_config.initial_std.*position 100 m"):
        KambaraEnv(estimator_config={"initial_std": [1e100] * 12})
    with pytest.raises(ValueError, match=r"reset option 'initial_std'.*angle 1 rad"):
        KambaraEnv().reset(seed=0, options={"initial_std": [1e100] * 12})


def test_bounds_table_follows_the_state_order():
    limits = state_checks.state_group_limits(state_checks.STATE_LIMITS)
    assert limits[[0, 2, 4]].tolist() == [1e3] * 3          # x, y, z [m]
    assert limits[[1, 3, 5]].tolist() == [10.0] * 3         # velocities [m/s]
    assert limits[[6, 8, 10]].tolist() == [2 * np.pi] * 3   # phi, theta, psi [rad]
    assert limits[[7, 9, 11]].tolist() == [10.0] * 3        # rates [rad/s]


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_estimates_at_the_bounds_run_without_a_reset_loop(estimator):
    """At the largest accepted std and an estimate at the bounds every estimator runs 50
    steps with finite output and at most one divergence reset (never a loop)."""
    std = state_checks.state_group_limits(state_checks.STD_LIMITS)
    env = KambaraEnv(estimator=estimator, estimator_config={"initial_std": std.tolist()})
    for seed, sign in ((0, 1.0), (1, -1.0)):
        env.reset(seed=seed)
        x0 = env.state.copy()
        x0[[1, 3, 5, 7, 9, 11]] = sign * 10.0   # every velocity and rate at its bound
        x0[PSI], x0[DPSI] = sign * 2 * np.pi, sign * 10.0
        env.reset(seed=seed, options={"initial_estimate": x0})
        for _ in range(50):
            obs, _, _, _, info = env.step(np.zeros(5, np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["estimate_std"]))
        assert info["counters"]["divergence_resets"] <= 1
