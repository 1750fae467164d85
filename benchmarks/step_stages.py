"""Where the compiled env step's time goes: each stage of
:func:`kambara_env.envs.step_kernel.vehicle_step` timed alone, in a compiled loop, on the
inputs of one captured step (thesis suite, ``kf``, StationKeeping, after 60 seeded
steps; :mod:`benchmarks._capture`), next to the whole step on the same inputs.

Stages: the thrusters (targets and lag, plant and filter), RK4 over the control period
with the sensors' nodes, the sensor suite, the ``kf`` fusion (11 predicts, 16 updates),
the health monitor, and the task, observation and counters. Each loop restores what its
stage changes (the plant state, the suite's state and read positions, the filter's x,
P and isolation mask) so every repetition does the same work; the restores alone are
timed too and subtracted. Medians of 7 repeats, wall clock and this process's CPU time
(``time.process_time``: other load on a shared machine not counted).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/step_stages.py

With ``--perf STAGE REPS`` it runs stage STAGE (1-6 as listed, 7 the whole step) REPS
times after writing the numba functions' names for perf (:mod:`benchmarks._perf_map`),
to profile inside it:

    perf record -o /tmp/fuse.data .venv/bin/python benchmarks/step_stages.py --perf 4 300000
    perf report -i /tmp/fuse.data --no-children --sort symbol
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
from benchmarks._timing import median_per_call  # noqa: E402
from kambara_env.envs import step_kernel as SKN  # noqa: E402
from kambara_env.fusion.health import health_update  # noqa: E402
from kambara_env.fusion.kernels import fuse_kernel  # noqa: E402
from kambara_env.fusion.records import O_RESETS  # noqa: E402
from kambara_env.sensors._kernels import suite_kernel  # noqa: E402
from kambara_env.vehicle.dynamics import integrate_nodes_kernel  # noqa: E402


@numba.njit(cache=True)
def _restore(vehicles, before, fstates, fbefore, what):
    """Put back what a stage changes: bit 1 the plant and thrusters, 2 the suite's state,
    4 the filter's x, P and isolation mask."""
    v, b = vehicles[0], before[0]
    if what & 1:
        v.t = b.t
        v.state[:] = b.state
        v.thrust_p[:] = b.thrust_p
        v.target_p[:] = b.target_p
        v.thrust_f[:] = b.thrust_f
        v.target_f[:] = b.target_f
    if what & 2:
        v.sF[:] = b.sF
        v.sI[:] = b.sI
    if what & 4:
        f, fb = fstates[0], fbefore[0]
        f.x[:] = fb.x
        f.P[:, :] = fb.P
        f.iso[:] = fb.iso


@numba.njit(cache=True)
def _stage(which, reps, vehicles, before, fstates, fbefore, setup, tables, htables,
           hstates, hydro, cmd, t):
    """``reps`` repetitions of stage ``which`` (0 restores only, 1 thrusters, 2 RK4, 3
    suite, 4 fusion, 5 health, 6 task and outputs, 7 the whole vehicle_step)."""
    c, v, fs = setup[0], vehicles[0], fstates[0]
    valid = v.out_valid.view(np.bool_)
    empty = np.zeros(0)
    ref = np.zeros(3)
    what = (0, 0, 1, 2, 4, 0, 0, 7)[which] if which > 0 else 7
    code = 0
    for _ in range(reps):
        _restore(vehicles, before, fstates, fbefore, what)
        if which == 1:
            code += SKN._thrusters(v, cmd)
        elif which == 2:
            integrate_nodes_kernel(v.state, v.thrust_p, v.consts, c.h, v.nodes, v.derivs,
                                   v.work)
        elif which == 3:
            code += suite_kernel(t, c.dt, v.nodes, v.derivs, v.thrust_p, v.sF, v.sI,
                                 v.normals, v.unif, v.noise, v.out_sensor, v.out_t,
                                 v.out_value, valid)
        elif which == 4:
            code += fuse_kernel(tables, fstates, 0, t, c.dt, v.thrust_f, v.n_out,
                                v.out_sensor, v.out_t, v.out_value, valid, empty)
        elif which == 5:
            health_update(htables[0], hstates[0], v.n_out, v.out_sensor, v.out_value,
                          fs.snis, fs.scode, fs.out[O_RESETS], fs.P, fs.iso)
        elif which == 6:
            heading, horizontal, done = SKN._task(v, c, cmd, ref)
            v.terminated = SKN.out_of_bounds(v.state, c.max_depth, c.attitude_limit) or done
            SKN._outputs(v, fs, c, ref, heading, horizontal, empty)
            SKN._counters(v, fs, c, 0)
        elif which == 7:
            SKN.vehicle_step(vehicles, 0, setup, tables, fstates, htables, hstates, hydro,
                             cmd, empty)
            code += v.code
    return code


STAGES = ("thrusters (targets, lag)", "RK4 nodes over the period", "sensor suite",
          "kf fusion (fuse_kernel)", "health monitor (health_update)",
          "task, observation, counters")


def stage_times(cap, reps: int = 2000, clock=time.perf_counter) -> dict[str, float]:
    """Microseconds per call of each stage, the sum, and the whole step (restores
    subtracted)."""
    args = (cap.vehicles, cap.before_vehicles, cap.fstates, cap.before_fstates, cap.setup,
            cap.tables, cap.htables, cap.hstates, cap.hydro, cap.command, cap.t)

    def per(which, what_restore):
        us = median_per_call(lambda r: _stage(which, r, *args), reps, clock=clock) * 1e6
        return us - restore[what_restore]

    restore = {}
    for what in (0, 1, 2, 4, 7):
        restore[what] = median_per_call(
            lambda r, w=what: _restore_loop(r, w, *args[:4]), reps, clock=clock) * 1e6
    out = {}
    for which, name in enumerate(STAGES, start=1):
        out[name] = per(which, (0, 0, 1, 2, 4, 0, 0)[which])
    out["sum of the stages"] = sum(out.values())
    out["whole vehicle_step, same inputs"] = per(7, 7)
    return out


@numba.njit(cache=True)
def _restore_loop(reps, what, vehicles, before, fstates, fbefore):
    for _ in range(reps):
        _restore(vehicles, before, fstates, fbefore, what)


def profile(which: int, reps: int) -> int:
    """Stage ``which`` ``reps`` times, its functions named for perf; prints CPU us/call."""
    from benchmarks._perf_map import write_perf_map

    cap = capture()
    args = (cap.vehicles, cap.before_vehicles, cap.fstates, cap.before_fstates, cap.setup,
            cap.tables, cap.htables, cap.hstates, cap.hydro, cap.command, cap.t)
    _stage(which, 10, *args)  # loads every overload the loop calls
    print(f"perf map: {write_perf_map()} functions")
    start = time.process_time()
    _stage(which, reps, *args)
    print(f"stage {which}: {(time.process_time() - start) / reps * 1e6:.2f} us CPU per call")
    return 0


def main() -> int:
    if sys.argv[1:2] == ["--perf"]:
        return profile(int(sys.argv[2]), int(sys.argv[3]))
    cap = capture()
    print(f"one control step, thesis suite, kf: {cap.n} sensor samples "
          f"({int(cap.vehicles[0]['out_valid'][:cap.n].sum())} valid), "
          f"{cap.env.estimator.n} filter states; medians of 7 repeats [us per step]")
    wall = stage_times(cap)
    cpu = stage_times(cap, clock=time.process_time)
    print(f"  {'stage':40s} {'wall':>8s} {'CPU':>8s}")
    for name in wall:
        print(f"  {name:40s} {wall[name]:8.2f} {cpu[name]:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
