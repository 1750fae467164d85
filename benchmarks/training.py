"""Training throughput of the benchmark's learner types (issue 13), CPU time.

One process trains each shipped DepthHeading config (thesis suite) for ``--steps`` env
steps, as ``kambara train`` builds it (``agents.train._make_envs``/``_make_model``: the
config's ``n_envs`` DummyVecEnv, VecNormalize, frame stack), one torch and one BLAS
thread, no evaluation, and prints this process's CPU milliseconds per env step, split
into PPO's update (``model.train``) and the rest (rollouts: env steps and policy
forwards). RecurrentPPO is trained twice: with sb3-contrib's ``MlpLstmPolicy`` (the
baseline, measured in the same run) and with the segment-wise policy
(``agents.recurrent``) that ``kambara train`` uses; the ratio is printed. Goal: the
LSTM run's update >= 3x faster than the baseline's.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/training.py [--steps 8192]
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

CASES = (("ppo_depth_heading", "filtered", "PPO MLP"),
         ("ppo_depth_heading", "sensors", "PPO MLP"),
         ("ppo_frame_stack_depth_heading", "sensors", "PPO frame-stack 4"),
         ("recurrent_ppo_depth_heading", "sensors", "RecurrentPPO, stock MlpLstmPolicy"),
         ("recurrent_ppo_depth_heading", "sensors", "RecurrentPPO, segment-wise"))


def cpu_ms_per_step(name: str, observation: str, steps: int, stock_lstm: bool = False):
    """(total, update) CPU ms per env step of one training of ``steps`` env steps."""
    import torch

    from agents import train as agents_train
    from agents.config import load_train_config

    torch.set_num_threads(1)
    cfg = load_train_config(name, "Kambara-DepthHeading-v0")
    cfg["env_kwargs"] = {**cfg["env_kwargs"], "sensors": "thesis"}
    venv, _ = agents_train._make_envs(cfg, observation, False)
    model = (_stock_model(cfg, venv) if stock_lstm
             else agents_train._make_model(cfg, venv, None, False))
    model.learn(cfg["n_envs"] * cfg["n_steps"])      # warm-up: first-call costs
    update = [0.0]
    inner = model.train

    def timed_train():
        t = time.process_time()
        inner()
        update[0] += time.process_time() - t

    model.train = timed_train
    start, done = time.process_time(), model.num_timesteps
    model.learn(steps, reset_num_timesteps=False)
    n = model.num_timesteps - done
    venv.close()
    return 1e3 * (time.process_time() - start) / n, 1e3 * update[0] / n


def _stock_model(cfg: dict, venv):
    """The RecurrentPPO model of ``cfg`` with sb3-contrib's own MlpLstmPolicy."""
    from sb3_contrib import RecurrentPPO

    from agents.config import algo_hyperparameters, policy_kwargs

    return RecurrentPPO("MlpLstmPolicy", venv, seed=cfg["seed"], device="cpu", verbose=0,
                        policy_kwargs=policy_kwargs(cfg), **algo_hyperparameters(cfg))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8192)
    args = parser.parse_args()
    rows = []
    for name, obs, label in CASES:
        total, update = cpu_ms_per_step(name, obs, args.steps, "stock" in label)
        rows.append((label, obs, total, update))
        print(f"{label:36s} {obs:9s} {total:6.3f} ms/step CPU (update {update:6.3f}, "
              f"rest {total - update:6.3f}), {1e3 / total:6.0f} env steps/s", flush=True)
    stock, seg = rows[-2], rows[-1]
    print(f"segment-wise LSTM: update {stock[3] / seg[3]:.2f}x faster, whole training "
          f"{stock[2] / seg[2]:.2f}x (goal: update >= 3x)")


if __name__ == "__main__":
    main()
