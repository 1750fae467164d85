"""Record the compiled env step's results over a few seeded episodes into
``step_episodes.npz`` (the fixture of ``tests/test_step_fixture.py``).

Recorded with the compiled step of commit 0647d0d (main, before the fusion-floor work of
issue 10 section 2), so that the test holds the faster kernels to the results of the
code they replaced. Each step stores the observation, the reward, the filter's estimate,
the diagonal of its covariance (the whole covariance every ``FULL_EVERY`` steps), each
sample row's health code and NIS (the gate decisions), the counters and the step's NIS.

Run: ``OPENBLAS_NUM_THREADS=1 python tests/data/make_step_fixture.py``
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kambara_env.envs.env import KambaraEnv  # noqa: E402
from kambara_env.fusion.settings import LEGACY  # noqa: E402
from tests.data.suites import FAULTY_POSITIONING as FAULTY  # noqa: E402

EPISODES = {"thesis": ("StationKeeping", "thesis", 21),
            "positioning": ("Waypoint", "positioning", 22),
            "faulty": ("DepthHeading", FAULTY, 23)}
STEPS = 200
FULL_EVERY = 10


def record(task, sensors, seed: int) -> dict[str, np.ndarray]:
    env = KambaraEnv(task=task, sensors=sensors, estimator="kf", observation="filtered",
                     estimator_config=LEGACY)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    keys = ("obs", "reward", "x", "pdiag", "n", "scode", "snis", "counters", "nis")
    rows: dict[str, list] = {k: [] for k in keys}
    full = []
    for k in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-0.6, 0.6, 5).astype(np.float32))
        assert env._last_n is not None
        fs = env._fst1[0]  # the compiled step's fusion state (fails if it did not run)
        n = int(env._views.n_out[0])
        rows["obs"].append(obs)
        rows["reward"].append(reward)
        rows["x"].append(fs["x"].copy())
        rows["pdiag"].append(np.diag(fs["P"]).copy())
        if (k + 1) % FULL_EVERY == 0:
            full.append(fs["P"].copy())
        rows["n"].append(n)
        rows["scode"].append(fs["scode"][:n].copy())
        rows["snis"].append(fs["snis"][:n].copy())
        rows["counters"].append([info["counters"][c] for c in sorted(info["counters"])])
        rows["nis"].append(float(env._views.nis[0]))
        if terminated or truncated:
            break
    out = {k: np.array(rows[k]) for k in ("obs", "reward", "x", "pdiag", "n", "counters",
                                          "nis")}
    out["scode"] = np.concatenate(rows["scode"])
    out["snis"] = np.concatenate(rows["snis"])
    out["pfull"] = np.array(full)
    return out


def main() -> None:
    out = {}
    for name, (task, sensors, seed) in EPISODES.items():
        for key, value in record(task, sensors, seed).items():
            out[f"{name}/{key}"] = value
    path = Path(__file__).with_name("step_episodes.npz")
    np.savez_compressed(path, **out)
    print(f"{path}: {path.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
