"""The segment-wise LSTM recurrence of agents.recurrent against sb3-contrib's stepwise
loop (``RecurrentActorCriticPolicy._process_sequence``, an independent implementation):
outputs, final states and gradients, on sequences with episode starts at random
places, at the start, nowhere, and in every step; and a trained model saved and loaded
by its class name."""

import numpy as np
import pytest

th = pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy  # noqa: E402

from agents.recurrent import process_segments, segmented_policy_class  # noqa: E402


def _case(starts: np.ndarray, seed: int):
    """(features, states, episode_starts, lstm) of n_seq sequences of length L, laid
    out as sb3-contrib's training pass lays them out (sequence-major, flattened)."""
    n_seq, length = starts.shape
    gen = th.Generator().manual_seed(seed)
    th.manual_seed(seed)
    lstm = th.nn.LSTM(5, 7).double()
    feats = th.randn(n_seq * length, 5, generator=gen, dtype=th.float64, requires_grad=True)
    h0 = th.randn(1, n_seq, 7, generator=gen, dtype=th.float64)
    c0 = th.randn(1, n_seq, 7, generator=gen, dtype=th.float64)
    return feats, (h0, c0), th.tensor(starts.reshape(-1), dtype=th.float64), lstm


def _run(fn, feats, states, starts, lstm):
    lstm.zero_grad()
    if feats.grad is not None:
        feats.grad = None
    out, (h, c) = fn(feats, states, starts, lstm)
    weights = th.linspace(-1.0, 1.0, out.numel(), dtype=th.float64).reshape(out.shape)
    ((out * weights).sum() + h.sum() * 0.3 - c.sum() * 0.7).backward()
    grads = [p.grad.clone() for p in lstm.parameters()] + [feats.grad.clone()]
    return out.detach(), h.detach(), c.detach(), grads


def _starts_cases():
    rng = np.random.default_rng(3)
    random = (rng.random((6, 40)) < 0.05).astype(float)
    first = np.zeros((3, 12))
    first[:, 0] = 1.0
    every = np.ones((2, 5))
    none = np.zeros((4, 9))
    one_step = np.array([[1.0], [0.0], [1.0]])     # a rollout's batch: length 1
    return [random, first, every, none, one_step]


@pytest.mark.parametrize("case", range(5))
def test_segments_equal_the_stepwise_loop(case):
    starts = _starts_cases()[case]
    ref = _run(RecurrentActorCriticPolicy._process_sequence, *_case(starts, case))
    got = _run(process_segments, *_case(starts, case))
    for a, b in zip(ref[:3], got[:3]):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-12)
    for a, b in zip(ref[3], got[3]):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-11)


def test_reset_zeroes_the_state_at_a_start():
    """Hand check of the semantics: a sequence whose first step starts an episode gives
    the output of the LSTM from a zero state, whatever state it is handed."""
    starts = np.array([[1.0, 0.0, 0.0, 0.0]])
    feats, states, ep, lstm = _case(starts, 9)
    out, _ = process_segments(feats, states, ep, lstm)
    zero = (th.zeros_like(states[0]), th.zeros_like(states[1]))
    direct, _ = lstm(feats.reshape(1, 4, 5).swapaxes(0, 1), zero)
    np.testing.assert_allclose(out.detach().numpy(),
                               direct.detach().swapaxes(0, 1).reshape(4, 7).numpy(),
                               rtol=0, atol=1e-14)


def test_segmented_policy_saves_and_loads_by_name(tmp_path):
    import gymnasium as gym
    from sb3_contrib import RecurrentPPO

    env = gym.make("Pendulum-v1")
    model = RecurrentPPO(segmented_policy_class(), env, n_steps=16, batch_size=16,
                         n_epochs=1, seed=0, device="cpu",
                         policy_kwargs=dict(lstm_hidden_size=8, net_arch=[8]))
    model.learn(16)
    model.save(tmp_path / "m.zip")
    loaded = RecurrentPPO.load(tmp_path / "m.zip", device="cpu")
    assert type(loaded.policy).__name__ == "SegmentedMlpLstmPolicy"
    obs = np.linspace(-1, 1, 3, dtype=np.float32)[None]
    a1, _ = model.predict(obs, episode_start=np.array([True]), deterministic=True)
    a2, _ = loaded.predict(obs, episode_start=np.array([True]), deterministic=True)
    np.testing.assert_array_equal(a1, a2)


@pytest.mark.parametrize("name,observation", [("recurrent_ppo_depth_heading", "sensors"),
                                              ("ppo_depth_heading", "filtered")])
def test_training_is_deterministic_in_its_seed(tmp_path, name, observation):
    """Two trainings with one seed end with the same weights bit for bit (the LSTM's
    segment-wise pass included); another seed ends elsewhere."""
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.config import load_train_config
    from agents.train import train

    def weights(seed: int) -> dict:
        store = {}

        class Keep(BaseCallback):
            def _on_step(self) -> bool:
                return True

            def _on_training_end(self) -> None:
                store.update({k: v.clone() for k, v in self.model.policy.state_dict().items()})

        cfg = {**load_train_config(name), "n_timesteps": 256, "n_envs": 2, "n_steps": 64,
               "batch_size": 32, "n_epochs": 2}
        train(cfg, observation=observation, runs_root=tmp_path / f"{seed}", seed=seed,
              progress=False, evaluate=False, tensorboard=False, callbacks=[Keep()])
        return store

    a, b, c = weights(0), weights(0), weights(1)
    assert a.keys() == b.keys()
    for k in a:
        assert th.equal(a[k], b[k]), k
    assert any(not th.equal(a[k], c[k]) for k in a)
