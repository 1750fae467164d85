"""Benchmark of one KambaraEnv step next to Gymnasium's Pendulum-v1.

Prints, for ``gym.make("Kambara-StationKeeping-v0")`` (filtered observation, ``kf``
estimator, thesis suite: 16 samples per 0.05 s step) and ``gym.make("Pendulum-v1")``
under the same conditions (the registered wrappers, pre-sampled actions, reset on
done): steps per second, microseconds per step and their ratio; the same with
``action_space.sample()`` in the loop; the first-step latency (``import kambara_env``,
``make``, ``reset`` and the first ``step`` in a fresh interpreter: numba's on-disk cache
decides it, goal < 3 s); and where the step's time goes (the compiled step, the Python
around it, the wrappers) in microseconds per step, plus the Python reference path
(``use_compiled=False``) for comparison. Goal: Kambara <= 2.0x Pendulum's time.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/env_step.py
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import kambara_env  # noqa: E402, F401

ENV_ID = "Kambara-StationKeeping-v0"
N_ACTIONS = 4096


def steps_per_second(env, n: int, sample: bool, repeats: int = 3,
                     clock=time.perf_counter) -> float:
    """Best-of-``repeats`` steps/s over ``n`` steps, resetting on done; ``clock``
    ``time.process_time`` counts this process's CPU time only (robust to other load
    on a shared machine)."""
    rng = np.random.default_rng(0)
    space = env.action_space
    actions = rng.uniform(space.low, space.high, (N_ACTIONS,) + space.shape).astype(space.dtype)
    env.reset(seed=0)
    space.seed(0)
    best = 0.0
    for _ in range(repeats):
        start = clock()
        for k in range(n):
            action = space.sample() if sample else actions[k % N_ACTIONS]
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        best = max(best, n / (clock() - start))
    return best


FIRST_STEP = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import kambara_env
env = gym.make("Kambara-StationKeeping-v0")
env.reset(seed=0)
env.step(np.zeros(5, np.float32))
print(time.perf_counter() - t0)
"""


def first_step_seconds() -> float:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", FIRST_STEP], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def breakdown(n: int = 3000, clock=time.perf_counter) -> dict[str, float]:
    """Microseconds per step spent in the compiled step (its call included), in the
    Python around it (command check, random-number refill, filter bookkeeping, info) and
    in the wrappers, by timing wrappers on one env; ``clock=time.process_time``: CPU
    time of this process only."""
    env = gym.make(ENV_ID)
    inner = env.unwrapped
    totals: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t = clock()
            out = fn(*args, **kwargs)
            totals[name] = totals.get(name, 0.0) + clock() - t
            return out
        return wrapper

    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (N_ACTIONS, 5)).astype(np.float32)
    env.reset(seed=1)
    env.step(actions[0])  # binds the records (inner._views)
    inner._views.run = timed("kernel", inner._views.run)
    inner.step = timed("env.step", inner.step)
    for k in range(200):
        _, _, te, tr, _ = env.step(actions[k])
        if te or tr:
            env.reset()
    totals.clear()
    start = clock()
    for k in range(n):
        _, _, te, tr, _ = env.step(actions[k % N_ACTIONS])
        if te or tr:
            env.reset()
    total = clock() - start
    us = {k: v / n * 1e6 for k, v in totals.items()}
    return {"compiled step (plant, sensors, fusion, task, observation)": us["kernel"],
            "Python in KambaraEnv.step (check, refill, bookkeeping, info)":
                us["env.step"] - us["kernel"],
            "wrappers and resets": total / n * 1e6 - us["env.step"],
            "total": total / n * 1e6}


def python_overhead(n: int = 5000) -> float:
    """CPU microseconds per step of the unwrapped env with the compiled step replaced by
    a no-op: the Python around the kernel (the numbers it returns are meaningless)."""
    from kambara_env.envs.env import KambaraEnv

    env = KambaraEnv(task="StationKeeping", observation="filtered")
    actions = np.random.default_rng(0).uniform(-1, 1, (N_ACTIONS, 5)).astype(np.float32)
    env.reset(seed=0)
    env.step(actions[0])
    env._views._kernel = lambda *args: None
    start = time.process_time()
    for k in range(n):
        env.step(actions[k % N_ACTIONS])
    return (time.process_time() - start) / n * 1e6


def main() -> int:
    kambara = gym.make(ENV_ID)
    pendulum = gym.make("Pendulum-v1")
    print(f"{ENV_ID} (observation={kambara.unwrapped.settings['observation']}, "
          f"estimator={kambara.unwrapped.estimator.kind}, sensors=thesis) vs Pendulum-v1, "
          "both through gym.make")
    for sample, clock in ((False, time.perf_counter), (True, time.perf_counter),
                          (False, time.process_time)):
        label = "action_space.sample()" if sample else "pre-sampled actions"
        if clock is time.process_time:
            label = "pre-sampled, CPU time"
        k = steps_per_second(kambara, 5000, sample, clock=clock)
        p = steps_per_second(pendulum, 20000, sample, clock=clock)
        print(f"  {label:22s}: Kambara {k:9.0f} steps/s ({1e6 / k:7.1f} us)   "
              f"Pendulum {p:9.0f} steps/s ({1e6 / p:6.1f} us)   "
              f"Kambara/Pendulum time {p / k:5.2f}x (goal <= 2.0x)")
    python_path = gym.make(ENV_ID)
    python_path.unwrapped.estimator.use_compiled = False
    k = steps_per_second(python_path, 500, False, repeats=2)
    print(f"  Python predict/update path (use_compiled=False): {k:9.0f} steps/s "
          f"({1e6 / k:7.1f} us)")
    print("first step in a fresh interpreter (import kambara_env + make + reset + step): "
          f"{first_step_seconds():.2f} s (goal < 3 s)")
    print(f"Python around a no-op compiled step (unwrapped, CPU): {python_overhead():.1f} us")
    for label, clock in (("wall clock", time.perf_counter), ("CPU", time.process_time)):
        print(f"breakdown of one step [us], {label}:")
        for name, us in breakdown(clock=clock).items():
            print(f"  {name:50s} {us:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
