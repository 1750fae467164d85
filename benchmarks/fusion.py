"""Benchmark of one control step's ``kf`` fusion (thesis suite: 11 predicts, 16 updates,
16 states) against a plain numpy dense implementation of the same step, same run.

Prints microseconds per step for
(a) :func:`kambara_env.fusion.kernels.fuse_kernel` called from a numba loop (what the
    env's compiled step pays), Joseph form (the filter's default) and simple form;
(b) :meth:`CompiledFusion.fuse` from Python (kernel plus the counters' bookkeeping);
(c) the numpy baseline: the same predicts and updates with dense products
    (F P F' + Q, K = P H' S^-1, Joseph form) on the same tables;
and the ratios (c)/(a). The step's samples and the filter's state are those of a
seeded thesis-suite episode after 60 steps.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/fusion.py
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._capture import capture  # noqa: E402
from benchmarks._timing import median_per_call, per_call_seconds  # noqa: E402
from kambara_env.fusion.compiled import FLAG_JOSEPH  # noqa: E402
from kambara_env.fusion.kernels import fuse_kernel  # noqa: E402
from kambara_env.vehicle.dynamics import rotation_matrix  # noqa: E402

WARM_STEPS = 60


def captured_inputs():
    """(env, the step's fusion arguments, x and P before it): the compiled env step's
    samples as :func:`~kambara_env.fusion.kernels.fuse_kernel` received them."""
    cap = capture(WARM_STEPS)
    v, n = cap.vehicles[0], cap.n
    args = (cap.t, cap.dt, v["thrust_f"].copy(), n, v["out_sensor"][:n].copy(),
            v["out_t"][:n].copy(), v["out_value"][:n].copy(),
            v["out_valid"][:n].view(bool).copy())
    fb = cap.before_fstates[0]
    return cap.env, {"args": args, "x": fb["x"].copy(), "P": fb["P"].copy(),
                     "tables": cap.tables, "fstates": cap.fstates}


@numba.njit(cache=True)
def _kernel_loop(tab, st, x0, P0, t, dt, thrust, n, idx, times, values, valid, held, reps):
    code = 0
    for _ in range(reps):
        st[0].x[:] = x0
        st[0].P[:, :] = P0
        code |= fuse_kernel(tab, st, 0, t, dt, thrust, n, idx, times, values, valid, held)
    return code


def numpy_step(est, fusion, x, P, args):
    """The same step with dense numpy products (Joseph form); returns (x, P)."""
    t, dt, thrust, n, idx, times, values, valid = args
    tab = fusion.tables[0]
    eye = np.eye(len(x))

    def predict(x, P, h):
        k = int(round(h / fusion.delta))
        F, Q = tab["ftab"][k], tab["qtab"][k]
        rot = rotation_matrix(x[6], x[8], x[10])
        acc = np.array([rot[q, 0] * (thrust[0] + thrust[1]) - rot[q, 2] * thrust[2:].sum()
                        for q in range(3)])
        x = F @ x + tab["gb0"][k] @ thrust + tab["gd"][k] @ (acc * tab["consts"][0])
        return x, F @ P @ F.T + Q

    for r in range(n):
        if not valid[r]:
            continue
        if times[r] > t + 1e-12:
            x, P = predict(x, P, times[r] - t)
            t = times[r]
        i = int(idx[r])
        m = int(tab["dims"][i])
        H, R = tab["hbase"][i, :m], tab["rbase"][i, :m, :m]
        y = values[r, :m] - tab["fbias"][i, :m] - H @ x
        PHt = P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T
        x = x + K @ y
        A = eye - K @ H
        P = A @ P @ A.T + K @ R @ K.T
    return predict(x, P, t + dt - t)


def main():
    env, seen = captured_inputs()
    est = env.estimator
    fusion = est._fusion[1]
    args = seen["args"]
    t, dt, thrust, n, idx, times, values, valid = args
    n_pred = len({round(float(s), 9) for s, ok in zip(times, valid) if ok and s > t + 1e-12}) + 1
    print(f"one control step: {int(valid.sum())} updates, {n_pred} predicts, "
          f"{est.n} states (thesis suite)")
    tab, st = seen["tables"], seen["fstates"]  # the env's own records (gates, flags set)
    held = np.zeros(0)
    x0, P0 = seen["x"], seen["P"]
    reps = 2000
    res = {}
    cpu = {}
    for joseph in (1, 0):
        st["flags"][0, FLAG_JOSEPH] = joseph
        for clock, into in ((time.perf_counter, res), (time.process_time, cpu)):
            into[joseph] = median_per_call(
                lambda r: _kernel_loop(tab, st, x0, P0, t, dt, thrust, n, idx, times, values,
                                       valid, held, r), reps, clock=clock) * 1e6
    st["flags"][0, FLAG_JOSEPH] = 1
    f = est.filter

    def python_call():
        f.x[:], f.P[:] = x0, P0
        fusion.fuse(est, t, thrust, n, idx, times, values, valid)

    py = per_call_seconds(python_call, 500) * 1e6
    base = per_call_seconds(lambda: numpy_step(est, fusion, x0, P0, args), 200) * 1e6
    print(f"(a) fuse_kernel in a numba loop, Joseph form : {res[1]:8.2f} us/step "
          f"(CPU {cpu[1]:.2f}; median of 7)")
    print(f"(a) fuse_kernel in a numba loop, simple form : {res[0]:8.2f} us/step "
          f"(CPU {cpu[0]:.2f}; median of 7)")
    print(f"(b) CompiledFusion.fuse from Python          : {py:8.2f} us/step")
    print(f"(c) numpy dense baseline (Joseph)            : {base:8.2f} us/step")
    print(f"ratio (c)/(a) Joseph: {base / res[1]:.0f}x, simple: {base / res[0]:.0f}x; "
          f"(b)/(a) Python call overhead: {py - res[1]:.2f} us")


if __name__ == "__main__":
    main()
