"""Time one Kalman predict+update for n=12 states, m=7 measurements, l=5 inputs.

(a) estimators.KalmanFilter (validated Python API over the compiled kernels),
(b) the raw kernels estimators.kernels.kf_predict/kf_update called from Python,
(b') the same kernels called from inside a numba loop (what an env step pays),
(b'') the same with the sparse structure of the Kambara model (F from integrator pairs),
(c) a plain numpy reference implementation (Joseph form),
(d) filterpy.kalman.KalmanFilter (dev/bench dependency only).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/filters.py``
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402

from estimators import KalmanFilter, kernels  # noqa: E402

N_STATES, N_MEAS, N_INPUTS = 12, 7, 5


def make_problem(seed=0):
    rng = np.random.default_rng(seed)
    n, l, m = N_STATES, N_MEAS, N_INPUTS
    F = np.eye(n) + 0.01 * rng.standard_normal((n, n))
    F /= max(1.0, 1.01 * np.max(np.abs(np.linalg.eigvals(F))))
    B = 0.05 * rng.standard_normal((n, m))
    H = rng.standard_normal((l, n))
    D = 0.1 * rng.standard_normal((l, m))
    Q = 0.01 * np.eye(n)
    R = np.diag(rng.uniform(0.1, 1.5, l))
    us = rng.standard_normal((64, m))
    zs = rng.standard_normal((64, l))
    return F, B, H, D, Q, R, us, zs


def thesis_structured_problem():
    """Sparse F, H, B, D like the Kambara model (integrator pairs, 7 measurements)."""
    import scipy.linalg

    n, l, m = N_STATES, N_MEAS, N_INPUTS
    A = np.zeros((n, n))
    for i in range(0, n, 2):
        A[i, i + 1] = 1.0
    A[1, 1] = A[3, 3] = A[5, 5] = -10.0 / 110.0
    A[7, 6], A[7, 7] = -110 * 9.81 * 0.15 / 9.9294, -10 / 9.9294
    A[9, 8], A[9, 9] = -110 * 9.81 * 0.15 / 10.4955, -10 / 10.4955
    A[11, 11] = -10 / 26.1265
    Bc = np.zeros((n, m))
    Bc[1, 0:2] = 1 / 110
    Bc[5, 2:5] = -1 / 110
    Bc[7, 2:4] = [0.03, -0.03]
    Bc[11, 0:2] = [0.02, -0.02]
    H = np.zeros((l, n))
    H[0:3] = A[[1, 3, 5]]
    H[3, 6] = H[4, 8] = H[5, 10] = H[6, 4] = 1.0
    D = np.zeros((l, m))
    D[0:3] = Bc[[1, 3, 5]]
    E = scipy.linalg.expm(np.block([[A, Bc], [np.zeros((m, n + m))]]) * 0.05)
    F, B = E[:n, :n], E[:n, n:]
    F[np.abs(F) < 1e-14] = 0.0
    return F, B, H, D


def numpy_reference(F, B, H, D, Q, R):
    x, P, I = np.zeros(F.shape[0]), np.eye(F.shape[0]), np.eye(F.shape[0])

    def step(u, z):
        nonlocal x, P
        x = F @ x + B @ u
        P = F @ P @ F.T + Q
        y = z - H @ x - D @ u
        PHt = P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T
        x = x + K @ y
        IKH = I - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        P = 0.5 * (P + P.T)

    return step


@numba.njit(cache=True)
def _kernel_loop(x, P, F, B, us, GQGt, zs, H, D, R, y, S, K, work, reps):
    acc = 0.0
    for k in range(reps):
        u = us[k % us.shape[0]]
        kernels.kf_predict(x, P, F, B, u, GQGt, work)
        nis, _ = kernels.kf_update(x, P, zs[k % zs.shape[0]], H, D, u, R, y, S, K, work,
                                   np.inf, True, True)
        acc += nis
    return acc


def timeit(fn, reps, repeat=5):
    fn(10)  # warm up
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(reps)
        best = min(best, (time.perf_counter() - t0) / reps)
    return best * 1e6


def main():
    F, B, H, D, Q, R, us, zs = make_problem()
    n, l, m = N_STATES, N_MEAS, N_INPUTS
    nu = len(us)
    reps = 20000

    kf = KalmanFilter(F, B, H, Q, R, np.zeros(n), np.eye(n), D=D)

    def run_api(r):
        for k in range(r):
            kf.predict(us[k % nu])
            kf.update(zs[k % nu], us[k % nu])

    x, P = np.zeros(n), np.eye(n)
    y, S, K, work = np.zeros(l), np.zeros((l, l)), np.zeros((n, l)), kernels.make_work(n, l)
    GQGt = Q.copy()
    kp, ku, inf = kernels.kf_predict, kernels.kf_update, np.inf

    def run_raw(r):
        for k in range(r):
            u = us[k % nu]
            kp(x, P, F, B, u, GQGt, work)
            ku(x, P, zs[k % nu], H, D, u, R, y, S, K, work, inf, True, True)

    x2, P2 = np.zeros(n), np.eye(n)

    def run_njit(r):
        _kernel_loop(x2, P2, F, B, us, GQGt, zs, H, D, R, y, S, K, work, r)

    Fs, Bs, Hs, Ds = thesis_structured_problem()
    x3, P3 = np.zeros(n), np.eye(n)

    def run_njit_sparse(r):
        _kernel_loop(x3, P3, Fs, Bs, us, GQGt, zs, Hs, Ds, R, y, S, K, work, r)

    step = numpy_reference(F, B, H, D, Q, R)

    def run_numpy(r):
        for k in range(r):
            step(us[k % nu], zs[k % nu])

    results = {}
    try:
        from filterpy.kalman import KalmanFilter as FPKalmanFilter

        fp = FPKalmanFilter(dim_x=n, dim_z=l, dim_u=m)
        fp.F, fp.B, fp.H, fp.Q, fp.R = F, B, H, Q, R
        fp.x, fp.P = np.zeros((n, 1)), np.eye(n)
        us_c = [u.reshape(-1, 1) for u in us]
        zs_c = [(z - D @ u).reshape(-1, 1) for z, u in zip(zs, us)]  # filterpy has no D

        def run_filterpy(r):
            for k in range(r):
                fp.predict(us_c[k % nu])
                fp.update(zs_c[k % nu])

        results["(d) filterpy.kalman.KalmanFilter"] = timeit(run_filterpy, reps // 4)
    except ImportError:
        print("filterpy not installed: skipping (d)")

    results["(a) estimators.KalmanFilter (Python API)"] = timeit(run_api, reps)
    results["(b) estimators.kernels from Python"] = timeit(run_raw, reps)
    results["(b') estimators.kernels inside numba loop"] = timeit(run_njit, reps * 5)
    results["(b'') same, thesis-structured sparse F, H"] = timeit(run_njit_sparse, reps * 5)
    results["(c) numpy reference (Joseph form)"] = timeit(run_numpy, reps // 2)

    ref = results.get("(d) filterpy.kalman.KalmanFilter")
    print(f"one predict+update (dense random F, H unless noted), n={n} states, "
          f"m={l} measurements, l={m} inputs "
          f"(numba {numba.__version__}, numpy {np.__version__}, OPENBLAS_NUM_THREADS="
          f"{os.environ['OPENBLAS_NUM_THREADS']})")
    for name in sorted(results, key=lambda k: k.replace("'", "~")):
        us_call = results[name]
        ratio = f"{ref / us_call:6.2f}x faster than filterpy" if ref else ""
        print(f"  {name:45s} {us_call:8.2f} us/call  {ratio}")


if __name__ == "__main__":
    main()
