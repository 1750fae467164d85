"""RK4 steps per second: the compiled kernel and the public API vs plain Python.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/dynamics.py``. Ratios are against a
plain-Python RK4 of the same equations measured in the same run.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import per_call_seconds  # noqa: E402

from kambara_env.dynamics import rk4_kernel, rk4_step  # noqa: E402
from kambara_env.params import VehicleParams  # noqa: E402


def python_derivative(s, u, c):
    m, ixx, iyy, izz, l1, l2, l3, l4, l5, l6, mux, muy, muz, mup, mut, mus, g = c
    sf, cf = math.sin(s[6]), math.cos(s[6])
    st, ct = math.sin(s[8]), math.cos(s[8])
    sp, cp = math.sin(s[10]), math.cos(s[10])
    fwd, up = u[0] + u[1], u[2] + u[3] + u[4]
    return [
        s[1], (fwd * ct * cp - up * (sf * sp + st * cf * cp) - mux * s[1]) / m,
        s[3], (fwd * ct * sp - up * (st * cf * sp - sf * cp) - muy * s[3]) / m,
        s[5], (-fwd * st - up * ct * cf - muz * s[5]) / m,
        s[7], ((u[2] - u[3]) * l1 - m * g * l6 * sf * ct - mup * s[7]) / ixx,
        s[9], ((u[2] + u[3]) * l3 - u[4] * l4 - fwd * l5 - m * g * l6 * cf * st - mut * s[9]) / iyy,
        s[11], ((u[0] - u[1]) * l2 - mus * s[11]) / izz,
    ]


def python_rk4(s, u, c, h):
    k1 = python_derivative(s, u, c)
    k2 = python_derivative([a + 0.5 * h * b for a, b in zip(s, k1)], u, c)
    k3 = python_derivative([a + 0.5 * h * b for a, b in zip(s, k2)], u, c)
    k4 = python_derivative([a + h * b for a, b in zip(s, k3)], u, c)
    return [a + h / 6 * (p + 2 * q + 2 * r + w) for a, p, q, r, w in zip(s, k1, k2, k3, k4)]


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
