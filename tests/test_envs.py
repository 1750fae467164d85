"""One parametrised test over every registered id and observation source (Minigrid style)."""

import json
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import kambara_env

ENV_IDS = sorted(kambara_env.TASK_IDS)
SOURCES = ["truth", "sensors", "filtered", "filtered_uncertainty"]
CASES = [(env_id, obs) for env_id in ENV_IDS for obs in SOURCES]


def rollout(env, seed, n, action_seed=0):
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(action_seed).uniform(-0.4, 0.4, size=(n, 5))
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a.astype(np.float32))
        out.append(np.concatenate([obs, [reward], info["state"], info["estimate"]]))
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


@pytest.mark.parametrize("env_id,observation", CASES)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id, observation):
    env = gym.make(env_id, observation=observation)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []
    assert env.observation_space.dtype == np.float32


@pytest.mark.parametrize("env_id,observation", CASES)
def test_seeded_rollouts_are_identical(env_id, observation):
    a = rollout(gym.make(env_id, observation=observation), seed=3, n=150)
    b = rollout(gym.make(env_id, observation=observation), seed=3, n=150)
    c = rollout(gym.make(env_id, observation=observation), seed=4, n=150)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


@pytest.mark.parametrize("env_id,observation", CASES)
def test_observations_are_fresh_arrays_inside_the_space(env_id, observation):
    env = gym.make(env_id, observation=observation)
    first, _ = env.reset(seed=0)
    second = env.step(env.action_space.sample())[0]
    assert first is not second and not np.shares_memory(first, second)
    assert env.observation_space.contains(first) and env.observation_space.contains(second)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_round_trip_continues_identically(env_id):
    env = gym.make(env_id)
    env.reset(seed=1)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = np.full(5, 0.3, np.float32)
    for _ in range(20):
        a, b = env.step(action), clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[4]["estimate"], b[4]["estimate"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec_is_json_and_remakes_the_same_env(env_id):
    env = gym.make(env_id, observation="filtered_uncertainty", estimator="ekf",
                   randomize={"noise_scale": [0.5, 1.5]})
    spec_json = env.spec.to_json()
    assert json.loads(spec_json)["kwargs"]["estimator"] == "ekf"
    again = gym.make(gym.envs.registration.EnvSpec.from_json(spec_json))
    assert again.observation_space == env.observation_space
    assert env.spec.max_episode_steps == kambara_env.TASK_IDS[env_id][1]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array_and_human(env_id, monkeypatch):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    assert env.metadata["render_fps"] == 20
    env.close()
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "pause", lambda _: None)  # no display here
    human = gym.make(env_id, render_mode="human")
    human.reset(seed=0)
    assert human.step(human.action_space.sample())[0] is not None
    human.close()
