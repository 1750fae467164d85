"""One env step with the ``ekf`` and ``ukf`` estimators against the ``kf``, in the same run.

For each sensor suite (``thesis``: 16 samples per 0.05 s step, ``positioning``: 22),
``gym.make("Kambara-DepthHeading-v0", estimator=kind, sensors=suite)`` steps with
pre-sampled actions (reset on done). The three estimators' envs alternate in each of
five rounds; each round times ``N_STEPS`` steps of each in this process's CPU time
(``time.process_time``: other load on the shared cores does not count); the median round
gives the microseconds per step and the ratio to the ``kf``'s. Issue 11 section 4's goals:
``ekf`` <= 3x and ``ukf`` <= 6x the ``kf``'s step. All three run inside the env's one
compiled step (``path``: ``step``; ``python`` where ``_compiled_why`` is set). Also
printed: the load average, the Python reference path of the nonlinear filters
(``use_compiled = False``, 10 steps after 5 of warm-up), and the compiled fusion kernel's
share of the step (:meth:`StateEstimator.fuse_compiled` timed alone).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/estimators_speed.py [--quick]
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import copy  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import kambara_env  # noqa: E402, F401

ENV_ID = "Kambara-DepthHeading-v0"
KINDS = ("kf", "ekf", "ukf")
ROUNDS = 5


def make(kind: str, sensors: str, compiled: bool = True):
    env = gym.make(ENV_ID, estimator=kind, sensors=sensors)
    env.unwrapped.estimator.use_compiled = compiled
    env.reset(seed=0)
    return env


def time_steps(env, actions) -> float:
    """CPU seconds per step over the actions (reset on done)."""
    start = time.process_time()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return (time.process_time() - start) / len(actions)


def fusion_seconds(env, n: int) -> float:
    """CPU seconds per call of the estimator's compiled fusion on the env's last step's
    samples (on a copy, so the env is untouched)."""
    u = env.unwrapped
    est, suite = copy.deepcopy(u.estimator), u.suite
    k = u._last_n
    args = (u.t, u.dt, u._filter_thrust[0], k, suite.out_sensor, suite.out_t,
            suite.out_value, suite.out_valid)
    if not est.fuse_compiled(*args):
        return float("nan")
    start = time.process_time()
    for _ in range(n):
        est.fuse_compiled(*args)
    return (time.process_time() - start) / n


def run(sensors: str, n_steps: int) -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (n_steps, 5)).astype(np.float32)
    envs = {k: make(k, sensors) for k in KINDS}
    for env in envs.values():  # warm-up: JIT caches, first-step costs
        time_steps(env, actions[:20])
    rounds = {k: [] for k in KINDS}
    for _ in range(ROUNDS):
        for k in KINDS:
            rounds[k].append(time_steps(envs[k], actions))
    med = {k: statistics.median(v) for k, v in rounds.items()}
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\nsensors = {sensors!r}: {n_steps} steps per round, median of {ROUNDS} rounds "
          f"(load average {load})")
    print(f"{'estimator':>10} {'us/step':>9} {'x kf':>6} {'goal':>6} {'fusion us':>10} "
          f"{'path':>7}")
    goals = {"kf": 1.0, "ekf": 3.0, "ukf": 6.0}
    for k in KINDS:
        ratio = med[k] / med["kf"]
        fuse = fusion_seconds(envs[k], 200) * 1e6
        path = "python" if envs[k].unwrapped._compiled_why else "step"
        print(f"{k:>10} {med[k] * 1e6:9.1f} {ratio:6.2f} {goals[k]:6.1f} {fuse:10.1f} "
              f"{path:>7}")
    for k in ("ekf", "ukf"):
        py = make(k, sensors, compiled=False)
        time_steps(py, actions[:5])  # warm-up: the reference's first calls compile too
        t = time_steps(py, actions[5:15])
        print(f"{k:>10} Python reference path: {t * 1e3:.2f} ms/step "
              f"({t / med[k]:.0f}x the compiled step)")


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    for suite in ("thesis", "positioning"):
        run(suite, 100 if quick else 400)
