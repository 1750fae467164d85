"""The compiled step of :class:`~kambara_env.envs.vector_env.KambaraVectorEnv`: N vehicles in one
call, each through the single env's own kernels on its rows of stacked arrays.

Per vehicle ``i`` (rows ``[i]`` of every array), :func:`vector_step_kernel` runs exactly
what :meth:`KambaraEnv.step <kambara_env.envs.env.KambaraEnv.step>` runs: the thruster target
and lag kernels (plant and filter), :func:`~kambara_env.vehicle.dynamics.integrate_nodes_kernel`,
the sensor suite's :func:`~kambara_env.sensors._kernels.suite_kernel` on the vehicle's
packed buffers and random-number rows, the ``kf`` fusion
:func:`~kambara_env.fusion.kernels.fuse_kernel` on its packed tables, then the task
(update, reward, success; :data:`TASK_SK`, :data:`TASK_DH`, :data:`TASK_WP`), the
termination test, the task observation and the estimate info, with the arithmetic of
:mod:`kambara_env.envs.tasks` and :mod:`kambara_env.envs.observation`. The random-number rows are
refilled beforehand, per vehicle, from its own Generator (only the rows that run short),
so every vehicle draws exactly the numbers its single env draws.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.angles import wrap_angle
from kambara_env.envs.observation import task_observation_kernel
from kambara_env.fusion.kernels import fuse_kernel
from kambara_env.sensors._kernels import suite_kernel
from kambara_env.vehicle.dynamics import integrate_nodes_kernel
from kambara_env.vehicle.thrusters import thrust_lag_kernel, thrust_target_kernel

TASK_SK, TASK_DH, TASK_WP = 0, 1, 2
"""Task codes: StationKeeping, DepthHeading, Waypoint."""
OBS_TRUTH, OBS_FILTERED, OBS_FILTERED_STD = 0, 1, 2
# status codes per vehicle
V_OK, V_STATE_NONFINITE, V_SUITE_OVERFLOW, V_FUSE = 0, 1, 2, 3

_SK_TOL_PSI = math.radians(10.0)
_DH_TOL_PSI = math.radians(5.0)


@numba.njit(cache=True, inline="always")
def _action_cost(cmd, n_clip):
    total = 0.0
    for j in range(cmd.shape[0]):
        c = cmd[j]
        if n_clip:
            if c > 1.0:
                c = 1.0
            elif c < -1.0:
                c = -1.0
        total += c * c
    return 0.02 * (total / cmd.shape[0])


@numba.njit(cache=True, inline="always")
def _dist(s, wx, wy, wz):
    e = np.empty(3)
    e[0] = s[0] - wx
    e[1] = s[2] - wy
    e[2] = s[4] - wz
    return math.sqrt(np.dot(e, e))


@numba.njit(cache=True)
def vector_step_kernel(active, actions, t, dt, h, state, consts, th_p, th_f, tgt_p, tgt_f,
                       thr_par_p, thr_par_f, decay_p, decay_f, nodes, derivs, work,
                       sF, sI, normals, unif, noise, out_sensor, out_t, out_value, out_valid,
                       n_out, n_clip, fx, fP, fF, fI, code, task, tpar, wps, nwp, widx,
                       wlast, wpos, wdone, max_depth, att_lim, obs_kind, obs, reward,
                       terminated, within, est_x, est_std, est_err, two):
    """One control step of every vehicle with ``active[i]`` (see the module docstring).

    ``thr_par_*`` (N, 5, 6): forward_max, reverse_max, deadband, scale, stuck, stuck_value
    per thruster; ``tpar`` (N, 4): SK x, y, z, heading / DH depth, heading, x, y.
    ``code[i]`` receives ``V_OK``, ``V_STATE_NONFINITE``, ``V_SUITE_OVERFLOW`` or
    ``V_FUSE`` (then ``fI``'s ``out`` row holds nothing useful and ``n_out[i]`` the
    fusion's error code); the caller raises as the single env would. ``two`` = 2.0,
    passed at run time so that ``math.pow(v, two)`` stays a libm ``pow`` call (Python's
    ``v ** 2``), which LLVM would otherwise turn into ``v * v`` (not always equal).
    """
    nveh = actions.shape[0]
    empty = np.zeros(0)
    for i in range(nveh):
        if not active[i]:
            continue
        cmd = actions[i]
        pp, pf = thr_par_p[i], thr_par_f[i]
        n_clip[i] = thrust_target_kernel(cmd, pp[0], pp[1], pp[2], pp[3], pp[4] != 0.0,
                                         pp[5], tgt_p[i])
        thrust_target_kernel(cmd, pf[0], pf[1], pf[2], pf[3], pf[4] != 0.0, pf[5], tgt_f[i])
        thrust_lag_kernel(th_p[i], tgt_p[i], decay_p[i])
        thrust_lag_kernel(th_f[i], tgt_f[i], decay_f[i])
        s = state[i]
        integrate_nodes_kernel(s, th_p[i], consts[i], h, nodes[i], derivs[i], work[i])
        finite = True
        for j in range(s.shape[0]):
            if not math.isfinite(s[j]):
                finite = False
        if not finite:
            code[i] = V_STATE_NONFINITE
            continue
        s[10] = wrap_angle(s[10])
        n = suite_kernel(t[i], dt, nodes[i], derivs[i], th_p[i], sF[i], sI[i], normals[i],
                         unif[i], noise[i], out_sensor[i], out_t[i], out_value[i],
                         out_valid[i])
        if n < 0:
            code[i] = V_SUITE_OVERFLOW
            continue
        n_out[i] = n
        fc = fuse_kernel(t[i], dt, th_f[i], n, out_sensor[i], out_t[i], out_value[i],
                         out_valid[i], fx[i], fP[i], empty, fF[i], fI[i])
        if fc != 0:
            code[i] = V_FUSE
            n_out[i] = fc
            continue
        code[i] = V_OK
        t[i] += dt
        # ---- task: update, reward, success (tasks.py) ----------------------------------
        kind = task[i]
        tp = tpar[i]
        cost = _action_cost(cmd, n_clip[i])
        done = False
        if kind == TASK_SK:
            e_psi = wrap_angle(tp[3] - s[10])
            d = _dist(s, tp[0], tp[1], tp[2])
            r = (0.6 * math.exp(-math.pow(d / 0.5, two))
                 + 0.4 * math.exp(-math.pow(e_psi / 0.35, two)) - cost)
            within[i] = d < 0.25 and abs(e_psi) < _SK_TOL_PSI
            rx, ry, rz, rpsi, horiz = tp[0], tp[1], tp[2], tp[3], True
        elif kind == TASK_DH:
            tp[2], tp[3] = s[0], s[2]
            e_z = tp[0] - s[4]
            e_psi = wrap_angle(tp[1] - s[10])
            rates = math.pow(s[7], two) + math.pow(s[9], two) + math.pow(s[11], two)
            r = (0.6 * math.exp(-math.pow(e_z / 0.3, two))
                 + 0.4 * math.exp(-math.pow(e_psi / 0.35, two)) - 0.01 * rates - cost)
            within[i] = abs(tp[0] - s[4]) < 0.1 and abs(wrap_angle(tp[1] - s[10])) < _DH_TOL_PSI
            rx, ry, rz, rpsi, horiz = tp[2], tp[3], tp[0], tp[1], False
        else:
            wpos[i, 0], wpos[i, 1], wpos[i, 2] = s[0], s[2], s[4]
            k = widx[i]
            w = wps[i, k]
            if math.isnan(wlast[i]):
                wlast[i] = _dist(s, w[0], w[1], w[2])
            d = _dist(s, w[0], w[1], w[2])
            r = (wlast[i] - d) - cost
            if d < 0.5:
                r += 5.0
                k += 1
                if k >= nwp[i]:
                    k = nwp[i] - 1
                    wdone[i] = True
                widx[i] = k
                w = wps[i, k]
                d = _dist(s, w[0], w[1], w[2])
            wlast[i] = d
            done = wdone[i]
            within[i] = _dist(s, w[0], w[1], w[2]) < 0.5
            rx, ry, rz = w[0], w[1], w[2]
            rpsi = math.atan2(w[1] - wpos[i, 1], w[0] - wpos[i, 0])
            horiz = True
        reward[i] = r
        terminated[i] = (s[4] < 0.0 or s[4] > max_depth or abs(s[6]) > att_lim
                         or abs(s[8]) > att_lim or done)
        # ---- observation and estimate info (observation.py) ----------------------------
        ref = np.empty(3)
        ref[0], ref[1], ref[2] = rx, ry, rz
        x, P = fx[i], fP[i]
        for j in range(12):
            est_x[i, j] = x[j]
            dj = P[j, j]
            est_std[i, j] = math.sqrt(0.0 if dj < 0.0 else dj)
            est_err[i, j] = x[j] - s[j]
        est_err[i, 10] = wrap_angle(est_err[i, 10])
        if obs_kind == OBS_TRUTH:
            task_observation_kernel(s, ref, rpsi, horiz, empty, obs[i])
        elif obs_kind == OBS_FILTERED:
            task_observation_kernel(x, ref, rpsi, horiz, empty, obs[i])
        else:
            task_observation_kernel(x, ref, rpsi, horiz, est_std[i], obs[i])


@numba.njit(cache=True)
def refill_mask(pos, n_normals, n_unif, need_n, need_u, out):
    """out[i] = vehicle i needs new normals (bit 1) / uniforms (bit 2) before its step."""
    for i in range(pos.shape[0]):
        f = 0
        if pos[i, 0] + need_n > n_normals:
            f |= 1
        if pos[i, 1] + need_u > n_unif:
            f |= 2
        out[i] = f
