"""Learned controllers: SB3 models behind the controller interface, and the optional
asymmetric actor-critic (critic sees the truth, actor the estimate)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.config import ALGOS, RECURRENT, ConfigError, algo_class
from agents.controllers import Controller
from kambara_env.envs.observation import N_TASK_OBS, task_bounds, task_observation

RL_EXTRA = 'pip install -e ".[rl]"'


class MissingExtraError(RuntimeError):
    """An optional dependency group is not installed; the message names the extra."""


def require_rl(what: str) -> None:
    """Raise :class:`MissingExtraError` naming the ``rl`` extra if stable-baselines3 or
    torch cannot be imported (they are optional: the env and the classical controllers
    do without them)."""
    for module in ("torch", "stable_baselines3"):
        try:
            __import__(module)
        except ImportError as exc:
            raise MissingExtraError(
                f"{what} needs the optional 'rl' dependencies ({module} could not be "
                f"imported: {exc}); install them with {RL_EXTRA} in a source checkout, or "
                "pip install 'kambara-env[rl]'") from None


class AsymmetricObservation(gym.Wrapper):
    """Appends the task-relative observation of the *true* state (from ``info``) to the
    env's own observation: [obs (actor), truth (critic only)]."""

    def __init__(self, env):
        super().__init__(env)
        low, high = task_bounds(with_std=False)
        inner = env.observation_space
        self.n_actor = int(np.prod(inner.shape))
        self.observation_space = gym.spaces.Box(
            np.concatenate([inner.low.ravel(), low]), np.concatenate([inner.high.ravel(), high]),
            dtype=np.float32)

    def _augment(self, obs, info):
        truth = task_observation(info["state"], self.env.unwrapped.task.reference())
        return np.concatenate([np.asarray(obs, np.float32).ravel(), truth]).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._augment(obs, info), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return self._augment(obs, info), r, term, trunc, info


def _asymmetric_policy_class():
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class MaskedFlatten(BaseFeaturesExtractor):
        """Flatten, then zero every entry past ``n_keep``: the actor cannot see them."""

        def __init__(self, observation_space, n_keep: int):
            n = int(np.prod(observation_space.shape))
            super().__init__(observation_space, n)
            mask = torch.zeros(n)
            mask[:n_keep] = 1.0
            self.register_buffer("mask", mask, persistent=False)

        def forward(self, obs):
            return torch.flatten(obs, 1) * self.mask

    class AsymmetricActorCriticPolicy(ActorCriticPolicy):
        """Separate extractors: the critic gets [estimate, truth], the actor the estimate
        (the truth entries are masked to zero, so the deployed actor needs no truth)."""

        def __init__(self, *args, actor_dims: int = N_TASK_OBS, **kwargs):
            kwargs["share_features_extractor"] = False
            self.actor_dims = actor_dims
            super().__init__(*args, **kwargs)
            self.pi_features_extractor = MaskedFlatten(self.observation_space, actor_dims)
            self.features_extractor = self.pi_features_extractor

        def _get_constructor_parameters(self):
            data = super()._get_constructor_parameters()
            data["actor_dims"] = self.actor_dims
            return data

    return AsymmetricActorCriticPolicy


_POLICY_CLASS = None


def asymmetric_policy_class():
    global _POLICY_CLASS
    if _POLICY_CLASS is None:
        _POLICY_CLASS = _asymmetric_policy_class()
    return _POLICY_CLASS


def read_run(run_dir: str | Path) -> dict:
    """The run's ``run.json`` (algo, observation, env id, ...); clear errors otherwise."""
    run_dir = Path(run_dir)
    meta = run_dir / "run.json"
    if not meta.is_file():
        raise ConfigError(f"{run_dir}: not a training run directory (no run.json); give a "
                          "directory written by `kambara train`")
    data = json.loads(meta.read_text())
    if data.get("algo") not in ALGOS:
        raise ConfigError(f"{meta}: key 'algo' = {data.get('algo')!r}; valid: {list(ALGOS)}")
    k = data.get("frame_stack", 1)
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ConfigError(f"{meta}: key 'frame_stack' = {k!r}; expected a positive integer")
    return data


def find_model(run_dir: Path) -> tuple[Path, Path | None]:
    """(model.zip, vecnormalize.pkl or None): the final model, else the latest checkpoint."""
    if (run_dir / "model.zip").is_file():
        norm = run_dir / "vecnormalize.pkl"
        return run_dir / "model.zip", norm if norm.is_file() else None
    ckpts = sorted((run_dir / "checkpoints").glob("model_*_steps.zip"),
                   key=lambda p: int(p.stem.split("_")[1]))
    if not ckpts:
        raise ConfigError(f"{run_dir}: no model.zip and no checkpoints/model_*_steps.zip")
    steps = ckpts[-1].stem.split("_")[1]
    norm = run_dir / "checkpoints" / f"vecnormalize_{steps}_steps.pkl"
    return ckpts[-1], norm if norm.is_file() else None


class SB3Controller(Controller):
    """A trained SB3 model (and its VecNormalize statistics) as a controller.

    ``act`` normalises the observation with the saved running mean/variance (frozen) and
    returns the deterministic action. A frame-stacked run (``frame_stack`` k in its
    ``run.json``) is fed the last k normalised observations through SB3's own
    StackedObservations, the buffer VecFrameStack trains with (zeros before the episode's
    first observation); a recurrent run (``recurrent_ppo``) carries its LSTM state from
    one ``act`` to the next and starts it afresh (``episode_start``) after ``reset``.
    """

    def __init__(self, run_dir: str | Path, name: str | None = None):
        run_dir = Path(run_dir)
        self.meta = read_run(run_dir)
        self.name = name or f"{self.meta['algo']}:{run_dir.name}"
        model_path, norm_path = find_model(run_dir)
        if self.meta.get("asymmetric"):
            asymmetric_policy_class()  # the class must exist before unpickling
        self.model = algo_class(self.meta["algo"]).load(str(model_path), device="cpu")
        self.normalizer = None
        if norm_path is not None:
            with open(norm_path, "rb") as fh:
                self.normalizer = pickle.load(fh)
            self.normalizer.training = False
        self.frame_stack = int(self.meta.get("frame_stack", 1))
        self.recurrent = self.meta["algo"] in RECURRENT
        self.n_in = int(np.prod(self.model.observation_space.shape)) // self.frame_stack
        self.n_pad = self.n_in - N_TASK_OBS if self.meta.get("asymmetric") else 0
        self.observation = self.meta.get("observation")
        self.reset()

    def reset(self, seed=None) -> None:
        """Start an episode: empty frame stack, fresh LSTM state."""
        self.lstm_state = None            # (hidden, cell) of the actor's LSTM, or None
        self.episode_start = True
        self._stack = None

    def check_observation_space(self, space) -> None:
        self._check_entries(int(np.prod(space.shape)))

    def _check_entries(self, n: int) -> None:
        if n + self.n_pad != self.n_in:
            raise ConfigError(f"controller {self.name}: trained on observation "
                              f"{self.observation!r} ({self.n_in - self.n_pad} entries), "
                              f"cannot act on an observation of {n} entries")

    def _stacked(self, x: np.ndarray) -> np.ndarray:
        from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

        if self._stack is None:
            space = gym.spaces.Box(-np.inf, np.inf, x.shape, np.float32)
            self._stack = StackedObservations(1, self.frame_stack, space)
            return self._stack.reset(x[None])[0].copy()
        return self._stack.update(x[None], np.zeros(1, bool), [{}])[0][0].copy()

    def act(self, obs, info=None):
        x = np.asarray(obs, np.float32).ravel()
        self._check_entries(x.size)
        if self.n_pad:
            x = np.concatenate([x, np.zeros(self.n_pad, np.float32)])
        if self.normalizer is not None:
            x = self.normalizer.normalize_obs(x[None])[0]
        if self.frame_stack > 1:
            x = self._stacked(x)
        if not self.recurrent:
            action, _ = self.model.predict(x, deterministic=True)
            return np.asarray(action, np.float32)
        action, self.lstm_state = self.model.predict(
            x[None], state=self.lstm_state, episode_start=np.array([self.episode_start]),
            deterministic=True)
        self.episode_start = False
        return np.asarray(action[0], np.float32)
