"""Env-steps per second of KambaraVectorEnv next to CartPole-v1's vector env.

Prints, in one run: the compiled vector path at N = 1024 (StationKeeping, filtered, kf,
thesis suite; and the ideal suite), the Python-loop path at N = 64, and
``gym.make_vec("CartPole-v1", 64, vectorization_mode="vector_entry_point")``, all with
pre-sampled actions and NEXT_STEP autoreset, plus the ratios. The issue's goal
(>= 1,000,000 env-steps/s) is far off: see kambara_env/envs/vector_env.py's docstring.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/vector_env.py
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from kambara_env.envs.vector_env import KambaraVectorEnv  # noqa: E402


def env_steps_per_second(vec, n_steps: int, repeats: int = 3) -> float:
    space = vec.action_space
    rng = np.random.default_rng(0)
    if hasattr(space, "low"):
        actions = rng.uniform(space.low, space.high, (16,) + space.shape).astype(space.dtype)
    else:  # CartPole: MultiDiscrete
        actions = rng.integers(0, 2, (16,) + space.shape)
    vec.reset(seed=0)
    vec.step(actions[0])
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(n_steps):
            vec.step(actions[k % 16])
        best = max(best, n_steps * vec.num_envs / (time.perf_counter() - start))
    return best


def main() -> int:
    rows = []
    for label, kw, n, steps in (
        ("Kambara compiled, thesis suite, N=1024", dict(), 1024, 20),
        ("Kambara compiled, ideal suite,  N=1024", dict(sensors="ideal"), 1024, 20),
        ("Kambara Python loop, thesis,    N=64  ", dict(compiled=False), 64, 20),
    ):
        vec = KambaraVectorEnv(num_envs=n, max_episode_steps=600, task="StationKeeping", **kw)
        rows.append((label, env_steps_per_second(vec, steps), vec.compiled))
    cart = gym.make_vec("CartPole-v1", 64, vectorization_mode="vector_entry_point")
    rows.append(("CartPole-v1 vector_entry_point,  N=64  ", env_steps_per_second(cart, 2000),
                 True))
    cp = rows[-1][1]
    loop = rows[2][1]
    for label, sps, compiled in rows:
        print(f"  {label}: {sps:12.0f} env-steps/s  ({1e6 / sps:7.2f} us per env-step)  "
              f"CartPole/this {cp / sps:7.1f}x  this/Python-loop {sps / loop:5.1f}x"
              f"{'' if compiled else '  [python loop]'}")
    print(f"  goal 1,000,000 env-steps/s: compiled thesis path at {rows[0][1] / 1e6:.3f} of it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
