"""RK4 steps per second: the compiled kernel and the public API vs plain Python.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/dynamics.py``. Ratios are against a
plain-Python RK4 of the same equations measured in the same run.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _reference import python_rk4  # noqa: E402
from _timing import per_call_seconds  # noqa: E402

from kambara_env.vehicle.dynamics import rk4_kernel, rk4_step  # noqa: E402
from kambara_env.vehicle.params import VehicleParams  # noqa: E402


def main() -> None:
    params = VehicleParams.thesis()
    c = params.kernel_constants()
    s = np.array([0, 0.3, 0, -0.1, 1.0, 0.05, 0.2, 0.1, -0.15, 0.0, 0.5, 0.2])
    u = np.array([3.0, 1.0, 2.0, -1.0, 0.5])
    work = np.empty((5, 12))
    s_list, u_list, c_list = list(s), list(u), list(c)

    # Same arithmetic, so the same answer: a check that the benchmark compares like with like.
    ref = python_rk4(s_list, u_list, c_list, 0.025)
    buf = s.copy()
    rk4_kernel(buf, u, c, 0.025, work)
    assert np.allclose(buf, ref, atol=1e-14)

    t_py = per_call_seconds(lambda: python_rk4(s_list, u_list, c_list, 0.025), 20_000)
    t_kernel = per_call_seconds(lambda: rk4_kernel(buf, u, c, 0.025, work), 200_000)
    t_api = per_call_seconds(lambda: rk4_step(s, u, params, 0.025), 50_000)
    print("RK4 step of the ground-frame model (one substep)")
    print(f"  plain Python reference : {1 / t_py:12,.0f} steps/s  {t_py * 1e6:8.2f} us  1.00x")
    print(f"  rk4_kernel (numba)     : {1 / t_kernel:12,.0f} steps/s  {t_kernel * 1e6:8.2f} us"
          f"  {t_py / t_kernel:5.1f}x")
    print(f"  rk4_step (validating)  : {1 / t_api:12,.0f} steps/s  {t_api * 1e6:8.2f} us"
          f"  {t_py / t_api:5.1f}x")


if __name__ == "__main__":
    main()
