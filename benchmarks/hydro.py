"""The hydrodynamic plant against the thesis plant, measured in the same run.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/hydro.py``. Prints the cost of one
derivative and one RK4 step of each plant; of one env step (DepthHeading, thesis
sensors, kf, filtered) with ``plant="thesis"`` and ``plant="hydrodynamic"`` (Gauss-Markov
current), both on the compiled step, and the hydrodynamic plant's Python path beside
them; and of one vehicle-step of the compiled vector env (N = 256, one thread) on each
plant. Goal (issue 12): hydrodynamic env step <= 1.3x the thesis env step. The env and
vector rows count this process's CPU time (``time.process_time``), which other load on a
shared machine does not inflate.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import per_call_seconds  # noqa: E402

from kambara_env.envs.env import KambaraEnv  # noqa: E402
from kambara_env.envs.vector_env import KambaraVectorEnv  # noqa: E402
from kambara_env.vehicle.dynamics import derivative_kernel, rk4_kernel  # noqa: E402
from kambara_env.vehicle.hydro import (  # noqa: E402
    hydro_constants,
    hydro_derivative_kernel,
    hydro_rk4_kernel,
)
from kambara_env.vehicle.hydro_plant import load_hydro  # noqa: E402
from kambara_env.vehicle.params import VehicleParams  # noqa: E402

CURRENT = {"model": "gauss_markov", "speed": 0.2, "speed_std": 0.05, "direction_deg": 45.0,
           "direction_std_deg": 10.0, "time_constant": 60.0}


def _row(label, t, base):
    print(f"  {label:<34}: {t * 1e6:8.2f} us  {t / base:5.2f}x")


def kernels() -> None:
    params = VehicleParams.thesis()
    c = params.kernel_constants()
    k = hydro_constants(params, load_hydro(None))
    s = np.array([0, 0.3, 0, -0.1, 1.0, 0.05, 0.2, 0.1, -0.15, 0.0, 0.5, 0.2])
    u = np.array([3.0, 1.0, 2.0, -1.0, 0.5])
    vc = np.array([0.1, 0.2, 0.0])
    out, work = np.empty(12), np.empty((5, 12))
    buf = s.copy()
    t_d = per_call_seconds(lambda: derivative_kernel(s, u, c, out), 200_000)
    t_h = per_call_seconds(lambda: hydro_derivative_kernel(s, u, k, vc, out), 200_000)
    buf[:] = s
    t_rk = per_call_seconds(lambda: rk4_kernel(buf, u, c, 0.025, work), 100_000)
    buf[:] = s
    t_hrk = per_call_seconds(lambda: hydro_rk4_kernel(buf, u, k, vc, 0.025, work), 100_000)
    print("derivative (ratio to the thesis derivative)")
    _row("thesis derivative_kernel", t_d, t_d)
    _row("hydro_derivative_kernel", t_h, t_d)
    print("RK4 step (ratio to the thesis RK4 step)")
    _row("thesis rk4_kernel", t_rk, t_rk)
    _row("hydro_rk4_kernel", t_hrk, t_rk)


def env_stepper(plant: str, python: bool = False, **kwargs):
    env = KambaraEnv(task="DepthHeading", observation="filtered", plant=plant, **kwargs)
    if python:
        env._compiled_why = "benchmark: the Python path"
    env.reset(seed=0)
    action = np.full(5, 0.1, np.float32)
    state = {"n": 0, "done": False}

    def step():
        state["n"] += 1
        if state["n"] % 500 == 0 or state["done"]:
            env.reset(seed=state["n"])
        state["done"] = env.step(action)[2]

    return step


def vector_stepper(plant: str, n: int = 256, **kwargs):
    vec = KambaraVectorEnv(num_envs=n, num_threads=1, max_episode_steps=500,
                           task="DepthHeading", observation="filtered", plant=plant,
                           compiled=True, **kwargs)
    vec.reset(seed=0)
    actions = np.full((n, 5), 0.1)
    return lambda: vec.step(actions)


def alternate(steppers, n: int, rounds: int = 7) -> list[float]:
    """Best of ``rounds`` per stepper, the steppers taking turns so that all see the same
    machine load."""
    best = [float("inf")] * len(steppers)
    for _ in range(rounds):
        for j, fn in enumerate(steppers):
            best[j] = min(best[j], per_call_seconds(fn, n, repeats=1, clock=time.process_time))
    return best


def main() -> None:
    kernels()
    t_thesis, t_hydro, t_python = alternate(
        [env_stepper("thesis"), env_stepper("hydrodynamic", current=CURRENT),
         env_stepper("hydrodynamic", python=True, current=CURRENT)], 1_000)
    print("env step, DepthHeading, thesis sensors, kf (goal: hydrodynamic <= 1.3x)")
    _row("plant='thesis'", t_thesis, t_thesis)
    _row("plant='hydrodynamic' (GM current)", t_hydro, t_thesis)
    _row("the same on the Python path", t_python, t_thesis)
    n = 256
    v_thesis, v_hydro = alternate([vector_stepper("thesis", n),
                                   vector_stepper("hydrodynamic", n, current=CURRENT)], 20)
    print(f"compiled vector env, N = {n}, 1 thread, per vehicle-step")
    _row("plant='thesis'", v_thesis / n, v_thesis / n)
    _row("plant='hydrodynamic' (GM current)", v_hydro / n, v_thesis / n)


if __name__ == "__main__":
    main()
