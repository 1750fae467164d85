"""The one compiled control step of the ``kf`` env: N vehicles, each a named record.

:class:`~kambara_env.envs.env.KambaraEnv` runs :func:`step_serial` with N = 1 and
:class:`~kambara_env.envs.vector_env.KambaraVectorEnv` runs :func:`step_parallel` with its N
vehicles split across threads (numba ``prange``); both call :func:`vehicle_step` on one
vehicle's record, so vehicle i of the vector env is bit for bit the single env with its
seed, whatever the number of threads. One step of one vehicle is, in order:

1. the thruster targets (plant and filter copies) and their first-order lag
   (:mod:`kambara_env.vehicle.thrusters`);
2. RK4 over the control period with the node states the sensors interpolate, on the
   thesis plant (:func:`~kambara_env.vehicle.dynamics.integrate_nodes_kernel`) or the
   hydrodynamic one (:func:`~kambara_env.vehicle.hydro.hydro_integrate_nodes_kernel` on
   the vehicle's :data:`~kambara_env.vehicle.hydro_plant.PLANT_DTYPE` record, then its
   Gauss-Markov current advanced by
   :func:`~kambara_env.vehicle.hydro_plant.advance_current_kernel`), the finiteness
   check, the heading wrapped;
3. the sensor suite (:func:`~kambara_env.sensors._kernels.suite_kernel`) on the
   vehicle's packed buffers and random-number rows (refilled beforehand, in Python,
   from the vehicle's own Generator, exactly where the single env refills them; so are
   the current's normals, from the plant's Generator);
4. the ``kf`` fusion (:func:`~kambara_env.fusion.kernels.fuse_kernel`) into the vehicle's
   row of the fusion states, with the tables all vehicles share
   (:mod:`kambara_env.fusion.records`), and the health monitor on its samples
   (:func:`~kambara_env.fusion.health_kernels.health_update`: the next step's isolation mask);
5. the target changes due (:mod:`kambara_env.envs.target_schedule`), the task score and
   the episode end (:mod:`kambara_env.envs.tasks`' compiled scores);
6. the observation, the estimate info and the counters.

The record layout is :func:`kambara_env.envs.step_buffers.vehicle_dtype`; the constants
shared by the vehicles are one :data:`SETUP_DTYPE` record, the filters' estimates and
covariances their rows of the fusion states, the hydrodynamic plants their rows of
``hydro`` (unused, zeros, on the thesis plant). A vehicle whose step fails
gets ``code`` != :data:`V_OK` (the caller raises the single env's error).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.angles import wrap_angle
from kambara_env.envs.observation import task_observation_kernel
from kambara_env.envs.target_schedule import advance_schedule
from kambara_env.envs.tasks import (
    action_cost,
    depth_heading_score,
    distance_to,
    out_of_bounds,
    station_keeping_score,
    waypoint_score,
)
from kambara_env.fusion.health_kernels import health_update
from kambara_env.fusion.kernels import fuse_kernel
from kambara_env.fusion.records import NIS_SUM, O_DOF, O_GATED, O_RESETS
from kambara_env.sensors._kernels import K_DROPOUTS, K_INVALID, K_SPIKES, N_COUNTERS, suite_kernel
from kambara_env.vehicle.dynamics import PSI, integrate_nodes_kernel
from kambara_env.vehicle.hydro import hydro_integrate_nodes_kernel
from kambara_env.vehicle.hydro_plant import advance_current_kernel
from kambara_env.vehicle.thrusters import thrust_lag_kernel, thrust_target_kernel

TASK_SK, TASK_DH, TASK_WP = 0, 1, 2
"""Task codes: StationKeeping, DepthHeading, Waypoint."""
PLANT_THESIS, PLANT_HYDRO = 0, 1
"""Plant codes: the thesis' ground-frame model, the hydrodynamic (Fossen-form) one."""
OBS_TRUTH, OBS_FILTERED, OBS_FILTERED_STD = 0, 1, 2
V_OK, V_STATE_NONFINITE, V_SUITE_OVERFLOW, V_FUSE = 0, 1, 2, 3
"""Per-vehicle status codes of a step."""

COUNTER_NAMES = ("clipped_actions", "dropouts", "spikes", "gated_updates",
                 "divergence_resets", "invalid_compass", "sensor_samples")
"""The env's ``info["counters"]``, in the order of the record's ``counters`` field."""
(CN_CLIPPED, CN_DROPOUTS, CN_SPIKES, CN_GATED, CN_RESETS, CN_COMPASS,
 CN_SAMPLES) = range(len(COUNTER_NAMES))

SETUP_DTYPE = np.dtype([
    ("dt", "f8"), ("h", "f8"), ("max_depth", "f8"), ("attitude_limit", "f8"),
    ("obs_kind", "i8"), ("task", "i8"),
    ("su_counters", "i8"),  # offset of the suite's counter rows in ``sI``
    ("n_sensors", "i8"),
    ("compass_mask", "i8"),  # bit i: sensor i is a TCM2 (its invalid samples count)
    ("plant", "i8"),  # PLANT_THESIS or PLANT_HYDRO
    ("current_gm", "i8"),  # 1: the hydrodynamic plant's current is Gauss-Markov
], align=True)
"""The constants every vehicle of one env shares."""


@numba.njit(cache=True)
def next_step_time(t, dt):
    """The clock after one more control step from ``t`` = k ``dt`` (k steps since the
    reset): (k + 1) ``dt``, one rounding from the exact time however long the episode.
    Adding ``dt`` at every step let the rounding grow as about k ulp(t) / 2, until the
    sample intervals left the fusion's time grid (tolerance 1e-6 grid steps) near
    100,000 steps."""
    return (math.floor(t / dt + 0.5) + 1.0) * dt


@numba.njit(cache=True)
def _thrusters(v, cmd):
    """Targets (at the step's start time, the failure windows) and lag of the plant's and
    the filter's thrusters; the number clipped."""
    pp, pf = v.par_p, v.par_f
    n_clip = thrust_target_kernel(cmd, v.t, pp[0], pp[1], pp[2], pp[3], pp[4] != 0.0, pp[5],
                                  pp[6], pp[7], v.target_p)
    thrust_target_kernel(cmd, v.t, pf[0], pf[1], pf[2], pf[3], pf[4] != 0.0, pf[5], pf[6],
                         pf[7], v.target_f)
    thrust_lag_kernel(v.thrust_p, v.target_p, v.decay_p)
    thrust_lag_kernel(v.thrust_f, v.target_f, v.decay_f)
    return n_clip


@numba.njit(cache=True)
def _plant_sensors_fusion(v, c, tables, fstates, hydro, i, empty):
    """Steps 2-4 of the module docstring; returns the status code."""
    s = v.state
    if c.plant == PLANT_HYDRO:
        k = hydro[i]  # its constants' fields are HydroConstants'
        hydro_integrate_nodes_kernel(s, v.thrust_p, k, k.velocity, c.h, v.nodes, v.derivs,
                                     v.work)
        if c.current_gm:
            advance_current_kernel(hydro, i, c.dt)
    else:
        integrate_nodes_kernel(s, v.thrust_p, v.consts, c.h, v.nodes, v.derivs, v.work)
    for j in range(s.shape[0]):
        if not math.isfinite(s[j]):
            return V_STATE_NONFINITE
    s[PSI] = wrap_angle(s[PSI])
    valid = v.out_valid.view(np.bool_)  # stored as uint8: records hold no bool arrays
    n = suite_kernel(v.t, c.dt, v.nodes, v.derivs, v.thrust_p, v.sF, v.sI, v.normals,
                     v.unif, v.noise, v.out_sensor, v.out_t, v.out_value, valid)
    if n < 0:
        return V_SUITE_OVERFLOW
    v.n_out = n
    fc = fuse_kernel(tables, fstates, i, v.t, c.dt, v.thrust_f, n, v.out_sensor, v.out_t,
                     v.out_value, valid, empty)
    if fc != 0:
        v.n_out = fc
        return V_FUSE
    return V_OK


@numba.njit(cache=True)
def _task(v, c, cmd, ref):
    """Step 5: the target changes due by the step's end, then reward, tolerance and
    success of the task on the true state; writes the reference position into ``ref``
    and returns (reference heading, horizontal, done)."""
    s, tp = v.state, v.tpar
    if v.sidx < v.nsched:  # the target changes due by now (envs.target_schedule)
        v.sidx = advance_schedule(v.sched, v.nsched, v.sidx, v.t, tp)
    cost = action_cost(cmd)
    if c.task == TASK_SK:
        v.reward, v.within = station_keeping_score(s, tp[0:3], tp[3], cost)
        ref[0], ref[1], ref[2] = tp[0], tp[1], tp[2]
        return tp[3], True, False
    if c.task == TASK_DH:
        tp[2], tp[3] = s[0], s[2]  # the reference follows the vehicle horizontally
        v.reward, v.within = depth_heading_score(s, tp[0], tp[1], cost)
        ref[0], ref[1], ref[2] = tp[2], tp[3], tp[0]
        return tp[1], False, False
    wps = v.wps[:v.nwp]
    v.wpos[0], v.wpos[1], v.wpos[2] = s[0], s[2], s[4]
    r, k, d, done, within = waypoint_score(s, wps, v.widx, v.wlast, cost)
    v.reward, v.widx, v.wlast, v.within = r, k, d, within
    if done:
        v.wdone = True
    w = wps[k]
    ref[0], ref[1], ref[2] = w[0], w[1], w[2]
    return math.atan2(w[1] - v.wpos[1], w[0] - v.wpos[0]), True, v.wdone


@numba.njit(cache=True)
def _outputs(v, fs, c, ref, heading, horizontal, empty):
    """Step 6: the estimate info (x, std, error with the heading wrapped) of the fusion
    state ``fs`` and the observation of the configured source."""
    x, P, s = fs.x, fs.P, v.state
    for j in range(v.est_x.shape[0]):
        v.est_x[j] = x[j]
        d = P[j, j]
        v.est_std[j] = math.sqrt(0.0 if d < 0.0 else d)
        v.est_err[j] = x[j] - s[j]
    v.est_err[PSI] = wrap_angle(v.est_err[PSI])
    if c.obs_kind == OBS_TRUTH:
        task_observation_kernel(s, ref, heading, horizontal, empty, v.obs)
    elif c.obs_kind == OBS_FILTERED:
        task_observation_kernel(x, ref, heading, horizontal, empty, v.obs)
    else:
        task_observation_kernel(x, ref, heading, horizontal, v.est_std, v.obs)


@numba.njit(cache=True)
def _counters(v, fs, c, n_clip):
    """The env's counters after a step: running sums of the step's clipped commands,
    samples, gated updates and resets; the suite's own running dropout, spike and
    (compass) invalid counts."""
    cn, out = v.counters, fs.out
    cn[CN_CLIPPED] += n_clip
    cn[CN_SAMPLES] += v.n_out
    cn[CN_GATED] += out[O_GATED]
    cn[CN_RESETS] += out[O_RESETS]
    drop = spikes = compass = 0
    for i in range(c.n_sensors):
        row = v.sI[c.su_counters + i * N_COUNTERS:]
        drop += row[K_DROPOUTS]
        spikes += row[K_SPIKES]
        if (c.compass_mask >> i) & 1:
            compass += row[K_INVALID]
    cn[CN_DROPOUTS], cn[CN_SPIKES], cn[CN_COMPASS] = drop, spikes, compass
    dof = out[O_DOF]
    v.nis_dof = dof
    v.nis = fs.nis[NIS_SUM] if dof > 0 else math.nan


@numba.njit(cache=True)
def vehicle_step(vehicles, i, setup, tables, fstates, htables, hstates, hydro, cmd, empty):
    """One control step of vehicle ``i`` (module docstring) with the command ``cmd`` (5,):
    its record ``vehicles[i]``, fusion state ``fstates[i]``, health state ``hstates[i]``
    and hydrodynamic plant ``hydro[i]``; ``setup[0]`` is the shared :data:`SETUP_DTYPE`
    record, ``tables`` the shared fusion tables and ``htables`` the shared health tables
    (one record each)."""
    c, v = setup[0], vehicles[i]
    n_clip = _thrusters(v, cmd)
    code = _plant_sensors_fusion(v, c, tables, fstates, hydro, i, empty)
    v.code = code
    if code != V_OK:
        return
    fs = fstates[i]
    health_update(htables[0], hstates[i], v.n_out, v.out_sensor, v.out_value, fs.snis,
                  fs.scode, fs.out[O_RESETS], fs.P, fs.iso)
    v.t = next_step_time(v.t, c.dt)
    ref = np.empty(3)
    heading, horizontal, done = _task(v, c, cmd, ref)
    v.terminated = out_of_bounds(v.state, c.max_depth, c.attitude_limit) or done
    _outputs(v, fs, c, ref, heading, horizontal, empty)
    _counters(v, fs, c, n_clip)


@numba.njit(cache=True)
def step_serial(vehicles, setup, tables, fstates, htables, hstates, hydro, actions, active):
    """:func:`vehicle_step` of every vehicle ``i`` with ``active[i]``, one after the other
    (the single env, or one thread)."""
    empty = np.zeros(0)
    for i in range(vehicles.shape[0]):
        if active[i]:
            vehicle_step(vehicles, i, setup, tables, fstates, htables, hstates, hydro,
                         actions[i], empty)


@numba.njit(cache=True, parallel=True)
def step_parallel(vehicles, setup, tables, fstates, htables, hstates, hydro, actions,
                  active):
    """:func:`step_serial` with the vehicles split across ``numba.get_num_threads()``
    threads. (A function of its own: numba's cache is keyed by the function's name, so
    one Python function compiled twice would share one cache entry.)"""
    empty = np.zeros(0)
    for i in numba.prange(vehicles.shape[0]):
        if active[i]:
            vehicle_step(vehicles, i, setup, tables, fstates, htables, hstates, hydro,
                         actions[i], empty)


@numba.njit(cache=True)
def refill_mask(vehicles, pos_offset, need_n, need_u, out):
    """out[i]: vehicle i needs fresh normals (bit 1) / uniforms (bit 2) before its step
    (the suite's read positions are ``sI[pos_offset:pos_offset + 2]``)."""
    for i in range(vehicles.shape[0]):
        v = vehicles[i]
        f = 0
        if v.sI[pos_offset] + need_n > v.normals.shape[0]:
            f |= 1
        if v.sI[pos_offset + 1] + need_u > v.unif.shape[0]:
            f |= 2
        out[i] = f


__all__ = ["COUNTER_NAMES", "PLANT_HYDRO", "PLANT_THESIS", "SETUP_DTYPE", "distance_to",
           "refill_mask", "step_parallel", "step_serial", "vehicle_step"]
