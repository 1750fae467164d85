"""rl-zoo3 trains from every shipped training file (issue 9, item 6).

``python -m rl_zoo3.train --algo A --env E --gym-packages kambara_env --conf-file F`` is
run for each ``configs/train/*.yaml`` (one subprocess drives rl-zoo3's own ``train()``
once per file, so the imports are paid once). The oracle is the YAML file itself, read
with ``yaml.safe_load``: the model rl-zoo3 saved must carry the file's hyperparameters,
and it must have made gradient updates. rl-zoo3 calls recurrent_ppo ``ppo_lstm``; a
file's ``frame_stack`` must give a model on that many stacked observations.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rl_zoo3")

REPO = Path(__file__).resolve().parents[1]
FILES = sorted((REPO / "configs" / "train").glob("*.yaml"))
# few thousand steps: one PPO rollout (4 envs x 512); past SAC/TD3's learning_starts (2000)
STEPS = {"ppo": 2000, "sac": 2300, "td3": 2300, "recurrent_ppo": 2000}
ZOO_ALGO = {"recurrent_ppo": "ppo_lstm"}      # rl-zoo3's --algo where its name differs

DRIVER = """
import json, sys
from rl_zoo3.train import train
for argv in json.loads(sys.argv[1]):
    sys.argv = ["rl_zoo3.train", *argv]
    train()
"""


def _file(path: Path) -> tuple[str, str, dict]:
    data = yaml.safe_load(path.read_text())
    algo = data["kambara"]["algo"]
    (env_id,) = [k for k in data if k != "kambara"]
    return algo, env_id, data[env_id]


@pytest.fixture(scope="module")
def zoo_runs(tmp_path_factory):
    """Train once from every shipped file; returns {file stem: (algo, env id, model zip)}."""
    root = tmp_path_factory.mktemp("zoo")
    runs, argvs = {}, []
    for path in FILES:
        algo, env_id, _ = _file(path)
        log = root / path.stem
        zoo = ZOO_ALGO.get(algo, algo)
        argvs.append(["--algo", zoo, "--env", env_id, "--gym-packages", "kambara_env",
                      "--conf-file", str(path), "-n", str(STEPS[algo]), "-f", str(log),
                      "--seed", "0", "--eval-freq", "-1", "--num-threads", "1",
                      "--verbose", "0"])
        runs[path.stem] = (algo, env_id, log / zoo / f"{env_id}_1" / f"{env_id}.zip")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(argvs)], cwd=root,
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return runs


def test_every_ppo_sac_td3_recurrent_file_is_shipped():
    assert {_file(p)[0] for p in FILES} == {"ppo", "sac", "td3", "recurrent_ppo"}
    assert any(_file(p)[2].get("frame_stack", 1) > 1 for p in FILES)
    assert len(FILES) >= 9


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_rl_zoo_trains_with_the_files_hyperparameters(zoo_runs, path):
    import gymnasium as gym
    import torch.nn as nn

    from agents.config import algo_class

    algo, env_id, block = _file(path)
    model_zip = zoo_runs[path.stem][2]
    assert model_zip.is_file(), f"rl-zoo3 saved no model for {path.name}"
    model = algo_class(algo).load(model_zip, device="cpu")
    n_obs = gym.make(env_id, **block.get("env_kwargs", {})).observation_space.shape[0]
    assert model.observation_space.shape == (block.get("frame_stack", 1) * n_obs,)
    assert model.num_timesteps >= STEPS[algo]
    assert model._n_updates > 0                      # it trained, not only collected
    assert model.gamma == pytest.approx(block["gamma"])
    assert model.batch_size == block["batch_size"]
    assert model.lr_schedule(1.0) == pytest.approx(block["learning_rate"])
    if algo in ("ppo", "recurrent_ppo"):
        assert model.n_steps == block["n_steps"] and model.n_epochs == block["n_epochs"]
        assert model.n_envs == block["n_envs"]
        # the string form rl-zoo3 evaluates: dict(net_arch=[64, 64], activation_fn=nn.Tanh, ...)
        assert model.policy_kwargs["activation_fn"] is nn.Tanh
        assert model.policy_kwargs["net_arch"] == ([64, 64] if algo == "ppo" else [64])
        assert model.policy_kwargs["log_std_init"] == -1.0
        if algo == "recurrent_ppo":
            assert model.policy_kwargs["lstm_hidden_size"] == 64
            assert model.policy.lstm_actor.hidden_size == 64
            assert model.policy.lstm_critic is not None        # enable_critic_lstm
    else:
        assert model.buffer_size == block["buffer_size"]
        assert model.learning_starts == block["learning_starts"]
        assert model.policy_kwargs["net_arch"] == block["policy_kwargs"]["net_arch"]
