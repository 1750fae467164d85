"""Training configs (rl-zoo3 style YAML keyed by env id) and their validation.

A file maps env ids to a block::

    Kambara-DepthHeading-v0:
      algo: ppo                 # ppo | sac | td3
      n_timesteps: 200000
      policy: MlpPolicy
      n_envs: 4
      normalize: true           # or {norm_obs: true, norm_reward: false, clip_obs: 10}
      policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}
      env_kwargs: {estimator: kf}
      learning_rate: 3.0e-4     # anything else: keyword arguments of the SB3 algorithm

Every error names the file, the env id and the key, with what was expected.
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path
from typing import Any

from kambara_env import TASK_IDS
from kambara_env._config import load_yaml_mapping

ALGOS = ("ppo", "sac", "td3")
OBSERVATIONS = ("truth", "sensors", "filtered", "filtered_uncertainty")
REQUIRED = ("algo", "n_timesteps", "policy")
RUNNER_KEYS = {
    # key: (default, checker name)
    "n_envs": (1, "posint"),
    "normalize": (False, "normalize"),
    "policy_kwargs": ({}, "mapping"),
    "env_kwargs": ({}, "mapping"),
    "eval_freq": (10_000, "posint"),
    "n_eval_episodes": (5, "posint"),
    "checkpoint_freq": (25_000, "posint"),
    "seed": (0, "int"),
    "asymmetric": (False, "bool"),
}
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu")
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma")


class ConfigError(ValueError):
    """A config problem; the message names the file and the key."""


def algo_class(name: str):
    import stable_baselines3 as sb3

    if name not in ALGOS:
        raise ConfigError(f"unknown algorithm {name!r}; valid: {list(ALGOS)}")
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]


def check_env_id(env_id: str, where: str = "env id") -> str:
    if env_id not in TASK_IDS:
        raise ConfigError(f"{where}: unknown env id {env_id!r}; valid: {sorted(TASK_IDS)}")
    return env_id


def check_observation(obs: str, where: str = "--observation") -> str:
    if obs not in OBSERVATIONS:
        raise ConfigError(f"{where}: observation {obs!r} is not one of {list(OBSERVATIONS)}")
    return obs


def _is_int(v) -> bool:
    return (isinstance(v, int) and not isinstance(v, bool)) or (
        isinstance(v, float) and math.isfinite(v) and v.is_integer())


def _check(value, kind: str, where: str, key: str):
    if kind == "posint":
        if not _is_int(value) or value <= 0:
            raise ConfigError(f"{where}: key '{key}' = {value!r}; expected a positive integer")
        return int(value)
    if kind == "int":
        if not _is_int(value):
            raise ConfigError(f"{where}: key '{key}' = {value!r}; expected an integer")
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: key '{key}' = {value!r}; expected true or false")
        return value
    if kind == "mapping":
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: key '{key}' = {value!r}; expected a mapping")
        return dict(value)
    if kind == "normalize":
        if isinstance(value, bool):
            return {"norm_obs": True, "norm_reward": True} if value else False
        if isinstance(value, dict):
            bad = sorted(set(value) - set(NORMALIZE_KEYS))
            if bad:
                raise ConfigError(f"{where}: key 'normalize' has unknown key(s) {bad}; valid: "
                                  f"{list(NORMALIZE_KEYS)}")
            return dict(value)
        raise ConfigError(f"{where}: key 'normalize' = {value!r}; expected true, false or a "
                          f"mapping of {list(NORMALIZE_KEYS)}")
    raise AssertionError(kind)


def load_train_config(path: str | Path, env_id: str | None = None) -> dict[str, Any]:
    """Read and validate one env block of a training config; returns the resolved block
    (defaults filled in) with ``env_id`` and ``config_file`` added."""
    path = Path(path)
    data = load_yaml_mapping(path)
    if env_id is None:
        if len(data) != 1:
            raise ConfigError(f"{path}: holds {sorted(data)}; choose one with --env")
        env_id = next(iter(data))
    check_env_id(env_id, str(path))
    if env_id not in data:
        raise ConfigError(f"{path}: no block for env id {env_id!r}; the file has {sorted(data)}")
    block = data[env_id]
    where = f"{path} [{env_id}]"
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping of hyperparameters, got {block!r}")
    return resolve_block(block, where, env_id, str(path))


def resolve_block(block: dict, where: str, env_id: str, source: str) -> dict[str, Any]:
    for key in REQUIRED:
        if key not in block:
            raise ConfigError(f"{where}: missing required key '{key}' (required: "
                              f"{list(REQUIRED)})")
    out = dict(block)
    if out["algo"] not in ALGOS:
        raise ConfigError(f"{where}: key 'algo' = {out['algo']!r}; unknown algorithm, valid: "
                          f"{list(ALGOS)}")
    out["n_timesteps"] = _check(out["n_timesteps"], "posint", where, "n_timesteps")
    if not isinstance(out["policy"], str):
        raise ConfigError(f"{where}: key 'policy' = {out['policy']!r}; expected a policy name "
                          "such as MlpPolicy")
    for key, (default, kind) in RUNNER_KEYS.items():
        out[key] = _check(out[key], kind, where, key) if key in out else default
    pk = out["policy_kwargs"]
    if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
        raise ConfigError(f"{where}: policy_kwargs.activation_fn = {pk['activation_fn']!r}; "
                          f"expected one of {list(ACTIVATIONS)}")
    if "net_arch" in pk and not isinstance(pk["net_arch"], (list, dict)):
        raise ConfigError(f"{where}: policy_kwargs.net_arch = {pk['net_arch']!r}; expected a "
                          "list of layer sizes or {pi: [...], vf: [...]}")
    if out["asymmetric"] and out["algo"] != "ppo":
        raise ConfigError(f"{where}: key 'asymmetric' is supported for algo ppo only, not "
                          f"{out['algo']!r}")
    hyper = algo_hyperparameters(out)
    cls = algo_class(out["algo"])
    valid = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env"}
    bad = sorted(set(hyper) - valid)
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {bad} for {out['algo']}; valid runner keys: "
                          f"{sorted(set(REQUIRED) | set(RUNNER_KEYS))}; valid {out['algo']} "
                          f"keys: {sorted(valid)}")
    out["env_id"] = env_id
    out["config_file"] = source
    return out


def algo_hyperparameters(cfg: dict[str, Any]) -> dict[str, Any]:
    """The keys passed straight to the SB3 constructor."""
    skip = set(REQUIRED) | set(RUNNER_KEYS) | {"env_id", "config_file"}
    return {k: v for k, v in cfg.items() if k not in skip}


def policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    import torch.nn as nn

    pk = dict(cfg["policy_kwargs"])
    if "activation_fn" in pk:
        pk["activation_fn"] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU,
                               "leaky_relu": nn.LeakyReLU, "gelu": nn.GELU}[pk["activation_fn"]]
    return pk
