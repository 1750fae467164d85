"""The readable Python step of :class:`~kambara_env.envs.env.KambaraEnv`.

It runs where the compiled step (:mod:`kambara_env.envs.step_kernel`) does not apply
(``ekf``/``ukf`` run their own compiled fusion call in it, ``complementary`` and user
estimators their Python ``predict``/``update``, the ``sensors`` observation, off-grid
sensor rates) and with ``env.estimator.use_compiled = False``: the reference the tests
compare the compiled step with. The same order as the compiled one: thrusters, RK4 of
the plant, the sensor suite, fusion and the health monitor, the task, the outputs
(:mod:`kambara_env.envs.step_info`).
"""

from __future__ import annotations

import math

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.envs import step_info
from kambara_env.envs.step_kernel import next_step_time
from kambara_env.fusion.hosted import fuse_step
from kambara_env.sensors._kernels import K_DROPOUTS, K_INVALID, K_SPIKES
from kambara_env.vehicle.dynamics import PSI, STATE_NAMES, integrate_nodes_kernel
from kambara_env.vehicle.thrusters import check_command


def step(env, action):
    """One control step of ``env`` with ``action``: ``(obs, reward, terminated, False,
    info)``, as :meth:`KambaraEnv.step <kambara_env.envs.env.KambaraEnv.step>`."""
    command = check_command(action, "action")
    n_clip = env.plant_thrusters.set_checked_command(command, env.t)
    env.filter_thrusters.set_checked_command(command, env.t)
    if n_clip:
        env.counters["clipped_actions"] += n_clip
    integrate(env)
    n = env.suite.step_arrays(env.t, env.dt, env._nodes, env._derivs,
                              env.plant_thrusters.thrust, env.np_random)
    fuse(env, n)
    env.t = next_step_time(env.t, env.dt)
    env.n_steps += 1
    env.task.advance_schedule(env.t)
    env.task.update(env.state)
    applied = np.clip(command, -1.0, 1.0) if n_clip else command
    reward = float(env.task.reward(env.state, applied))
    terminated = env._terminated() or env.task.done_success
    env._note_terminated(terminated)
    if env._rows is not None:  # this step bypassed the records: bring them up to date
        env._rows.load(env._row)
    env._render_step()
    return step_info.observation(env), reward, terminated, False, step_info.python_info(env)


def integrate(env) -> None:
    """RK4 over the control period with the thrust held (the lag is advanced once per
    control step), so the node derivatives the sensors interpolate are continuous."""
    s = env.state
    thrust = env.plant_thrusters.advance(env.dt)
    env._filter_thrust[0] = env.filter_thrusters.advance(env.dt)
    if env.hydro_plant is None:
        integrate_nodes_kernel(s, thrust, env._c, env.h, env._nodes, env._derivs, env._work)
    else:
        env.hydro_plant.integrate_nodes(s, thrust, env.h, env._nodes, env._derivs, env._work)
        env.hydro_plant.advance_current(env.dt, env._plant_rng)
    if not math.isfinite(s.sum()) and not np.all(np.isfinite(s)):
        raise ValueError(f"the plant state became non-finite at t = {env.t:.3f} s: "
                         f"{dict(zip(STATE_NAMES, s.tolist()))}")
    s[PSI] = wrap_angle(s[PSI])


def fuse(env, n: int) -> None:
    """Fuse every valid sample at its own time: predict to it, update, and finally
    predict to the end of the control step (``kf``: one compiled kernel,
    :meth:`StateEstimator.fuse_compiled`, where the sensor clocks share a grid)."""
    suite, est = env.suite, env.estimator
    idx, times = suite.out_sensor[:n], suite.out_t[:n]
    values, valid = suite.out_value[:n], suite.out_valid[:n]
    env._last_samples = None  # copied from the suite's rows on demand
    env._last_n = n
    counters = env.counters
    counters["sensor_samples"] += n
    resets_before, gated_before = est.n_resets, est.n_gated
    thrust = env._filter_thrust[0]
    t_filter, hold = env.t, env.settings["observation"] == "sensors"
    if not est.fuse_compiled(t_filter, env.dt, thrust, n, suite.out_sensor, suite.out_t,
                             suite.out_value, suite.out_valid,
                             env._held if hold else None, env.health):
        names = ([s.name for s in suite.sensors], [s.dim for s in suite.sensors])
        fuse_step(est, env.n_steps + 1, t_filter, env.dt, thrust, n, idx, times, values,
                  valid, *names, env._held if hold else None,
                  env._sensor_slices if hold else None, env.health)
    counters["gated_updates"] += est.n_gated - gated_before
    counters["divergence_resets"] += est.n_resets - resets_before
    env._nis = est.step_nis()
    # the suite's raw counter rows (suite.counters builds dicts): dropouts, spikes,
    # invalid (TCM2 field out of range)
    rows = suite._counters.tolist()
    counters["dropouts"] = sum(row[K_DROPOUTS] for row in rows)
    counters["spikes"] = sum(row[K_SPIKES] for row in rows)
    counters["invalid_compass"] = sum(rows[i][K_INVALID]
                                      for i, s in enumerate(suite.sensors) if s.TYPE == "tcm2")
