"""The compiled vector env stepped beside its Python loop, for the tests that compare them."""

import numpy as np

from kambara_env.envs.vector_env import KambaraVectorEnv


def paired_steps(num_envs, max_episode_steps, steps, action_scale, seed=4, **kw):
    """Yield ``(k, ra, rb, vec, ref)`` for ``steps`` seeded random-action steps of the
    compiled vector env ``vec`` and its Python loop ``ref`` (the same ``kw``), after
    checking that obs, reward, terminated and truncated of step ``k`` are equal bit for bit."""
    vec = KambaraVectorEnv(num_envs=num_envs, max_episode_steps=max_episode_steps, **kw)
    ref = KambaraVectorEnv(num_envs=num_envs, max_episode_steps=max_episode_steps,
                           compiled=False, **kw)
    assert vec.compiled and not ref.compiled
    vec.reset(seed=seed)
    ref.reset(seed=seed)
    rng = np.random.default_rng(1)
    for k in range(steps):
        a = rng.uniform(-action_scale, action_scale, (num_envs, 5)).astype(np.float32)
        ra, rb = vec.step(a), ref.step(a)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        yield k, ra, rb, vec, ref
