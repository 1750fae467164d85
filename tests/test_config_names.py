"""Configs are named without a path, from any directory (issue 9, item 5).

One resolver (``kambara_env._config.resolve_config``) serves the vehicle, sensor, env and
training configs. The oracles are the YAML files' contents as written by hand below and
the resolved training configs as the loader gave them before the files became rl-zoo3
hyperparameter files (item 6).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
import yaml

import kambara_env  # noqa: F401  (registers the ids)
from agents.config import ConfigError, load_train_config, parse_kwargs_string
from kambara_env._config import config_dir, config_names, resolve_config
from kambara_env.sensors import SensorSuite
from kambara_env.vehicle.params import VehicleParams

REPO = Path(__file__).resolve().parents[1]
ENV = "Kambara-DepthHeading-v0"


def test_the_names_are_the_files_of_the_top_level_configs_folder():
    assert config_dir("env") == REPO / "configs" / "env"
    assert config_names("env") == ["depth_heading", "station_keeping_positioning"]
    assert config_names("vehicle") == ["kambara", "kambara_hydro"]  # + plant="hydrodynamic"
    assert config_names("sensors") == ["ideal", "motionpak", "positioning", "thesis"]
    assert config_names("train") == [
        "ppo_compare", "ppo_depth_heading", "ppo_frame_stack_depth_heading",
        "ppo_frame_stack_station_keeping", "ppo_station_keeping", "recurrent_ppo_depth_heading",
        "recurrent_ppo_station_keeping", "sac_depth_heading", "td3_depth_heading"]
    assert not (REPO / "kambara_env" / "configs").exists()     # no second copy to drift


def test_env_config_by_name_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make(ENV, config="depth_heading")
    s = env.unwrapped.settings
    # configs/env/depth_heading.yaml, read by eye
    assert s["randomize"] == {"noise_scale": [0.8, 1.2], "mass_scale": [0.95, 1.05],
                              "inertia_scale": [0.9, 1.1]}
    assert (s["task"], s["sensors"], s["control_period"], s["substeps"]) == (
        "DepthHeading", "thesis", 0.05, 2)
    # the README's repository-relative path works from here too, and means the same file
    same = gym.make(ENV, config="configs/env/depth_heading.yaml").unwrapped.settings
    assert same == s
    pos = gym.make("Kambara-StationKeeping-v0", config="station_keeping_positioning")
    assert pos.unwrapped.suite.names == ("depth", "accelerometer", "compass", "dvl", "usbl")


def test_a_file_in_the_working_directory_wins_over_the_shipped_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs" / "env").mkdir(parents=True)
    (tmp_path / "configs" / "env" / "depth_heading.yaml").write_text("substeps: 3\n")
    assert gym.make(ENV, config="configs/env/depth_heading.yaml").unwrapped.settings[
        "substeps"] == 3
    assert gym.make(ENV, config="depth_heading").unwrapped.settings["substeps"] == 2


def test_vehicle_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = gym.make(ENV, vehicle="kambara").unwrapped.params
    # configs/vehicle/kambara.yaml is the thesis' vehicle: 110 kg, mu = 10 N s/m, and the
    # inertia the thesis script gives (9.9294, 10.4955, 26.1265) kg m^2
    assert p.mass == 110.0 and p.mu_x == 10.0 and p.l6 == 0.15
    assert tuple(round(v, 4) for v in p.inertia) == (9.9294, 10.4955, 26.1265)
    assert VehicleParams.from_yaml("configs/vehicle/kambara.yaml") == p
    assert VehicleParams.from_yaml("kambara") == p == VehicleParams.thesis()


def test_sensors_by_name_and_by_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    by_name = gym.make(ENV, sensors="positioning").unwrapped.suite
    assert by_name.names == ("depth", "accelerometer", "compass", "dvl", "usbl")
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"include": "thesis", "sensors": {
        "dvl": {"type": "dvl"}}}))
    assert SensorSuite(str(path)).names == ("depth", "accelerometer", "compass", "dvl")
    assert gym.make(ENV, sensors=str(path)).unwrapped.suite.names == SensorSuite(
        str(path)).names


@pytest.mark.parametrize("kind, call, names", [
    ("env", lambda: gym.make(ENV, config="nope"), ["depth_heading",
                                                   "station_keeping_positioning"]),
    ("vehicle", lambda: gym.make(ENV, vehicle="nope"), ["kambara", "thesis"]),
    ("sensors", lambda: gym.make(ENV, sensors="nope"), ["ideal", "motionpak", "positioning",
                                                        "thesis"]),
    ("train", lambda: load_train_config("nope"), ["ppo_compare", "ppo_depth_heading"]),
])
def test_unknown_name_lists_the_valid_names(kind, call, names):
    with pytest.raises(ValueError) as exc:
        call()
    msg = str(exc.value)
    assert f"{kind} config 'nope'" in msg and "valid names" in msg
    assert all(repr(n) in msg for n in names), msg


def test_missing_path_says_so():
    with pytest.raises(ValueError, match=r"env config 'configs/env/nope.yaml': no such file"):
        resolve_config("env", "configs/env/nope.yaml")
    with pytest.raises(ValueError, match="expected a config name or a YAML path"):
        resolve_config("vehicle", 3)


# What load_train_config resolved from each shipped file before item 6 moved the
# project's keys into the `kambara` block and policy_kwargs into rl-zoo3's string form.
_PPO = {"algo": "ppo", "policy": "MlpPolicy", "n_envs": 4, "gamma": 0.98, "gae_lambda": 0.95,
        "ent_coef": 0.0, "n_steps": 512, "normalize": {"norm_obs": True, "norm_reward": True},
        "policy_kwargs": {"net_arch": [64, 64], "activation_fn": "tanh",
                          "log_std_init": -1.0}, "seed": 0, "asymmetric": False, "frame_stack": 1}
_OFF = {"policy": "MlpPolicy", "n_envs": 1, "normalize": {"norm_obs": True,
                                                          "norm_reward": False},
        "buffer_size": 200000, "batch_size": 256, "learning_starts": 2000, "gamma": 0.98,
        "train_freq": 8, "gradient_steps": 8, "policy_kwargs": {"net_arch": [128, 128]},
        "eval_freq": 20000, "n_eval_episodes": 3, "checkpoint_freq": 20000, "env_kwargs": {},
        "seed": 0, "asymmetric": False, "frame_stack": 1, "env_id": ENV}
BEFORE = {
    "ppo_compare": {**_PPO, "n_timesteps": 600000, "batch_size": 256, "n_epochs": 5,
                    "learning_rate": 5e-4, "clip_range": 0.2, "env_kwargs": {"sensors": "thesis"},
                    "checkpoint_freq": 50000, "eval_freq": 10000, "n_eval_episodes": 5,
                    "env_id": ENV},
    "ppo_depth_heading": {**_PPO, "n_timesteps": 200000, "batch_size": 128, "n_epochs": 10,
                          "learning_rate": 3e-4, "clip_range": 0.2, "eval_freq": 20000,
                          "n_eval_episodes": 3, "checkpoint_freq": 20000, "env_kwargs": {},
                          "env_id": ENV},
    "ppo_station_keeping": {**_PPO, "n_timesteps": 300000, "batch_size": 128, "n_epochs": 10,
                            "learning_rate": 3e-4, "env_kwargs": {"sensors": "thesis"},
                            "eval_freq": 25000, "n_eval_episodes": 3, "checkpoint_freq": 25000,
                            "env_id": "Kambara-StationKeeping-v0"},
    "sac_depth_heading": {**_OFF, "algo": "sac", "n_timesteps": 100000, "learning_rate": 7.3e-4,
                          "tau": 0.02},
    "td3_depth_heading": {**_OFF, "algo": "td3", "n_timesteps": 100000, "learning_rate": 1e-3},
}


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_training_configs_by_name_resolve_as_before(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = load_train_config(name)
    assert Path(cfg.pop("config_file")) == REPO / "configs" / "train" / f"{name}.yaml"
    assert cfg == BEFORE[name]


def test_rl_zoo_kwargs_strings_are_parsed_not_evaluated():
    where = "f.yaml [E]"
    assert parse_kwargs_string("dict(net_arch=dict(pi=[32], vf=[64, 64]), "
                               "activation_fn=nn.ReLU, ortho_init=False)", where, "k") == {
        "net_arch": {"pi": [32], "vf": [64, 64]}, "activation_fn": "relu", "ortho_init": False}
    assert parse_kwargs_string("{'activation_fn': th.nn.GELU}", where, "k") == {
        "activation_fn": "gelu"}
    for bad in ("__import__('os').system('true')", "dict(activation_fn=nn.Sigmoid)", "[1]",
                "dict(**x)", "dict("):
        with pytest.raises(ConfigError, match=r"f.yaml \[E\]: key 'k' = "):
            parse_kwargs_string(bad, where, "k")


def _write(tmp_path, data) -> Path:
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_project_block_errors_name_the_file_and_key(tmp_path):
    block = {"n_timesteps": 100, "policy": "MlpPolicy"}
    cfg = load_train_config(_write(tmp_path, {ENV: block, "kambara": {"algo": "ppo"}}))
    assert cfg["algo"] == "ppo" and cfg["env_id"] == ENV
    # the old layout, the project's keys inside the env block, still loads the same
    assert load_train_config(_write(tmp_path, {ENV: {**block, "algo": "ppo"}})) == {
        **cfg, "config_file": str(tmp_path / "t.yaml")}
    cases = [({ENV: {**block, "algo": "ppo"}, "kambara": {"algo": "sac"}},
              r"\['algo'\] given both here and in the 'kambara' block"),
             ({ENV: block, "kambara": {"algo": "ppo", "gamma": 0.9}},
              r"\[kambara\]: unknown key\(s\) \['gamma'\]"),
             ({ENV: block, "kambara": ["ppo"]}, r"\[kambara\]: expected a mapping"),
             ({ENV: {**block, "callback": "x"}, "kambara": {"algo": "ppo"}},
              r"rl-zoo3 key\(s\) \['callback'\] are not supported"),
             ({ENV: {**block, "policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Foo)"},
               "kambara": {"algo": "ppo"}}, r"key 'policy_kwargs' = ")]
    for data, message in cases:
        with pytest.raises(ConfigError, match=message) as exc:
            load_train_config(_write(tmp_path, data))
        assert str(tmp_path / "t.yaml") in str(exc.value)
