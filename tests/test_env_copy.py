"""A copied env (``copy.deepcopy`` or pickle) mid-episode continues bit for bit like the
original: the sensor suite's and the fusion's packed kernel buffers are shared with their
named views only inside one object, so a copy must rebuild those views (issue 9, item 1)."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401  (registers the ids)
from kambara_env.envs.config import OBSERVATIONS
from kambara_env.envs.vector_env import KambaraVectorEnv
from kambara_env.fusion.estimation import ESTIMATORS

COPIES = {"deepcopy": copy.deepcopy, "pickle": lambda env: pickle.loads(pickle.dumps(env))}


def assert_identical(a, b, where):
    """Bit-for-bit equality of step/reset outputs (arrays, floats, dicts, tuples)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_identical(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{where}[{k}]")
    elif isinstance(a, (np.ndarray, float, np.floating)):
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and x.shape == y.shape, where
        assert x.tobytes() == y.tobytes(), f"{where}: {x!r} != {y!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _continue_both(env, twin, actions, label):
    for k, a in enumerate(actions):
        assert_identical(env.step(a), twin.step(a), f"{label} step {k}")


def _check_copy(env, copier, actions):
    """Step 20, copy, step both 50 more with the same actions; then reset both with one
    seed and step 30 more (a reset writes through the views the copy must rebuild)."""
    env.reset(seed=11)
    for a in actions[:20]:
        env.step(a)
    twin = copier(env)
    _continue_both(env, twin, actions[20:70], "after the copy")
    assert_identical(env.reset(seed=5), twin.reset(seed=5), "reset")
    _continue_both(env, twin, actions[70:100], "after a reset")


def _actions(shape):
    return np.random.default_rng(0).uniform(-1.1, 1.1, (100,) + shape).astype(np.float32)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_copied_env_continues_identically(observation, estimator, how):
    env = gym.make("Kambara-DepthHeading-v0", observation=observation, estimator=estimator)
    _check_copy(env, COPIES[how], _actions((5,)))


@pytest.mark.parametrize("how", sorted(COPIES))
def test_copied_env_shares_its_buffers(how):
    """The copy's named fields are views of its own packed buffers, not of the original's."""
    env = gym.make("Kambara-StationKeeping-v0").unwrapped
    env.reset(seed=1)
    env.step(np.zeros(5, np.float32))
    twin = COPIES[how](env)
    for suite, other in ((twin.suite, env.suite),):
        assert np.shares_memory(suite._ticks, suite._I)
        assert np.shares_memory(suite._counters, suite._I)
        assert np.shares_memory(suite._drift, suite._F)
        assert not np.shares_memory(suite._I, other._I)
    fusion, original = twin.estimator._fusion[1], env.estimator._fusion[1]
    assert not np.shares_memory(fusion.state, original.state)
    twin.step(np.zeros(5, np.float32))  # the copy's filter is bound to its own state row
    f = twin.estimator.filter
    assert np.shares_memory(f.x, fusion.state) and np.shares_memory(f.P, fusion.state)
    assert not np.shares_memory(f.x, original.state)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("compiled", [True, False])
def test_copied_vector_env_continues_identically(compiled, how):
    env = KambaraVectorEnv(num_envs=3, max_episode_steps=40, compiled=compiled)
    assert env.compiled is compiled
    _check_copy(env, COPIES[how], _actions((3, 5)))


@pytest.mark.parametrize("how", sorted(COPIES))
def test_copied_make_vec_continues_identically(how):
    env = gym.make_vec("Kambara-StationKeeping-v0", num_envs=2,
                       vectorization_mode="vector_entry_point")
    _check_copy(env, COPIES[how], _actions((2, 5)))
