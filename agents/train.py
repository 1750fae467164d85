"""`kambara train`: SB3 training with a run directory, VecNormalize, EvalCallback,
TensorBoard logs, atomic checkpoints and a loadable model after Ctrl-C.

Run directory ``runs/<env>__<algo>__<observation>__<seed>__<time>/`` (``<algo>+stack<k>``
when it stacks k > 1 observations)::

    run.json            status (running | finished | interrupted), timesteps, wall time
    config.yaml         the resolved config (defaults filled in) and the observation
    command.txt         the command line
    model.zip           the final model (also written on Ctrl-C)
    vecnormalize.pkl    its observation/reward normaliser (if normalize; of one observation,
                        before any frame stacking; run.json records frame_stack)
    checkpoints/        model_<N>_steps.zip + vecnormalize_<N>_steps.pkl, atomically
    eval/               EvalCallback: best_model.zip, evaluations.npz
    tb/                 TensorBoard logs
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from agents.config import (
    RECURRENT,
    ConfigError,
    algo_class,
    algo_hyperparameters,
    check_env_id,
    check_observation,
    load_train_config,
    policy_kwargs,
    resolve_block,
)
from agents.learned import require_rl
from agents.recurrent import SEGMENTED
from kambara_env._io import atomic_write_text, run_names


def set_threads() -> None:
    """One BLAS/torch thread per process (workers run side by side on few cores)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


def new_run_dir(root: str | Path, name: str) -> Path:
    """Create ``root/name`` (or ``name-2``, ``name-3``, ...): never reuse a directory.
    (A training run is written in place: its ``run.json`` status says how far it got.)"""
    Path(root).mkdir(parents=True, exist_ok=True)
    for path in run_names(root, name):
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"{root}: could not find a free run directory name for {name}")


@contextlib.contextmanager
def _sigint_deferred():
    """Hold Ctrl-C until the block ends: a SIGINT inside torch's zip writer surfaces as
    a RuntimeError from C++ ("unexpected pos"), not as KeyboardInterrupt, and loses the
    checkpoint. Only the main thread may install handlers; elsewhere this is a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _atomic_save_model(model, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    with _sigint_deferred():
        model.save(str(tmp))
        os.replace(tmp, path)


def _atomic_save_normalizer(vec, path: Path) -> None:
    if vec is None:
        return
    tmp = path.with_name(f".{path.name}.tmp")
    with _sigint_deferred():
        vec.save(str(tmp))
        os.replace(tmp, path)


def make_vec_env(env_id: str, observation: str, env_kwargs: dict, n_envs: int, seed: int,
                 asymmetric: bool = False):
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    import kambara_env  # noqa: F401  (registers the ids)
    from agents.learned import AsymmetricObservation

    def factory(rank: int):
        def make():
            env = gym.make(env_id, observation=observation, **env_kwargs)
            env = Monitor(env)
            if asymmetric:
                env = AsymmetricObservation(env)
            env.action_space.seed(seed + rank)
            return env
        return make

    vec = DummyVecEnv([factory(i) for i in range(n_envs)])
    vec.seed(seed)
    return vec


def _callbacks(run: Path, cfg: dict, eval_env, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class AtomicCheckpoint(BaseCallback):
        def __init__(self, every: int):
            super().__init__()
            self.every = max(1, every // cfg["n_envs"])

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                ck = run / "checkpoints"
                ck.mkdir(exist_ok=True)
                n = self.num_timesteps
                _atomic_save_normalizer(self.model.get_vec_normalize_env(),
                                        ck / f"vecnormalize_{n}_steps.pkl")
                _atomic_save_model(self.model, ck / f"model_{n}_steps.zip")
            return True

    cbs = [AtomicCheckpoint(cfg["checkpoint_freq"])]
    if eval_env is not None:
        cbs.append(EvalCallback(eval_env, n_eval_episodes=cfg["n_eval_episodes"],
                                eval_freq=max(1, cfg["eval_freq"] // cfg["n_envs"]),
                                best_model_save_path=str(run / "eval"),
                                log_path=str(run / "eval"), deterministic=True, verbose=0))
    return cbs


def _stacked(venv, k: int):
    """``venv`` fed the last ``k`` observations (oldest first; zeros before the episode's
    first), after normalisation as rl-zoo3 does: the saved VecNormalize keeps the
    statistics of one observation."""
    from stable_baselines3.common.vec_env import VecFrameStack

    return VecFrameStack(venv, k) if k > 1 else venv


def _make_envs(cfg: dict, observation: str, evaluate: bool):
    """The training VecEnv (normalised and frame-stacked if configured) and the
    evaluation env or None."""
    from stable_baselines3.common.vec_env import VecNormalize

    env_kwargs, asym = cfg["env_kwargs"], cfg["asymmetric"]
    n_stack = cfg.get("frame_stack", 1)
    venv = make_vec_env(cfg["env_id"], observation, env_kwargs, cfg["n_envs"], cfg["seed"], asym)
    if cfg["normalize"]:
        venv = VecNormalize(venv, gamma=cfg.get("gamma", 0.99), **cfg["normalize"])
    if not evaluate:
        return _stacked(venv, n_stack), None
    eval_env = make_vec_env(cfg["env_id"], observation, env_kwargs, 1, cfg["seed"] + 10_000,
                            asym)
    if cfg["normalize"]:
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                **{k: v for k, v in cfg["normalize"].items()
                                   if k not in ("norm_reward", "gamma")})
    return _stacked(venv, n_stack), _stacked(eval_env, n_stack)


def _make_model(cfg: dict, venv, run: Path, tensorboard: bool):
    pk = policy_kwargs(cfg)
    policy = cfg["policy"]
    if cfg["asymmetric"]:
        from agents.learned import asymmetric_policy_class

        policy = asymmetric_policy_class()
        pk["actor_dims"] = int(venv.observation_space.shape[0]) - 14
    elif cfg["algo"] in RECURRENT and policy in SEGMENTED:
        policy = SEGMENTED[policy]()     # the same LSTM policy, trained segment-wise
    return algo_class(cfg["algo"])(policy, venv, seed=cfg["seed"], policy_kwargs=pk,
                                   device="cpu",
                                   tensorboard_log=str(run / "tb") if tensorboard else None,
                                   verbose=0, **algo_hyperparameters(cfg))


def _finish(run: Path, meta: dict, status: str, model, envs, t0: float) -> None:
    """Save the model (if one was built), write the final run.json, close the envs."""
    if model is not None:
        _atomic_save_normalizer(model.get_vec_normalize_env(), run / "vecnormalize.pkl")
        _atomic_save_model(model, run / "model.zip")
    meta.update(status=status, timesteps=int(model.num_timesteps) if model is not None else 0,
                wall_s=round(time.time() - t0, 2))
    with _sigint_deferred():
        atomic_write_text(run / "run.json", json.dumps(meta, indent=2))
    for env in envs:
        if env is not None:
            env.close()


def checked_block(config: dict) -> dict:
    """A config given as a mapping (a resolved block, perhaps edited: ``frame_stack`` set
    by a job) validated again as a file's block would be; errors name its source."""
    if not isinstance(config.get("env_id"), str):
        raise ConfigError(f"training config mapping: key 'env_id' = {config.get('env_id')!r}; "
                          "expected an env id (load_train_config adds it)")
    check_env_id(config["env_id"], "training config mapping")
    source = str(config.get("config_file", "training config mapping"))
    return resolve_block(dict(config), f"{source} [{config['env_id']}]", config["env_id"],
                         source)


def train(config: str | Path | dict, observation: str = "filtered", env_id: str | None = None,
          seed: int | None = None, runs_root: str | Path = "runs", timesteps: int | None = None,
          progress: bool = True, evaluate: bool = True, tensorboard: bool = True,
          run_name: str | None = None, callbacks=(), command: list[str] | None = None
          ) -> Path:
    """Train one model; returns its run directory. ``config`` is a YAML path or an
    already-resolved block (:func:`agents.config.load_train_config`).

    Ctrl-C once the run directory exists (it is created with its ``run.json``, Ctrl-C
    held meanwhile) ends the run cleanly: ``run.json`` says ``interrupted``, and the
    model is saved if it had been built."""
    require_rl("kambara train")
    set_threads()
    check_observation(observation)
    cfg = load_train_config(config, env_id) if not isinstance(config, dict) else \
        checked_block(config)
    if seed is not None:
        cfg["seed"] = int(seed)
    if timesteps is not None:
        cfg["n_timesteps"] = int(timesteps)
    algo = cfg["algo"]
    stamp = time.strftime("%Y%m%d-%H%M%S")
    kind = algo if cfg["frame_stack"] == 1 else f"{algo}+stack{cfg['frame_stack']}"
    name = run_name or f"{cfg['env_id']}__{kind}__{observation}__{cfg['seed']}__{stamp}"
    meta = {"status": "running", "env_id": cfg["env_id"], "algo": algo,
            "observation": observation, "seed": cfg["seed"], "asymmetric": cfg["asymmetric"],
            "frame_stack": cfg["frame_stack"], "n_timesteps": cfg["n_timesteps"],
            "started": stamp}
    t0 = time.time()
    run, model, envs, status = None, None, (None, None), "failed"
    try:
        with _sigint_deferred():          # a Ctrl-C here surfaces once run.json exists
            run = new_run_dir(runs_root, name)
            atomic_write_text(run / "run.json", json.dumps(meta, indent=2))
        resolved: dict[str, Any] = {**cfg, "observation": observation}
        atomic_write_text(run / "config.yaml", yaml.safe_dump(resolved, sort_keys=True))
        atomic_write_text(run / "command.txt", shlex.join(command or sys.argv) + "\n")
        envs = _make_envs(cfg, observation, evaluate)
        model = _make_model(cfg, envs[0], run, tensorboard)
        cbs = _callbacks(run, cfg, envs[1], progress) + list(callbacks)
        model.learn(total_timesteps=cfg["n_timesteps"], callback=cbs, progress_bar=progress,
                    tb_log_name=algo)
        status = "finished"
    except KeyboardInterrupt:
        status = "interrupted"
        where = (f"at {model.num_timesteps} steps; saving {run / 'model.zip'}"
                 if model is not None else "during start-up; no model to save")
        print(f"\ninterrupted {where}", file=sys.stderr)
    finally:
        if run is not None:
            _finish(run, meta, status, model, envs, t0)
    return run
