"""Record the compiled fusion's inputs and results over a few episodes into
``fusion_episodes.npz`` (the fixture of ``tests/test_fusion_fixture.py``).

The fixture was first recorded with the fusion of commit 4ed3f1f (dense Joseph updates,
before the Cholesky-column kernel); it was re-recorded when the filter's model changed
(the accelerometer's lever-arm terms and the USBL's latency in H, issue 11 section 3).
Re-running this script records the current code.
Each step stores what :meth:`StateEstimator.fuse_compiled` received (the valid and
invalid sample rows of the step, the thrust the filter believes) and what it left in the
filter (x, the diagonal of P every step, the whole P every ``FULL_EVERY`` steps, the
gate, reset and update counters, the NIS sum), so the test replays the fusion alone,
independent of the plant and sensor simulation.

Run: ``OPENBLAS_NUM_THREADS=1 python tests/data/make_fusion_fixture.py``
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kambara_env.envs.env import KambaraEnv  # noqa: E402
from kambara_env.fusion.settings import LEGACY  # noqa: E402
from tests.data.suites import FAULTY_POSITIONING as FAULTY  # noqa: E402

EPISODES = {"thesis": ("thesis", 11), "positioning": ("positioning", 12),
            "motionpak": ("motionpak", 13), "faulty": (FAULTY, 14)}
STEPS = 240
FULL_EVERY = 12


def record(sensors, seed: int) -> dict[str, np.ndarray]:
    env = KambaraEnv(sensors=sensors, estimator="kf", estimator_config=LEGACY)
    # the env's Python step, whose fusion is StateEstimator.fuse_compiled (the one
    # compiled step of step_kernel.py runs the same fusion but not through it)
    env._compiled_why = "recording the fusion fixture"
    env.reset(seed=seed)
    est = env.estimator
    p0 = est.filter.P.copy()
    rng = np.random.default_rng(seed)
    rows: dict[str, list] = {k: [] for k in ("t", "thrust", "n", "idx", "times", "values",
                                            "valid", "x", "pdiag", "counts", "nis_sum")}
    full = []
    inner = est.fuse_compiled

    def spy(t, dt, thrust, n, sensor_idx, times, values, valid, held=None):
        rows["t"].append(t)
        rows["thrust"].append(np.array(thrust))
        rows["n"].append(n)
        rows["idx"].append(np.array(sensor_idx[:n]))
        rows["times"].append(np.array(times[:n]))
        rows["values"].append(np.array(values[:n]))
        rows["valid"].append(np.array(valid[:n]))
        done = inner(t, dt, thrust, n, sensor_idx, times, values, valid, held)
        assert done, "the compiled path must run for the fixture"
        f = est.filter
        rows["x"].append(f.x.copy())
        rows["pdiag"].append(np.diag(f.P).copy())
        if len(rows["x"]) % FULL_EVERY == 0:
            full.append(f.P.copy())
        rows["counts"].append([f.n_steps, f.n_gated, f.n_resets, est.n_updates, est.nis_dof])
        rows["nis_sum"].append(est.nis_sum)
        return done

    est.fuse_compiled = spy
    for _ in range(STEPS):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-0.6, 0.6, 5).astype(np.float32))
        if terminated or truncated:
            break
    ns = np.array(rows["n"])
    cat = {k: np.concatenate(rows[k]) for k in ("idx", "times", "values", "valid")}
    return {"x0": est.filter._x_initial, "P0": p0, "dt": np.float64(env.dt),
            "t": np.array(rows["t"]),
            "thrust": np.array(rows["thrust"]), "n": ns, **cat, "x": np.array(rows["x"]),
            "pdiag": np.array(rows["pdiag"]), "pfull": np.array(full),
            "counts": np.array(rows["counts"], np.int64), "nis_sum": np.array(rows["nis_sum"])}


def main() -> None:
    out = {}
    for name, (sensors, seed) in EPISODES.items():
        for key, value in record(sensors, seed).items():
            out[f"{name}/{key}"] = value
    path = Path(__file__).with_name("fusion_episodes.npz")
    np.savez_compressed(path, **out)
    print(f"{path}: {path.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
