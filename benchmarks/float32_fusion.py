"""What a float32 vector mode would give: the kf fusion on float32 records, same samples.

Issue 10 asks for an optional float32 vector mode (>= 500,000 env-steps/s). Numba compiles
the same fusion kernels for records whose float fields are float32 (no second copy of
the code), so this measures that mode before building it: a compiled vector env (float64,
the real step) runs ``--steps`` control steps of ``--n`` vehicles; after each step, the
samples its sensors produced and the thrust its filters saw are fused again, by the same
:func:`~kambara_env.fusion.kernels.fuse_kernel`, into a float64 copy of the fusion states
(which must stay bit for bit the env's own, a check of the set-up) and into a float32
copy (tables and states cast field by field). Printed: the float32 filters' drift against
float64 (estimate error in units of the float64 standard deviation, relative standard
deviation and covariance errors, the smallest covariance eigenvalue and the largest
asymmetry, how many per-sample gate codes differ) and, on the last step's inputs, the
CPU time per vehicle-step of both fusions (best of ``--repeats``), as a ratio in the same
run. The health monitor's isolation mask is the float64 step's for both.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/float32_fusion.py [--n 64] [--steps 600]
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from kambara_env.envs.vector_env import KambaraVectorEnv  # noqa: E402
from kambara_env.fusion.kernels import fuse_kernel  # noqa: E402


def as_float32(dtype: np.dtype) -> np.dtype:
    """``dtype`` with every float64 field (scalar or array) float32, the rest as is."""
    return np.dtype([(name, np.float32 if dtype[name].base == np.float64 else dtype[name].base,
                      dtype[name].shape) for name in dtype.names], align=True)


@numba.njit
def fuse_all(tables, states, t0, dt, thrust, n_out, sensor, times, values, valid, empty):
    """:func:`fuse_kernel` of every vehicle on its step's samples; the number that failed."""
    bad = 0
    for i in range(states.shape[0]):
        if fuse_kernel(tables, states, i, t0[i], dt, thrust[i], n_out[i], sensor[i], times[i],
                       values[i], valid[i], empty) != 0:
            bad += 1
    return bad


def step_inputs(rec, t0, dt):
    """fuse_all's arguments after a step of the env (its records ``rec``)."""
    c = np.ascontiguousarray
    return (t0, dt, c(rec["thrust_f"]), c(rec["n_out"]), c(rec["out_sensor"]), c(rec["out_t"]),
            c(rec["out_value"]), c(rec["out_valid"]).view(np.bool_), np.zeros(0))


def drift(rows, s32, worst):
    """Update ``worst`` with the float32 copy's errors against the env's float64 filters."""
    x64, p64 = rows.fstate["x"], rows.fstate["P"]
    x32, p32 = s32["x"].astype(np.float64), s32["P"].astype(np.float64)
    std64 = np.sqrt(np.einsum("vii->vi", p64))
    std32 = np.sqrt(np.einsum("vii->vi", p32))
    worst["x/std"] = max(worst["x/std"], float(np.max(np.abs(x32 - x64) / std64)))
    worst["std rel"] = max(worst["std rel"], float(np.max(np.abs(std32 - std64) / std64)))
    worst["P rel"] = max(worst["P rel"], float(np.max(np.abs(p32 - p64)) / np.max(np.abs(p64))))
    worst["min eig P32"] = min(worst["min eig P32"], float(np.linalg.eigvalsh(p32).min()))
    worst["asym P32"] = max(worst["asym P32"], float(np.max(np.abs(p32 - p32.transpose(0, 2, 1)))))


def cpu_per_call(tables, states, inputs, repeats):
    """Best-of-``repeats`` CPU seconds of one fuse_all, each from the same saved states."""
    saved, best = states.copy(), np.inf
    for _ in range(repeats):
        states[:] = saved
        start = time.process_time()
        fuse_all(tables, states, *inputs)
        best = min(best, time.process_time() - start)
    return best


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    vec = KambaraVectorEnv(num_envs=args.n, max_episode_steps=args.steps + 1,
                           task="StationKeeping", num_threads=1)
    rng = np.random.default_rng(1)
    space = vec.action_space
    actions = 0.1 * rng.uniform(space.low, space.high, (args.steps,) + space.shape)
    vec.reset(seed=0)
    rows, dt = vec._rows, vec.envs[0].dt
    t64, t32 = rows.tables, rows.tables.astype(as_float32(rows.tables.dtype))
    s64, s32 = rows.fstate.copy(), rows.fstate.astype(as_float32(rows.fstate.dtype))
    worst = {"x/std": 0.0, "std rel": 0.0, "P rel": 0.0, "min eig P32": np.inf, "asym P32": 0.0}
    differ = samples = 0
    for k in range(args.steps):
        t0 = rows.rec["t"].copy()
        _, _, terminated, truncated, _ = vec.step(actions[k])
        if terminated.any() or truncated.any():
            raise RuntimeError(f"a vehicle's episode ended at step {k + 1}: use fewer steps")
        inputs = step_inputs(rows.rec, t0, dt)
        s64["iso"] = s32["iso"] = rows.fstate["iso"]
        if fuse_all(t64, s64, *inputs) or fuse_all(t32, s32, *inputs):
            raise RuntimeError(f"a fusion failed at step {k + 1}")
        if not np.array_equal(s64["x"], rows.fstate["x"]):
            raise RuntimeError("the float64 copy left the env's filters: the set-up is wrong")
        drift(rows, s32, worst)
        for i, n in enumerate(rows.rec["n_out"].tolist()):
            differ += int(np.sum(s32["scode"][i, :n] != rows.fstate["scode"][i, :n]))
            samples += n
    print(f"float32 fusion against float64, N = {args.n}, {args.steps} steps: "
          + ", ".join(f"{k} {v:.2e}" for k, v in worst.items())
          + f"; gate codes differ in {differ} of {samples} samples")
    c64 = cpu_per_call(t64, s64, inputs, args.repeats)
    c32 = cpu_per_call(t32, s32, inputs, args.repeats)
    per = 1e6 / args.n
    print(f"fusion CPU per vehicle-step: float64 {c64 * per:.2f} us, float32 {c32 * per:.2f} us; "
          f"float32/float64 speed {c64 / c32:.2f}x (best of {args.repeats}, load "
          f"{os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
