"""The memory-based agents of issue 13: RecurrentPPO (an LSTM policy) and frame-stacked
PPO, trained for a few hundred steps.

Oracles: the LSTM's hidden state and the action are recomputed in numpy from the saved
weights with the LSTM equations (PyTorch's gate order i, f, g, o), the state zeroed by hand
at each episode start; the stacked observation is built by hand (oldest first, zeros
before the episode's first); save/load is checked against the model held in memory at the
end of training.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

import kambara_env  # noqa: F401
from agents.config import ConfigError, load_train_config
from agents.learned import SB3Controller
from agents.registry import controller_label, make_controller
from agents.train import _make_envs, train

pytest.importorskip("sb3_contrib")

ENV = "Kambara-DepthHeading-v0"
TINY = {"n_timesteps": 128, "n_envs": 2, "n_steps": 32, "batch_size": 32, "n_epochs": 1}


def _keep_model(store: dict):
    from stable_baselines3.common.callbacks import BaseCallback

    class Keep(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            store["model"] = self.model

    return Keep()


def _train(tmp_path_factory, name: str, observation: str, **over):
    cfg = {**load_train_config(name), **TINY, **over}
    store: dict = {}
    run = train(cfg, observation=observation, runs_root=tmp_path_factory.mktemp("runs"),
                progress=False, evaluate=False, tensorboard=False,
                callbacks=[_keep_model(store)])
    return run, store["model"]


@pytest.fixture(scope="module")
def lstm_run(tmp_path_factory):
    return _train(tmp_path_factory, "recurrent_ppo_depth_heading", "sensors")


@pytest.fixture(scope="module")
def stack_run(tmp_path_factory):
    return _train(tmp_path_factory, "ppo_frame_stack_depth_heading", "filtered", frame_stack=3)


def _episode_obs(observation: str, seed: int, n: int) -> list[np.ndarray]:
    env = gym.make(ENV, observation=observation)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(n - 1):
        obs, *_ = env.step(rng.uniform(-0.3, 0.3, 5).astype(np.float32))
        out.append(obs)
    return out


def _normalised(ctrl: SB3Controller, obs) -> np.ndarray:
    rms, norm = ctrl.normalizer.obs_rms, ctrl.normalizer
    x = (np.asarray(obs, np.float64) - rms.mean) / np.sqrt(rms.var + norm.epsilon)
    return np.clip(x, -norm.clip_obs, norm.clip_obs)


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def _hand_lstm_step(weights: dict, x, h, c):
    """One step of the actor: the LSTM equations, the tanh layer, the action mean clipped
    to the action space [-1, 1]."""
    z = (weights["lstm_actor.weight_ih_l0"] @ x + weights["lstm_actor.bias_ih_l0"]
         + weights["lstm_actor.weight_hh_l0"] @ h + weights["lstm_actor.bias_hh_l0"])
    i, f, g, o = np.split(z, 4)
    c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
    h = _sigmoid(o) * np.tanh(c)
    a = np.tanh(weights["mlp_extractor.policy_net.0.weight"] @ h
                + weights["mlp_extractor.policy_net.0.bias"])
    mean = weights["action_net.weight"] @ a + weights["action_net.bias"]
    return np.clip(mean, -1.0, 1.0), h, c


def test_lstm_state_is_carried_within_an_episode_and_reset_at_its_start(lstm_run):
    run, _ = lstm_run
    ctrl = SB3Controller(run)
    weights = {k: v.double().numpy() for k, v in ctrl.model.policy.state_dict().items()}
    n_hidden = weights["lstm_actor.weight_hh_l0"].shape[1]
    episodes = [_episode_obs("sensors", 5, 6), _episode_obs("sensors", 6, 4)]
    carried_matters = False
    for seed, episode in zip((5, 6), episodes):
        ctrl.reset(seed)                  # the second episode starts from a used state
        h, c = np.zeros(n_hidden), np.zeros(n_hidden)
        for t, obs in enumerate(episode):
            action = ctrl.act(obs)
            x = _normalised(ctrl, obs)
            ref, h, c = _hand_lstm_step(weights, x, h, c)
            np.testing.assert_allclose(action, ref, atol=1e-5)
            np.testing.assert_allclose(ctrl.lstm_state[0][0, 0], h, atol=1e-5)
            np.testing.assert_allclose(ctrl.lstm_state[1][0, 0], c, atol=1e-5)
            if t:   # the same observation from a zero state gives another action
                fresh, _, _ = _hand_lstm_step(weights, x, 0 * h, 0 * c)
                carried_matters |= not np.allclose(fresh, ref, atol=1e-4)
    assert carried_matters


def test_lstm_controller_threads_predict_state_and_episode_start(lstm_run):
    # The controller against RecurrentPPO.predict called by hand with the state it
    # returned and episode_start True only at each episode's first step.
    run, _ = lstm_run
    ctrl = SB3Controller(run)
    model, state = ctrl.model, None
    for seed in (7, 8):
        ctrl.reset(seed)
        for t, obs in enumerate(_episode_obs("sensors", seed, 4)):
            x = _normalised(ctrl, obs).astype(np.float32)[None]
            ref, state = model.predict(x, state=state, episode_start=np.array([t == 0]),
                                       deterministic=True)
            np.testing.assert_allclose(ctrl.act(obs), ref[0], atol=1e-6)


@pytest.mark.parametrize("which", ["lstm", "stack"])
def test_save_load_gives_the_trained_models_actions(lstm_run, stack_run, which):
    run, trained = lstm_run if which == "lstm" else stack_run
    observation = "sensors" if which == "lstm" else "filtered"
    norm = trained.get_vec_normalize_env()
    a, b = SB3Controller(run), SB3Controller(run)
    k = a.frame_stack
    kind = "recurrent_ppo" if which == "lstm" else "ppo+stack3"
    assert run.name.startswith(f"{ENV}__{kind}__{observation}__0__")
    assert k == (1 if which == "lstm" else 3) == json.loads(
        (run / "run.json").read_text())["frame_stack"]
    state, hist = None, []
    for t, obs in enumerate(_episode_obs(observation, 11, 6)):
        x = norm.normalize_obs(np.asarray(obs, np.float32)[None])
        if which == "lstm":
            ref, state = trained.predict(x, state=state, episode_start=np.array([t == 0]),
                                         deterministic=True)
        else:
            hist.append(x[0])
            frames = [np.zeros_like(x[0])] * max(0, k - len(hist)) + hist[-k:]
            ref, _ = trained.predict(np.concatenate(frames)[None], deterministic=True)
        act = a.act(obs)
        np.testing.assert_array_equal(act, b.act(obs))
        np.testing.assert_allclose(act, ref[0], atol=1e-6)


def test_frame_stacked_controller_feeds_a_hand_built_stack(stack_run):
    run, _ = stack_run
    ctrl = SB3Controller(run)
    k = 3
    for seed in (2, 3):                       # the stack restarts at reset
        ctrl.reset(seed)
        episode = _episode_obs("filtered", seed, 5)
        for t, obs in enumerate(episode):
            frames = [np.zeros(14)] * max(0, k - 1 - t) + [
                _normalised(ctrl, o) for o in episode[max(0, t - k + 1):t + 1]]
            ref, _ = ctrl.model.predict(np.concatenate(frames).astype(np.float32),
                                        deterministic=True)
            np.testing.assert_allclose(ctrl.act(obs), ref, atol=1e-6)


def test_training_env_stacks_the_last_k_observations_oldest_first():
    cfg = {**load_train_config("ppo_frame_stack_depth_heading"), "n_envs": 1,
           "normalize": False, "frame_stack": 3, "seed": 4}
    venv, _ = _make_envs(cfg, "filtered", evaluate=False)
    assert venv.observation_space.shape == (42,)
    single = gym.make(ENV, observation="filtered")
    o, _ = single.reset(seed=4)
    hist = [np.zeros(14), np.zeros(14), o]
    np.testing.assert_allclose(venv.reset()[0], np.concatenate(hist[-3:]), rtol=1e-6)
    for u in np.linspace(-0.2, 0.2, 4):
        a = np.full(5, u, np.float32)
        hist.append(single.step(a)[0])
        stacked = venv.step(a[None])[0][0]
        np.testing.assert_allclose(stacked, np.concatenate(hist[-3:]), rtol=1e-6, atol=1e-7)
    venv.close()


def test_evaluate_runs_a_recurrent_policy_and_labels_it(lstm_run, stack_run):
    from agents.evaluate import Job, run_job

    run, _ = lstm_run
    out = run_job(Job(controller=f"recurrent_ppo:{run}", observation="sensors",
                      estimator="kf", env_id=ENV, seeds=[0]))
    (row,) = out["rows"]
    assert row["controller"] == "recurrent_ppo[sensors]" and row["steps"] > 0
    assert controller_label(f"ppo:{stack_run[0]}") == "ppo+stack3[filtered]"


def _cfg_file(tmp_path, block: dict, project: dict) -> str:
    base = {"n_timesteps": 100, "policy": "MlpPolicy"}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({ENV: {**base, **block}, "kambara": project}))
    return str(path)


@pytest.mark.parametrize("block, project, message", [
    ({}, {"algo": "lstm_ppo"}, "key 'algo' = 'lstm_ppo'; unknown algorithm, valid: "
     "['ppo', 'sac', 'td3', 'recurrent_ppo']"),
    ({}, {"algo": "ppo", "frame_stack": 0}, "key 'frame_stack' = 0; expected a positive"),
    ({}, {"algo": "ppo", "frame_stack": -2}, "key 'frame_stack' = -2; expected a positive"),
    ({}, {"algo": "ppo", "frame_stack": 2.5}, "key 'frame_stack' = 2.5; expected a positive"),
    ({}, {"algo": "ppo", "frame_stack": "4"}, "key 'frame_stack' = '4'; expected a positive"),
    ({"frame_stack": True}, {"algo": "ppo"}, "key 'frame_stack' = True; expected a positive"),
    ({}, {"algo": "recurrent_ppo"}, "key 'policy' = 'MlpPolicy'; algo 'recurrent_ppo' needs "
     "a recurrent policy"),
    ({"policy": "MlpLstmPolicy"}, {"algo": "ppo"}, "key 'policy' = 'MlpLstmPolicy' is "
     "recurrent; it needs algo one of ['recurrent_ppo']"),
    ({}, {"algo": "ppo", "asymmetric": True, "frame_stack": 2}, "key 'frame_stack' = 2; the "
     "asymmetric critic needs frame_stack 1"),
    ({"policy": "MlpLstmPolicy", "lstm_size": 3}, {"algo": "recurrent_ppo"},
     "unknown key(s) ['lstm_size'] for recurrent_ppo"),
])
def test_bad_memory_configs_name_the_file_and_key(tmp_path, block, project, message):
    path = _cfg_file(tmp_path, block, project)
    with pytest.raises(ConfigError) as exc:
        load_train_config(path)
    assert path in str(exc.value) and message in str(exc.value)


def test_recurrent_policy_refuses_an_observation_it_was_not_trained_on(lstm_run):
    run, _ = lstm_run
    env = gym.make(ENV, observation="filtered")
    msg = (r"trained on observation 'sensors' \(12 entries\), cannot act on an observation "
           r"of 14 entries")
    with pytest.raises(ConfigError, match=msg):
        make_controller(f"recurrent_ppo:{run}", env)
    with pytest.raises(ConfigError, match=msg):
        SB3Controller(run).act(np.zeros(14, np.float32))
    with pytest.raises(ConfigError, match="holds a recurrent_ppo model, not ppo"):
        make_controller(f"ppo:{run}", gym.make(ENV, observation="sensors"))
    with pytest.raises(ConfigError, match=r"unknown controller 'lstm:x'; valid: .*"
                                          r"'recurrent_ppo:RUN_DIR'"):
        make_controller("lstm:x", env)


def test_train_checks_a_mapping_config_as_it_checks_a_file(tmp_path):
    cfg = load_train_config("ppo_frame_stack_depth_heading")
    for over, message in ((
            {"frame_stack": 0}, "ppo_frame_stack_depth_heading.yaml [Kambara-DepthHeading-v0]: "
            "key 'frame_stack' = 0; expected a positive integer"),
            ({"env_id": None}, "key 'env_id' = None; expected an env id")):
        with pytest.raises(ConfigError) as exc:
            train({**cfg, **over}, runs_root=tmp_path / "runs", progress=False)
        assert message in str(exc.value)
    assert not (tmp_path / "runs").exists()


def test_a_run_with_a_bad_frame_stack_is_refused(tmp_path):
    (tmp_path / "run.json").write_text(json.dumps({"algo": "ppo", "frame_stack": 0}))
    with pytest.raises(ConfigError, match=r"run.json: key 'frame_stack' = 0; expected a "
                                          "positive integer"):
        SB3Controller(tmp_path)
