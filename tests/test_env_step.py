"""KambaraEnv's step against independent computations, its estimator, counters and errors."""

import math

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401  (registers the ids)
from kambara_env.envs.env import KambaraEnv
from kambara_env.vehicle.dynamics import PHI, PSI, THETA, Z, rk4_step
from kambara_env.vehicle.params import VehicleParams

P = VehicleParams.thesis()


def test_one_step_equals_rk4_of_the_lagged_thrust():
    # Pinning the initial state makes one step checkable by hand: the thrusters' lag
    # gives T = T_target (1 - exp(-dt / tau)) held over the step, integrated by 2 RK4
    # substeps of dt / 2.
    env = KambaraEnv(task="StationKeeping", sensors="ideal")
    s0 = np.array([0.1, 0.2, -0.3, 0.05, 1.5, -0.02, 0.05, 0.1, -0.04, 0.0, 1.0, 0.2])
    env.reset(seed=0, options={"initial_state": s0, "target": [0, 0, 1.5, 0.0]})
    command = np.array([0.5, -0.5, 1.0, 0.0, -1.0])
    _, _, _, _, info = env.step(command)
    frac = lambda c, lim: (abs(c) - 0.02) / 0.98 * lim  # deadband rescaling  # noqa: E731
    target = np.array([frac(0.5, 20), -frac(0.5, 15), 20.0, 0.0, -15.0])
    thrust = target * (1 - math.exp(-0.05 / 0.1))
    np.testing.assert_allclose(info["thrust"], thrust, rtol=1e-12)
    expected = rk4_step(s0, thrust, P, 0.05, substeps=2)
    np.testing.assert_allclose(info["state"], expected, atol=1e-12)


def test_reset_options_pin_target_and_estimate():
    env = KambaraEnv(task="DepthHeading")
    x0 = np.zeros(12)
    x0[Z] = 2.0
    _, info = env.reset(seed=0, options={"initial_state": x0, "initial_estimate": x0,
                                         "target": [1.0, 0.5]})
    np.testing.assert_array_equal(info["estimate"], x0)
    ref = env.task.reference()
    assert ref.position[2] == 1.0 and ref.heading == 0.5


def test_filtered_observation_converges_to_truth_on_ideal_sensors():
    env = KambaraEnv(task="DepthHeading", sensors="ideal")
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    truth = KambaraEnv(task="DepthHeading", sensors="ideal", observation="truth")
    truth.reset(seed=2)
    for _ in range(200):
        a = rng.uniform(-0.2, 0.2, 5)
        obs, *_ = env.step(a)
        obs_truth, *_ = truth.step(a)
    # depth, attitude and their rates (indices 6-13) are observed by the ideal suite
    np.testing.assert_allclose(obs[6:], obs_truth[6:], atol=5e-3)


def hold_depth_action(state, depth=1.5, heading=1.0, surge=0.3):
    vertical = np.clip(2.0 * (state[Z] - depth) + 2.0 * state[5], -1, 1)
    yaw = np.clip(math.sin(heading - state[PSI]) - 0.5 * state[11], -0.5, 0.5)
    return np.array([surge + yaw, surge - yaw, vertical, vertical, vertical])


def test_thesis_suite_estimate_stays_within_three_sigma():
    # Issue 5: roll, pitch, heading and depth errors inside 3 sigma over 95% of a long run.
    env = KambaraEnv(task="DepthHeading", sensors="thesis", observation="truth")
    _, info = env.reset(seed=11, options={"target": [1.5, 1.0]})
    rng = np.random.default_rng(1)
    inside, nis, dof = [], 0.0, 0
    for _ in range(2000):
        action = hold_depth_action(info["state"]) + rng.uniform(-0.2, 0.2, 5)
        _, _, terminated, _, info = env.step(action)
        assert not terminated
        inside.append(np.abs(info["estimation_error"]) < 3 * info["estimate_std"])
        nis, dof = nis + info["nis"], dof + info["nis_dof"]
    frac = np.mean(inside, axis=0)
    for idx in (PHI, THETA, PSI, Z):
        assert frac[idx] >= 0.95, (idx, frac[idx])
    assert 0.85 < nis / dof < 1.15  # the filter's innovations match its own covariance


def test_counters_match_the_injected_faults():
    sensors = {"include": "thesis", "sensors": {
        "depth": {"type": "depth", "rate_hz": 200, "dropout_prob": 0.2,
                  "spike_prob": 0.01, "spike_magnitude": 1.0}}}
    env = KambaraEnv(task="DepthHeading", sensors=sensors, observation="truth")
    _, info = env.reset(seed=5, options={"target": [1.5, 1.0]})
    invalid = samples = n_clipped = outliers = 0
    rng = np.random.default_rng(2)
    for _ in range(400):
        action = hold_depth_action(info["state"])
        action[0] = rng.choice([0.0, 1.5, -2.0])
        n_clipped += int(abs(action[0]) > 1)
        _, _, _, _, info = env.step(action)
        idx, _, values, valid = env.last_samples()
        invalid += int(np.sum(~valid[idx == 0]))
        samples += len(idx)
        depth = values[(idx == 0) & valid, 0]
        outliers += int(np.sum(np.abs(depth - info["state"][Z]) > 0.5))
    c = info["counters"]
    assert c["clipped_actions"] == n_clipped
    assert c["dropouts"] == invalid  # depth is the only sensor that drops samples
    assert c["sensor_samples"] == samples == 400 * (10 + 5 + 1)
    assert 0.15 < invalid / (400 * 10) < 0.25
    # A 1 m spike against a few-mm depth sigma is always rejected by the 99.99% gate; the
    # outliers are counted from the delivered samples themselves. Of ~6400 clean updates
    # the gate may reject a couple by chance (1e-4 each).
    assert outliers > 10
    assert outliers <= c["gated_updates"] <= outliers + 3


def test_vector_env_equals_single_envs():
    vec = gym.make_vec("Kambara-StationKeeping-v0", num_envs=3, sensors="ideal")
    vec.reset(seed=7)
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (60, 3, 5)).astype(np.float32)
    states = np.array([vec.step(a)[4]["state"] for a in actions])
    for i in range(3):
        env = gym.make("Kambara-StationKeeping-v0", sensors="ideal")
        env.reset(seed=7 + i)
        single = np.array([env.step(a[i])[4]["state"] for a in actions])
        np.testing.assert_allclose(states[:, i], single, atol=1e-9)


def test_the_clock_is_the_step_count_times_dt():
    # The closed form t = k dt (one rounding) at every step and at any episode length:
    # summing dt drifts (0.05 summed six times is already not 6 x 0.05) until, near
    # 100,000 steps, the sample intervals leave the fusion's time grid and the step raises.
    from kambara_env.envs.step_kernel import next_step_time
    t, dt = 0.0, 0.05
    for k in range(1, 200_001):
        t = next_step_time(t, dt)
        assert t == k * dt
    for compiled in (True, False):
        env = KambaraEnv(task="DepthHeading")
        env.reset(seed=3)
        env.estimator.use_compiled = compiled
        times = [env.step(np.zeros(5))[4]["time"] for _ in range(120)]
        assert times == [k * env.dt for k in range(1, 121)], compiled
    vec = gym.make_vec("Kambara-DepthHeading-v0", num_envs=2)
    vec.reset(seed=0)
    for _ in range(120):
        info = vec.step(np.zeros((2, 5), np.float32))[4]
    assert info["time"].tolist() == [120 * 0.05] * 2


def test_vector_env_autoresets_on_the_next_step():
    vec = gym.make_vec("Kambara-DepthHeading-v0", num_envs=2, max_episode_steps=3)
    vec.reset(seed=0)
    flags = [vec.step(np.zeros((2, 5), np.float32))[3] for _ in range(4)]
    assert not flags[1].any() and flags[2].all() and not flags[3].any()


def test_yaml_config_and_kwargs_override():
    env = KambaraEnv(config="configs/env/depth_heading.yaml", observation="truth")
    assert env.settings["observation"] == "truth"
    assert env.settings["randomize"]["noise_scale"] == [0.8, 1.2]


@pytest.mark.parametrize("kwargs,match", [
    ({"observation": "camera"}, r"'observation' = 'camera'.*expected one of"),
    ({"estimator": "pf"}, r"'estimator' = 'pf'"),
    ({"task": "Docking"}, r"'task' = 'Docking'"),
    ({"substeps": 0}, r"'substeps' = 0.*positive integer"),
    ({"control_period": -0.05}, r"'control_period' = -0.05"),
    ({"randomize": {"noise": [1, 2]}}, r"randomize.*unknown key.*noise"),
    ({"randomize": {"mass_scale": [1.2, 0.8]}}, r"mass_scale.*low <= high"),
    ({"estimator_mismatch": {"mass_scale": 0}}, r"estimator_mismatch.mass_scale"),
    ({"estimator_config": {"q_linear": -1}}, r"q_linear"),
    ({"sensors": "sonar"}, r"sonar"),
    ({"thruster_failures": [{"thruster": 7, "mode": "dead"}]}, r"thruster = 7"),
    ({"render_mode": "ascii"}, r"render_mode = 'ascii'"),
])
def test_bad_kwargs_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KambaraEnv(**kwargs)


def test_unknown_kwarg_in_yaml_names_file(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text("task: DepthHeading\nspeed: 3\n")
    with pytest.raises(ValueError, match=r"env\.yaml.*unknown key.*speed"):
        KambaraEnv(config=str(path))


@pytest.mark.parametrize("action,match", [
    (np.zeros(4), r"action has shape \(4,\)"),
    (np.array([0, np.nan, 0, 0, 0]), r"T2=nan"),
    (np.array([0, 0, 0, np.inf, 0]), r"T4=inf"),
])
def test_bad_actions_raise(action, match):
    env = KambaraEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize("options,match", [
    ({"initial_state": np.zeros(11)}, r"initial_state"),
    ({"initial_estimate": [np.nan] * 12}, r"initial_estimate"),
    ({"initial_std": -np.ones(12)}, r"initial_std"),
    ({"target": [1.0, 2.0, 3.0]}, r"DepthHeading: target"),
    ({"teleport": True}, r"teleport"),
])
def test_bad_reset_options_raise(options, match):
    with pytest.raises(ValueError, match=match):
        KambaraEnv().reset(seed=0, options=options)


def test_surface_and_depth_limits_terminate():
    env = KambaraEnv(task="DepthHeading")
    s = np.zeros(12)
    s[Z], s[5] = 0.02, -1.0  # rising fast just below the surface
    env.reset(seed=0, options={"initial_state": s})
    assert env.step(np.zeros(5))[2]
    s[Z], s[5] = 2.98, 1.0
    env.reset(seed=0, options={"initial_state": s})
    assert env.step(np.zeros(5))[2]


def test_mismatch_and_randomisation_reach_the_filter_and_the_plant():
    # The filter's belief and the plant are separate VehicleParams: a 1.5x mass belief
    # changes every estimator kind's model, a randomised plant mass changes the truth.
    env = KambaraEnv(estimator_mismatch={"mass_scale": 1.5, "inertia_scale": 0.5})
    assert env.estimator.params.mass == pytest.approx(1.5 * P.mass)
    assert env.estimator.params.inertia[2] == pytest.approx(0.5 * P.inertia[2])
    np.testing.assert_allclose(env.estimator._model.a[1, 1], -P.mu_x / (1.5 * P.mass))
    plant = KambaraEnv(randomize={"mass_scale": [2.0, 2.0]})
    plant.reset(seed=0)
    assert plant.plant_params.mass == pytest.approx(2.0 * P.mass)
    s0 = np.zeros(12)
    s0[Z] = 1.0
    s0[1] = 0.5
    plant.reset(seed=0, options={"initial_state": s0})
    state = plant.step(np.zeros(5))[4]["state"]
    heavy = VehicleParams(m_bottom=100, m_top=50, m_motor=14)  # the same mass, doubled
    np.testing.assert_allclose(state[:6], rk4_step(s0, np.zeros(5), heavy, 0.05, 2)[:6],
                               atol=1e-12)


@pytest.mark.parametrize("kind,steps", [("ekf", 400), ("ukf", 150)])
def test_nonlinear_filters_are_consistent_on_the_thesis_suite(kind, steps):
    # The EKF/UKF carry the same bias states as the KF; without them the accelerometer's
    # bias walk made the EKF's NEES per dof about 2.6 in a 30 s episode.
    env = KambaraEnv(task="DepthHeading", sensors="thesis", observation="truth", estimator=kind)
    _, info = env.reset(seed=11, options={"target": [1.5, 1.0]})
    assert env.estimator.n > 12  # bias states appended
    rng = np.random.default_rng(1)
    inside, nis, dof = [], 0.0, 0
    for _ in range(steps):
        action = hold_depth_action(info["state"]) + rng.uniform(-0.2, 0.2, 5)
        _, _, _, _, info = env.step(action)
        inside.append(np.abs(info["estimation_error"]) < 3 * info["estimate_std"])
        nis, dof = nis + info["nis"], dof + info["nis_dof"]
    assert np.all(np.mean(inside, axis=0) >= 0.95)
    assert 0.85 < nis / dof < 1.15
