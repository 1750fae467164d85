"""Env-steps per second of KambaraVectorEnv next to CartPole-v1's vector env.

Prints, in one run: the compiled vector path at N = 1024 (StationKeeping, filtered, kf,
thesis suite on 2 threads and on 1; the ideal suite), the Python-loop path at N = 64, and
``gym.make_vec("CartPole-v1", 64, vectorization_mode="vector_entry_point")``, all with
pre-sampled actions and NEXT_STEP autoreset, plus the ratios (the compiled path on 2
threads and on 1). Goal: >= 250,000 env-steps/s at N = 1024 on 2 cores, i.e. >= 0.15x
CartPole-v1's vector env at N = 64 in the same run.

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


def env_steps_per_second(vec, n_steps: int, repeats: int = 3,
                         clock=time.perf_counter) -> float:
    """Best-of-``repeats`` env-steps/s; ``clock=time.process_time``: per second of this
    process's CPU time, summed over its threads."""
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
        start = clock()
        for k in range(n_steps):
            vec.step(actions[k % 16])
        best = max(best, n_steps * vec.num_envs / (clock() - start))
    return best


def main() -> int:
    rows = []
    for label, kw, n, steps in (
        ("Kambara compiled, thesis, 2 threads, N=1024", dict(num_threads=2), 1024, 20),
        ("Kambara compiled, thesis, 1 thread,  N=1024", dict(num_threads=1), 1024, 20),
        ("Kambara compiled, ideal,  2 threads, N=1024", dict(num_threads=2, sensors="ideal"),
         1024, 20),
        ("Kambara Python loop, thesis,         N=64  ", dict(compiled=False), 64, 10),
    ):
        vec = KambaraVectorEnv(num_envs=n, max_episode_steps=600, task="StationKeeping", **kw)
        rows.append((label, env_steps_per_second(vec, steps), vec.compiled))
        if n == 1024:
            cpu = env_steps_per_second(vec, steps, clock=time.process_time)
            rows.append((label + " per CPU s", cpu, vec.compiled))
    cart = gym.make_vec("CartPole-v1", 64, vectorization_mode="vector_entry_point")
    rows.append(("CartPole-v1 vector_entry_point,      N=64  ",
                 env_steps_per_second(cart, 2000), True))
    cp, loop = rows[-1][1], rows[-2][1]
    for label, sps, compiled in rows:
        print(f"  {label}: {sps:10.0f} env-steps/s ({1e6 / sps:6.2f} us per env-step)  "
              f"this/CartPole {sps / cp:6.3f}x  this/Python-loop {sps / loop:6.1f}x"
              f"{'' if compiled else '  [python loop]'}")
    print(f"  goal: >= 250,000 env-steps/s and >= 0.15x CartPole at N = 1024 on 2 threads; "
          f"measured {rows[0][1]:.0f} ({rows[0][1] / cp:.3f}x); 'per CPU s' rows: per second "
          "of CPU time summed over the threads (other load on the machine not counted)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
