"""What a :class:`~kambara_env.envs.env.KambaraEnv` step returns besides the reward and
the flags: the observation of the Python path and the ``info`` dict of both paths.

The compiled step (:mod:`kambara_env.envs.step_kernel`) writes the estimate info (x, std,
error), the tolerance flag and the observation into the vehicle's record; the Python
path computes them here from the filter and the task. Either way :func:`info` builds the
dict from fresh arrays and Python scalars, so a dict a caller keeps is never changed by a
later step. The keys are the env docstring's *Info* section.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kambara_env.envs.observation import estimate_info_kernel, task_observation


def observation(env) -> np.ndarray:
    """The Python path's observation of the configured source (the compiled step writes
    the same into its record)."""
    source = env.settings["observation"]
    ref = env.task.reference()
    if source == "truth":
        return task_observation(env.state, ref)
    if source == "filtered":
        return task_observation(env.estimator.filter.x, ref)  # the first 12 states
    if source == "filtered_uncertainty":
        return task_observation(env.estimator.filter.x, ref, env.estimator.std)
    obs = np.concatenate([env._held, env.task.target_vector()])
    return np.clip(obs, env._sensor_low, env._sensor_high).astype(np.float32)


def info(env, estimate: tuple, within: bool) -> dict[str, Any]:
    """The info dict of ``env`` after a step or a reset: ``estimate`` the fresh (x, std,
    error) arrays, ``within`` the task's tolerance flag; the NIS of the accepted updates
    from ``env._nis``, the rest from the env, its health monitor and its thrusters."""
    nis_sum, dof = env._nis
    nis_all, all_dof = env.health.step_nis()
    return {
        "state": env.state.copy(),
        "estimate": estimate[0],
        "estimate_std": estimate[1],
        "estimation_error": estimate[2],
        "nis": nis_sum if dof else math.nan,
        "nis_dof": dof,
        "nis_all": nis_all if all_dof else math.nan,
        "nis_all_dof": all_dof,
        "health": env.health.info(),
        "thrust": env.plant_thrusters.thrust.copy(),
        "time": env.t,
        "within_tolerance": bool(within),
        "counters": dict(env.counters),
    }


def python_info(env) -> dict[str, Any]:
    """:func:`info` with the estimate info and the tolerance computed from the filter
    and the task (the Python path, and every reset)."""
    f = env.estimator.filter
    return info(env, estimate_info_kernel(f.x, f.P, env.state),
                env.task.within_tolerance(env.state))


def compiled_info(env) -> dict[str, Any]:
    """:func:`info` with the estimate info and the tolerance the compiled step wrote
    into the env's record (copies of its views)."""
    v = env._views
    return info(env, (v.est_x.copy(), v.est_std.copy(), v.est_err.copy()), v.within.item())
