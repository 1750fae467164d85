"""Training configs (rl-zoo3 hyperparameter files) and their validation.

A file maps env ids to an rl-zoo3 block, plus one ``kambara`` block with the keys only
``kambara train`` reads::

    Kambara-DepthHeading-v0:    # what rl-zoo3 reads (python -m rl_zoo3.train --conf-file)
      n_timesteps: 200000
      policy: MlpPolicy
      n_envs: 4
      normalize: true           # or {norm_obs: true, norm_reward: false, clip_obs: 10}
      policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"   # or a mapping
      env_kwargs: {estimator: kf}
      learning_rate: 3.0e-4     # anything else: keyword arguments of the SB3 algorithm
    kambara:                    # rl-zoo3 reads only the env-id block, so it ignores this
      algo: ppo                 # ppo | sac | td3 | recurrent_ppo (rl-zoo3 takes --algo)
      eval_freq: 20000          # also n_eval_episodes, checkpoint_freq, seed, asymmetric,
                                # frame_stack

``algo: recurrent_ppo`` is sb3-contrib's RecurrentPPO (rl-zoo3 calls it ``ppo_lstm``,
:data:`RL_ZOO_ALGO`) and takes an LSTM policy (``MlpLstmPolicy``). ``frame_stack: k``
(an integer >= 1, default 1 = none) feeds any algorithm the last k observations,
oldest first, through SB3's VecFrameStack placed after VecNormalize, exactly as rl-zoo3
does with its own ``frame_stack`` key; it may therefore sit in either block, and in the
env-id block rl-zoo3 trains the same stacked model.

rl-zoo3 passes every key it does not know to the algorithm's constructor, which is why
the project's own keys live in the ``kambara`` block; inside the env block they are still
accepted (such a file is then for ``kambara train`` only). rl-zoo3 evaluates
``policy_kwargs`` given as a string; here the string is parsed, not evaluated: literals,
``dict(...)`` and the activations ``nn.Tanh``, ``nn.ReLU``, ``nn.ELU``, ``nn.LeakyReLU``
and ``nn.GELU``. A file is found by name (``ppo_depth_heading``, from ``configs/train/``)
or by path. Every error names the file, the env id and the key, with what was expected.
"""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path
from typing import Any

from kambara_env import TASK_IDS
from kambara_env._config import load_yaml_mapping, resolve_config

ALGOS = ("ppo", "sac", "td3", "recurrent_ppo")
RECURRENT = ("recurrent_ppo",)
# rl-zoo3's name of an algorithm where it differs (its --algo argument)
RL_ZOO_ALGO = {"recurrent_ppo": "ppo_lstm"}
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
    "frame_stack": (1, "posint"),
}
PROJECT_BLOCK = "kambara"
# the keys rl-zoo3 does not read; they go in the ``kambara`` block
PROJECT_KEYS = ("algo", "eval_freq", "n_eval_episodes", "checkpoint_freq", "seed", "asymmetric",
                "frame_stack")
# rl-zoo3 keys that `kambara train` does not implement
RL_ZOO_ONLY = ("env_wrapper", "vec_env_wrapper", "callback", "monitor_kwargs", "noise_type",
               "noise_std")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu")
_ACTIVATION_CLASSES = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu", "LeakyReLU": "leaky_relu",
                       "GELU": "gelu"}
_TORCH_MODULES = ("nn", "th.nn", "torch.nn")
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma")


class ConfigError(ValueError):
    """A config problem; the message names the file and the key."""


def algo_class(name: str):
    """The SB3 (or sb3-contrib) class of the algorithm ``name``."""
    import stable_baselines3 as sb3

    if name not in ALGOS:
        raise ConfigError(f"unknown algorithm {name!r}; valid: {list(ALGOS)}")
    if name == "recurrent_ppo":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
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
        if isinstance(value, str):
            value = parse_kwargs_string(value, where, key)
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: key '{key}' = {value!r}; expected a mapping")
        return dict(value)
    if kind == "normalize":
        if isinstance(value, str):
            value = parse_kwargs_string(value, where, key)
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


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def _kwargs_value(node: ast.AST, text: str, where: str, key: str) -> Any:
    """One value of an rl-zoo3 kwargs string: a literal, ``dict(...)``, ``{...}``, a list
    or tuple of those, or an activation class such as ``nn.Tanh`` (returned by name)."""
    def sub(n):
        return _kwargs_value(n, text, where, key)

    if isinstance(node, ast.Call) and _dotted(node.func) == "dict" and not node.args \
            and all(kw.arg is not None for kw in node.keywords):
        return {kw.arg: sub(kw.value) for kw in node.keywords}
    if isinstance(node, ast.Dict) and all(isinstance(k, ast.Constant) for k in node.keys):
        return {k.value: sub(v) for k, v in zip(node.keys, node.values)}
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [sub(e) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Attribute) and node.attr in _ACTIVATION_CLASSES \
            and _dotted(node.value) in _TORCH_MODULES:
        return _ACTIVATION_CLASSES[node.attr]
    try:
        return ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError):
        raise ConfigError(
            f"{where}: key '{key}' = {text!r}: cannot read {ast.unparse(node)!r}; expected "
            "literals, dict(...) and activations nn.Tanh, nn.ReLU, nn.ELU, nn.LeakyReLU, "
            "nn.GELU") from None


def parse_kwargs_string(text: str, where: str, key: str) -> dict[str, Any]:
    """rl-zoo3's string form of a kwargs mapping (``"dict(net_arch=[64, 64],
    activation_fn=nn.Tanh)"``), parsed without evaluating it; activations by name."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        tree = None
    value = None if tree is None else _kwargs_value(tree, text, where, key)
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: key '{key}' = {text!r}; expected a mapping or a string "
                          "such as \"dict(net_arch=[64, 64], activation_fn=nn.Tanh)\"")
    return value


def _env_ids(data: dict) -> list:
    return [k for k in data if k != PROJECT_BLOCK]


def load_train_config(spec: str | Path, env_id: str | None = None) -> dict[str, Any]:
    """Read and validate one env block of a training config (a name such as
    ``"ppo_depth_heading"`` or a path); returns the resolved block (defaults filled in,
    the ``kambara`` block merged in) with ``env_id`` and ``config_file`` added."""
    try:
        path = resolve_config("train", spec)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    data = load_yaml_mapping(path)
    if env_id is None:
        if len(_env_ids(data)) != 1:
            raise ConfigError(f"{path}: holds {sorted(_env_ids(data))}; choose one with --env")
        env_id = _env_ids(data)[0]
    check_env_id(env_id, str(path))
    if env_id not in data:
        raise ConfigError(f"{path}: no block for env id {env_id!r}; the file has "
                          f"{sorted(_env_ids(data))}")
    block = data[env_id]
    where = f"{path} [{env_id}]"
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping of hyperparameters, got {block!r}")
    return resolve_block(_merge_project_block(data, block, str(path), where), where, env_id,
                         str(path))


def _merge_project_block(data: dict, block: dict, source: str, where: str) -> dict:
    """The env block with the file's ``kambara`` block (project-only keys) merged in."""
    extra = data.get(PROJECT_BLOCK, {})
    if not isinstance(extra, dict):
        raise ConfigError(f"{source} [{PROJECT_BLOCK}]: expected a mapping of "
                          f"{list(PROJECT_KEYS)}, got {extra!r}")
    bad = sorted(set(extra) - set(PROJECT_KEYS))
    if bad:
        raise ConfigError(f"{source} [{PROJECT_BLOCK}]: unknown key(s) {bad}; valid: "
                          f"{list(PROJECT_KEYS)} (hyperparameters go in the env-id block)")
    twice = sorted(set(extra) & set(block))
    if twice:
        raise ConfigError(f"{where}: key(s) {twice} given both here and in the "
                          f"'{PROJECT_BLOCK}' block; keep one")
    return {**block, **extra}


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
    _check_memory(out, where)
    hyper = algo_hyperparameters(out)
    zoo = sorted(set(hyper) & set(RL_ZOO_ONLY))
    if zoo:
        raise ConfigError(f"{where}: rl-zoo3 key(s) {zoo} are not supported by kambara train")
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


def _check_memory(out: dict, where: str) -> None:
    """The policy matches the algorithm (LSTM policies for recurrent_ppo only), and the
    asymmetric critic's masking (the truth appended last) is not mixed with memory."""
    lstm = "Lstm" in out["policy"]
    if out["algo"] in RECURRENT and not lstm:
        raise ConfigError(f"{where}: key 'policy' = {out['policy']!r}; algo {out['algo']!r} "
                          "needs a recurrent policy such as MlpLstmPolicy")
    if lstm and out["algo"] not in RECURRENT:
        raise ConfigError(f"{where}: key 'policy' = {out['policy']!r} is recurrent; it needs "
                          f"algo one of {list(RECURRENT)}, not {out['algo']!r}")
    if out["asymmetric"] and out["algo"] != "ppo":
        raise ConfigError(f"{where}: key 'asymmetric' is supported for algo ppo only, not "
                          f"{out['algo']!r}")
    if out["asymmetric"] and out["frame_stack"] > 1:
        raise ConfigError(f"{where}: key 'frame_stack' = {out['frame_stack']}; the asymmetric "
                          "critic needs frame_stack 1 (it masks the truth appended last)")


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
