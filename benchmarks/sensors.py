"""Benchmark of the sensor suite next to the dynamics, in one run.

Prints samples per second and microseconds per 20 Hz control step for the thesis suite
at its default rates (depth 200 Hz, accelerometer 100 Hz, TCM2 20 Hz: 16 samples per
step) through the fast array API (``step_arrays``) and the record API (``step``), and the
dynamics: the compiled ``rk4_kernel`` with 2 substeps per step (plus the node
derivatives the suite needs) against the plain-Python RK4 of ``_reference.py``.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sensors.py
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _reference import python_rk4  # noqa: E402

from kambara_env.sensors import SensorSuite  # noqa: E402
from kambara_env.vehicle.dynamics import integrate_nodes_kernel, rk4_kernel  # noqa: E402
from kambara_env.vehicle.params import VehicleParams  # noqa: E402

DT, K = 0.05, 2
C = VehicleParams().kernel_constants()


def per_call(fn, n):
    fn(min(n, 100))  # warm-up / compile
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t) / n)
    return best


def make_steps(n):
    s = np.zeros(12)
    s[4] = 1.0
    work = np.empty((5, 12))
    steps = []
    for i in range(n):
        u = np.array([1.0, 3.0, 1.0, 1.0, 1.0]) if i < n // 2 else np.array([4.0, 1, 0, 0, 0])
        nodes, derivs = np.empty((K + 1, 12)), np.empty((K + 1, 12))
        integrate_nodes_kernel(s, u, C, DT / K, nodes, derivs, work)
        steps.append((nodes, derivs, u))
    return steps


def main():
    steps = make_steps(64)
    suite = SensorSuite("thesis")
    rng = np.random.default_rng(0)
    state = {"i": 0}

    def arrays(n):
        i0 = state["i"]
        for i in range(i0, i0 + n):
            nodes, derivs, u = steps[i & 63]
            suite.step_arrays(i * DT, DT, nodes, derivs, u, rng)
        state["i"] = i0 + n

    def records(n):
        i0 = state["i"]
        for i in range(i0, i0 + n):
            nodes, derivs, u = steps[i & 63]
            suite.step(i * DT, DT, nodes, derivs, u, rng)
        state["i"] = i0 + n

    work = np.empty((5, 12))
    s_n = steps[0][0][0].copy()
    u_n = steps[0][2]
    node_s, node_d = np.empty((K + 1, 12)), np.empty((K + 1, 12))

    def dyn(n):
        for _ in range(n):
            for _ in range(K):
                rk4_kernel(s_n, u_n, C, DT / K, work)
            s_n[:] = steps[0][0][0]

    def dyn_nodes(n):
        for _ in range(n):
            integrate_nodes_kernel(s_n, u_n, C, DT / K, node_s, node_d, work)
            s_n[:] = steps[0][0][0]

    s_py, u_py, c_py = steps[0][0][0].tolist(), u_n.tolist(), C.tolist()

    def dyn_py(n):
        for _ in range(n):
            s = s_py
            for _ in range(K):
                s = python_rk4(s, u_py, c_py, DT / K)

    per_step = sum(int(round(sen.rate_hz * DT)) for sen in suite.sensors)
    t_arr = per_call(arrays, 20000)
    t_rec = per_call(records, 5000)
    t_dyn = per_call(dyn, 20000)
    t_dyn_nodes = per_call(dyn_nodes, 20000)
    t_py = per_call(dyn_py, 2000)
    us = 1e6
    print(f"thesis suite: {', '.join(f'{s.name} {s.rate_hz:g} Hz' for s in suite.sensors)}; "
          f"{per_step} samples per {DT * 1000:g} ms step")
    print(f"  step_arrays (fast API) : {t_arr * us:8.2f} us/step  "
          f"{per_step / t_arr / 1e6:7.2f} M samples/s")
    print(f"  step (records)         : {t_rec * us:8.2f} us/step  "
          f"{per_step / t_rec / 1e6:7.2f} M samples/s")
    print(f"dynamics per step ({K} RK4 substeps):")
    print(f"  rk4_kernel, {K} calls  : {t_dyn * us:8.2f} us/step")
    print(f"  integrate_nodes_kernel : {t_dyn_nodes * us:8.2f} us/step (RK4 + node derivs, 1 call)")
    print(f"  plain-Python RK4       : {t_py * us:8.2f} us/step")
    print("ratios:")
    print(f"  step_arrays / rk4_kernel        : {t_arr / t_dyn:6.2f}")
    print(f"  step_arrays / integrate_nodes_kernel  : {t_arr / t_dyn_nodes:6.2f}")
    print(f"  step (records) / step_arrays    : {t_rec / t_arr:6.2f}")
    print(f"  plain-Python RK4 / rk4_kernel   : {t_py / t_dyn:6.2f}")


if __name__ == "__main__":
    main()
