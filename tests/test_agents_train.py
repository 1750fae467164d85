"""SB3 training: run directory, save/load to the same actions, VecNormalize, an
interrupted run leaves a loadable checkpoint, SAC/TD3, asymmetric PPO, config errors."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import kambara_env  # noqa: F401
from agents.config import ConfigError, load_train_config
from agents.learned import SB3Controller
from agents.train import train

ENV = "Kambara-DepthHeading-v0"
REPO = Path(__file__).resolve().parent.parent


def _config(tmp_path, name="c.yaml", **over):
    block = {"algo": "ppo", "n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2,
             "normalize": True, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
             "policy_kwargs": {"net_arch": [16, 16], "activation_fn": "tanh"},
             "eval_freq": 128, "n_eval_episodes": 1, "checkpoint_freq": 128}
    block.update(over)
    path = tmp_path / name
    path.write_text(yaml.safe_dump({ENV: block}))
    return path


def _obs_batch(observation="filtered", n=20):
    env = gym.make(ENV, observation=observation)
    obs, info = env.reset(seed=3)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    return out


def test_ppo_trains_saves_and_loads_to_the_same_actions(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    run = train(_config(tmp_path), observation="filtered", runs_root=tmp_path / "runs",
                progress=False, tensorboard=True)
    assert run.name.startswith(f"{ENV}__ppo__filtered__0__")
    meta = json.loads((run / "run.json").read_text())
    assert meta["status"] == "finished" and meta["timesteps"] >= 256
    for f in ("config.yaml", "command.txt", "model.zip", "vecnormalize.pkl"):
        assert (run / f).is_file(), f
    assert list((run / "checkpoints").glob("model_*_steps.zip"))
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    assert (run / "eval" / "evaluations.npz").is_file()
    assert yaml.safe_load((run / "config.yaml").read_text())["observation"] == "filtered"
    a, b = SB3Controller(run), SB3Controller(run)
    # the reference path: SB3's own loaders
    venv = VecNormalize.load(str(run / "vecnormalize.pkl"),
                             DummyVecEnv([lambda: gym.make(ENV, observation="filtered")]))
    venv.training = False
    model = PPO.load(str(run / "model.zip"), device="cpu")
    for obs in _obs_batch():
        x = a.act(obs)
        np.testing.assert_array_equal(x, b.act(obs))
        ref, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
        np.testing.assert_allclose(x, ref[0], atol=1e-6)
    assert not np.allclose(a.normalizer.obs_rms.mean, 0.0)   # statistics were learnt


# The training CLI, with each completed model save announced on stdout: the test waits
# for the child's own report instead of watching the clock.
_ANNOUNCING_TRAIN = """
import sys
import agents.train
save = agents.train._atomic_save_model
def announce(model, path):
    save(model, path)
    print(f"saved {path}", flush=True)
agents.train._atomic_save_model = announce
from agents.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_interrupted_run_leaves_a_loadable_checkpoint(tmp_path):
    cfg = _config(tmp_path, n_timesteps=10_000_000, checkpoint_freq=128, eval_freq=10**9)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    stderr = (tmp_path / "stderr.txt").open("w")
    proc = subprocess.Popen([sys.executable, "-c", _ANNOUNCING_TRAIN, "train", "--config",
                             str(cfg), "--observation", "truth", "--runs-dir",
                             str(tmp_path / "runs"), "--no-progress"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=stderr, text=True)
    checkpoints = 0
    for line in proc.stdout:              # blocks until the child reports; ends if it exits
        checkpoints += "checkpoints/model_" in line
        if checkpoints == 2:
            break
    assert checkpoints == 2, (tmp_path / "stderr.txt").read_text()
    assert len(list((tmp_path / "runs").glob("*/checkpoints/model_*_steps.zip"))) >= 2
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)          # a guard against a hang, not a measurement
    stderr.close()
    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()
    (run,) = list((tmp_path / "runs").iterdir())
    meta = json.loads((run / "run.json").read_text())
    assert meta["status"] == "interrupted" and 0 < meta["timesteps"] < 10_000_000
    ctrl = SB3Controller(run)
    assert ctrl.act(_obs_batch("truth", 1)[0]).shape == (5,)
    (run / "model.zip").unlink()                 # the periodic checkpoint alone loads too
    assert SB3Controller(run).act(_obs_batch("truth", 1)[0]).shape == (5,)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_sac_td3_train_and_load(tmp_path, algo):
    cfg = _config(tmp_path, algo=algo, n_envs=1, learning_starts=64, batch_size=32,
                  buffer_size=1000, normalize={"norm_obs": True, "norm_reward": False})
    for k in ("n_steps", "n_epochs"):
        data = yaml.safe_load(cfg.read_text())
        data[ENV].pop(k)
        cfg.write_text(yaml.safe_dump(data))
    run = train(cfg, observation="filtered", runs_root=tmp_path / "runs", timesteps=200,
                progress=False, evaluate=False, tensorboard=False)
    import stable_baselines3
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    c = SB3Controller(run)
    # the reference path: SB3's own loaders and its deterministic predict
    venv = VecNormalize.load(str(run / "vecnormalize.pkl"),
                             DummyVecEnv([lambda: gym.make(ENV, observation="filtered")]))
    venv.training = False
    model = getattr(stable_baselines3, algo.upper()).load(str(run / "model.zip"), device="cpu")
    for obs in _obs_batch(n=3):
        ref, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
        np.testing.assert_allclose(c.act(obs), ref[0], atol=1e-6)


def test_asymmetric_ppo_actor_ignores_truth(tmp_path):
    run = train(_config(tmp_path, asymmetric=True), observation="filtered",
                runs_root=tmp_path / "runs", progress=False, evaluate=False,
                tensorboard=False)
    c = SB3Controller(run)
    obs = _obs_batch(n=2)[1]
    x = c.normalizer.normalize_obs(np.concatenate([obs, np.zeros(14, np.float32)])[None])
    y = x.copy()
    y[0, 14:] += 5.0                         # change only the critic's truth part
    pa, _ = c.model.predict(x, deterministic=True)
    pb, _ = c.model.predict(y, deterministic=True)
    np.testing.assert_array_equal(pa, pb)
    import torch

    with torch.no_grad():
        va = c.model.policy.predict_values(torch.as_tensor(x))
        vb = c.model.policy.predict_values(torch.as_tensor(y))
    assert not torch.allclose(va, vb)        # the critic does see it


@pytest.mark.parametrize("edit, message", [
    ({"drop": "policy"}, "missing required key 'policy'"),
    ({"n_envs": "four"}, "key 'n_envs' = 'four'; expected a positive integer"),
    ({"algo": "dqn"}, "unknown algorithm, valid: ['ppo', 'sac', 'td3', 'recurrent_ppo']"),
    ({"normalize": 3}, "key 'normalize' = 3"),
    ({"learning_rat": 0.1}, "unknown key(s) ['learning_rat'] for ppo"),
    ({"policy_kwargs": {"activation_fn": "sigmoid"}}, "activation_fn = 'sigmoid'"),
])
def test_config_errors_name_file_and_key(tmp_path, edit, message):
    path = _config(tmp_path)
    data = yaml.safe_load(path.read_text())
    if "drop" in edit:
        data[ENV].pop(edit["drop"])
    else:
        data[ENV].update(edit)
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_train_config(path)
    assert str(path) in str(exc.value) and message in str(exc.value)


def test_unknown_env_id_lists_valid(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump({"Kambara-Nope-v0": {"algo": "ppo"}}))
    with pytest.raises(ConfigError, match="valid: \\['Kambara-DepthHeading-v0'"):
        load_train_config(path)


def test_shipped_configs_are_valid():
    for path in sorted((REPO / "configs" / "train").glob("*.yaml")):
        cfg = load_train_config(path)
        assert cfg["algo"] in ("ppo", "sac", "td3", "recurrent_ppo")


def test_ctrl_c_during_a_save_is_held_until_the_file_is_complete(tmp_path):
    # A SIGINT that lands inside torch's zip writer used to surface as a RuntimeError and
    # lose the checkpoint; the save now finishes first, then the interrupt is raised.
    from agents.train import _atomic_save_model

    class Model:
        def save(self, path):
            os.kill(os.getpid(), signal.SIGINT)
            with open(path, "w") as fh:
                fh.write("complete")

    target = tmp_path / "model.zip"
    with pytest.raises(KeyboardInterrupt):
        _atomic_save_model(Model(), target)
    assert target.read_text() == "complete"
