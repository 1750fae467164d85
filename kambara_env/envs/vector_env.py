"""KambaraVectorEnv: N vehicles behind Gymnasium's ``VectorEnv`` API (NEXT_STEP autoreset).

``gym.make_vec("Kambara-DepthHeading-v0", num_envs=N)`` builds it through the registered
``vector_entry_point``. Vehicle i is a :class:`~kambara_env.envs.env.KambaraEnv` seeded with
``seed + i`` (as ``SyncVectorEnv`` does), so its trajectory equals the single env's with
that seed; observations, rewards and flags are returned as arrays and the per-vehicle
info as Gymnasium's vector info dict (``info[key]`` arrays with ``info["_" + key]``
masks).

Two paths:

* compiled (``vec.compiled`` True): every per-vehicle array of the N single envs (plant
  state, thruster state, the sensor suite's packed kernel buffers and random-number
  buffers, the ``kf`` fusion's packed tables, the filter's ``x``/``P``) is re-bound as a
  row of one stacked array, and one call of
  :func:`kambara_env.envs.vector_kernels.vector_step_kernel` steps all N vehicles (a numba
  loop over the vehicles calling the single env's kernels on their rows; task, reward,
  termination, observation and info compiled too). Before the call each vehicle whose
  random-number rows run short refills them from its own Generator, so every vehicle
  consumes exactly the numbers its single env consumes and the trajectories equal the
  single envs' bit for bit. Resets (autoreset included) run the vehicle's own
  :meth:`KambaraEnv.reset` in Python and copy its new state into the rows. Used for the
  ``kf`` estimator on a common sensor time grid with the ``truth``, ``filtered`` or
  ``filtered_uncertainty`` observation and no rendering.
* Python loop (otherwise: ``ekf``/``ukf``, ``complementary`` or a user's estimator,
  off-grid sensor rates, the ``sensors`` observation, ``render_mode``): ``env.step``
  per vehicle.

Speed, honestly: the issue's goal is 1,000,000 env-steps/s at N = 1024. The compiled
path does not reach it and cannot by batching alone: the work per vehicle-step is the
multi-rate, full-covariance filter (thesis suite: 16 sensor samples per 0.05 s step, so
16 Joseph-form updates and 11 predicts on 16 states, about 20-25 us of arithmetic per
vehicle-step) plus the sensor models (a few us); a per-vehicle Python loop that keeps the
filter objects' step/gate counters exact adds 1-2 us. That bounds one core at a few
tens of thousands of vehicle-steps/s (``benchmarks/vector_env.py`` measured about 20k at
N = 1024 with the thesis suite, some 2x the Python loop, against 1.6M for CartPole-v1's
vector env in the same run): about 2 % of the goal. Sharing one covariance sequence across the
vehicles is not exact here (``B`` and the accelerometer/DVL ``H`` depend on each
vehicle's estimated attitude) and is not done.

SB3 takes its own ``VecEnv`` (use ``stable_baselines3.common.env_util.make_vec_env`` on
the single env).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from kambara_env._config import is_integer
from kambara_env.envs import vector_kernels as VK
from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.compiled import (
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    NIS_LAST,
    NIS_SUM,
    O_DOF,
    O_EVENTS,
    O_GATED,
    O_RESETS,
    O_STEPS,
    O_UPDATES,
    CompiledFusion,
    new_state,
)
from kambara_env.fusion.estimation import StateEstimator  # noqa: F401  (type of env.estimator)
from kambara_env.sensors import _kernels as SK

_OBS_KIND = {"truth": VK.OBS_TRUTH, "filtered": VK.OBS_FILTERED,
             "filtered_uncertainty": VK.OBS_FILTERED_STD}
_TASK_KIND = {"StationKeeping": VK.TASK_SK, "DepthHeading": VK.TASK_DH, "Waypoint": VK.TASK_WP}


class KambaraVectorEnv(VectorEnv):
    """``num_envs`` Kambara vehicles; kwargs as :class:`KambaraEnv` plus
    ``max_episode_steps`` (truncation, applied per vehicle) and ``compiled`` (None: the
    compiled path where it applies; False: always the Python loop; True: require it)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": KambaraEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, compiled: bool | None = None,
                 **kwargs: Any):
        if not (is_integer(num_envs) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}; expected an integer >= 1")
        if max_episode_steps is not None and not (is_integer(max_episode_steps)
                                                  and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps = {max_episode_steps!r}; expected an "
                             "integer >= 1 or None")
        num_envs = int(num_envs)
        max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.envs = [KambaraEnv(render_mode=render_mode, **kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self._obs = np.zeros((num_envs,) + first.observation_space.shape, np.float32)
        self._elapsed = np.zeros(num_envs, np.int64)
        self._autoreset = np.zeros(num_envs, np.bool_)
        why = self._compiled_unsupported() if compiled is not False else "compiled=False"
        if compiled and why:
            raise ValueError(f"the compiled vector path does not apply: {why}")
        self.compiled = why is None
        self.fallback_reason = why
        if self.compiled:
            self._stack()

    # ---- compiled path: layout ---------------------------------------------------------
    def _compiled_unsupported(self) -> str | None:
        env = self.envs[0]
        s = env.settings
        if self.render_mode is not None:
            return "render_mode"
        if s["plant"] != "thesis":  # the compiled step runs the thesis kernel only
            return f"plant = {s['plant']!r}"
        if s["observation"] not in _OBS_KIND:
            return f"observation = {s['observation']!r}"
        if env.estimator.kind != "kf":
            return f"estimator = {env.estimator.kind!r}"
        if env.estimator.filter.on_divergence != "reset":
            return "on_divergence != 'reset'"
        if env.task.name not in _TASK_KIND:
            return f"task {env.task.name!r}"
        if CompiledFusion.build(env.estimator, env.dt) is None:
            return "the sensor rates have no common time grid"
        return None

    def _stack(self) -> None:
        """Allocate the stacked arrays and re-bind every env's arrays as their rows."""
        N, envs = self.num_envs, self.envs
        e0 = envs[0]
        dt = e0.dt
        for env in envs:
            env.suite._prepare(dt)
        out_len = len(e0.suite.out_t)
        _, nn, nu = e0.suite._need
        self._need = (nn, nu)
        # sizes step_arrays would allocate (the refill points depend on them)
        self._len_n, self._len_u = max(4096, 16 * nn), max(4096, 16 * nu)
        n_st = e0.estimator.n
        z = np.zeros
        self.S = z((N, 12))
        self.C = np.stack([e.params.kernel_constants() for e in envs])
        self.TP, self.TF = z((N, 5)), z((N, 5))
        self.GP, self.GF = z((N, 5)), z((N, 5))
        self.PARP, self.PARF = z((N, 6, 5)), z((N, 6, 5))
        self.DP = np.stack([e.plant_thrusters.decay(dt) for e in envs])
        self.DF = np.stack([e.filter_thrusters.decay(dt) for e in envs])
        self.NODES = z((N,) + e0._nodes.shape)
        self.DERIVS = z((N,) + e0._derivs.shape)
        self.WORK = z((N,) + e0._work.shape)
        self.SF = np.stack([e.suite._F for e in envs])
        self.SI = np.stack([e.suite._I for e in envs])
        self.NORM, self.UNIF = np.empty((N, self._len_n)), np.empty((N, self._len_u))
        self.NOISE = z(N)
        self.OS = z((N, out_len), np.int32)
        self.OT = z((N, out_len))
        self.OV = z((N, out_len, SK.MAX_DIM))
        self.OK = z((N, out_len), np.bool_)
        self.NOUT = z(N, np.int64)
        self.NCLIP = z(N, np.int64)
        fus = []
        for env in envs:
            f = CompiledFusion.build(env.estimator, dt)
            env.estimator._fusion = (dt, f)
            fus.append(f)
        self.FF = CompiledFusion.shared_tables(fus)  # one table set, one state row each
        self.FI = new_state(N, n_st, max(f.cap for f in fus))
        self.CODE = z(N, np.int64)
        self.T = z(N)
        self.TASK = np.full(N, _TASK_KIND[e0.task.name], np.int64)
        self.TPAR = z((N, 4))
        nwp = getattr(e0.task, "n_waypoints", 1)
        self.WPS = z((N, max(nwp, 1), 3))
        self.NWP = np.ones(N, np.int64)
        self.WIDX = z(N, np.int64)
        self.WLAST = np.full(N, np.nan)
        self.WPOS = z((N, 3))
        self.WDONE = z(N, np.bool_)
        self.REW = z(N)
        self.TERM = z(N, np.bool_)
        self.WITHIN = z(N, np.bool_)
        self.EX, self.ESTD, self.EERR = z((N, 12)), z((N, 12)), z((N, 12))
        self.COUNT = {k: z(N, np.int64) for k in ("clipped_actions", "dropouts", "spikes",
                                                   "gated_updates", "divergence_resets",
                                                   "invalid_compass", "sensor_samples")}
        self.NIS = np.full(N, np.nan)
        self.NISDOF = z(N, np.int64)
        self._row_views()
        self._refill = z(N, np.int64)
        for i, env in enumerate(envs):
            self._bind(i, env, fus[i])

    def _row_views(self) -> None:
        """Views of the stacked buffers the step reads: fusion x, P, out and NIS rows, the
        suites' counters and random-number positions."""
        N, e0 = self.num_envs, self.envs[0]
        ns_sensors = len(e0.suite.sensors)
        self.FX, self.FP = self.FI["x"], self.FI["P"]
        self._fu_out, self._fu_consts = self.FI["out"], self.FI["nis"]
        so = e0.suite._I[2:]
        o_cnt = int(so[len(SK.F_FIELDS) + SK.I_FIELDS.index("counters")])
        o_pos = int(so[len(SK.F_FIELDS) + SK.I_FIELDS.index("pos")])
        self._su_counters = self.SI[:, o_cnt:o_cnt + ns_sensors * SK.N_COUNTERS].reshape(
            N, ns_sensors, SK.N_COUNTERS)
        self._su_pos = self.SI[:, o_pos:o_pos + 2]
        self._compass = [i for i, sen in enumerate(e0.suite.sensors) if sen.TYPE == "tcm2"]

    def _bind(self, i: int, env: KambaraEnv, fusion: CompiledFusion,
              fresh: bool = True) -> None:
        """Copy vehicle i's arrays into its rows and make them views of the rows;
        ``fresh``: the random-number rows are new (refilled on the first step)."""
        for thr, T, G, PAR in ((env.plant_thrusters, self.TP, self.GP, self.PARP),
                               (env.filter_thrusters, self.TF, self.GF, self.PARF)):
            T[i], G[i] = thr.thrust, thr.target
            thr.thrust, thr.target = T[i], G[i]
            PAR[i] = (thr.forward_max, thr.reverse_max, thr.deadband, thr.scale, thr.stuck,
                      thr.stuck_value)
        env._filter_thrust = self.TF[i:i + 1]
        env._nodes, env._derivs, env._work = self.NODES[i], self.DERIVS[i], self.WORK[i]
        su = env.suite
        su.use_buffers(self.SF[i], self.SI[i])
        su._normals, su._unif = self.NORM[i], self.UNIF[i]
        if fresh:
            su._pos[:] = (self._len_n, self._len_u)
        su.out_sensor, su.out_t = self.OS[i], self.OT[i]
        su.out_value, su.out_valid = self.OV[i], self.OK[i]
        fusion.use_state(self.FI, i)

    def __setstate__(self, state) -> None:
        # A copy (deepcopy, pickle) copies each row view on its own: point every vehicle's
        # arrays at the copied stacked rows again (they hold the same values).
        self.__dict__.update(state)
        if not self.compiled:
            return
        self._row_views()
        for i, env in enumerate(self.envs):
            fusion = env.estimator._fusion[1]
            self._bind(i, env, fusion, fresh=False)
            fusion.bind(env.estimator.filter)  # its x, P become views of the copied rows
            self.S[i] = env.state
            env.state = self.S[i]

    def _load(self, i: int) -> None:
        """After ``envs[i].reset()``: copy its new state into the rows."""
        env = self.envs[i]
        self.S[i] = env.state
        env.state = self.S[i]
        self.C[i] = env._c
        self.NOISE[i] = env.suite.noise_scale
        f = env.estimator.filter
        env.estimator._fusion[1].bind(f)  # f.x, f.P become rows of FX, FP
        self.T[i] = env.t
        task = env.task
        kind = self.TASK[i]
        if kind == VK.TASK_SK:
            self.TPAR[i] = (*task.position, task.heading)
        elif kind == VK.TASK_DH:
            self.TPAR[i] = (task.depth, task.heading, *task._xy)
        else:
            wps = task.waypoints
            if len(wps) > self.WPS.shape[1]:
                grown = np.zeros((self.num_envs, len(wps), 3))
                grown[:, :self.WPS.shape[1]] = self.WPS
                self.WPS = grown
            self.WPS[i, :len(wps)] = wps
            self.NWP[i] = len(wps)
            self.WIDX[i] = task.index
            self.WLAST[i] = np.nan if task._last_distance is None else task._last_distance
            self.WPOS[i] = task._pos
            self.WDONE[i] = task.done_success
        for key, arr in self.COUNT.items():
            arr[i] = env.counters[key]

    def sync(self) -> None:
        """Write the compiled path's per-vehicle bookkeeping (time, counters, task
        progress) back into the single env objects (``self.envs``), e.g. to inspect them."""
        if not self.compiled:
            return
        for i, env in enumerate(self.envs):
            env.t = float(self.T[i])
            for key, arr in self.COUNT.items():
                env.counters[key] = int(arr[i])
            task = env.task
            if self.TASK[i] == VK.TASK_DH:
                task._xy = self.TPAR[i, 2:4].copy()
            elif self.TASK[i] == VK.TASK_WP:
                task.index = int(self.WIDX[i])
                task._last_distance = (None if math.isnan(self.WLAST[i])
                                       else float(self.WLAST[i]))
                task._pos = self.WPOS[i].copy()
                task.done_success = bool(self.WDONE[i])

    # ---- API -----------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None):
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} envs")
        infos: dict[str, Any] = {}
        for i, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            self._obs[i], info = env.reset(seed=s, options=options)
            if self.compiled:
                self._load(i)
            infos = self._add_info(infos, info, i)
        self._elapsed[:] = 0
        self._autoreset[:] = False
        return self._obs.copy(), infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {actions.shape}, expected "
                             f"{self.action_space.shape}")
        if self.compiled:
            return self._step_compiled(actions)
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, np.bool_)
        truncated = np.zeros(self.num_envs, np.bool_)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                # NEXT_STEP: the step after an episode ends resets and ignores the action.
                self._obs[i], info = env.reset()
                self._elapsed[i] = 0
            else:
                self._obs[i], rewards[i], terminated[i], _, info = env.step(actions[i])
                self._elapsed[i] += 1
                truncated[i] = (self.max_episode_steps is not None
                                and self._elapsed[i] >= self.max_episode_steps
                                and not terminated[i])
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _step_compiled(self, actions):
        N = self.num_envs
        cmds = np.asarray(actions, dtype=np.float64)
        if not math.isfinite(float(np.einsum("ij,ij->", cmds, cmds))):
            bad = np.flatnonzero(~np.isfinite(cmds).all(axis=1))
            if bad.size:  # the single env's message
                from kambara_env.vehicle.thrusters import check_command

                check_command(cmds[bad[0]], "action")
        resetting = self._autoreset.copy()
        active = ~resetting
        # refill the random-number rows that run short, each from its vehicle's Generator
        VK.refill_mask(self._su_pos, self._len_n, self._len_u, self._need[0], self._need[1],
                       self._refill)
        for i in np.flatnonzero(self._refill & active.astype(np.int64) * 3).tolist():
            rng, flag = self.envs[i].np_random, self._refill[i]
            if flag & 1:
                rng.standard_normal(out=self.NORM[i])
                self._su_pos[i, 0] = 0
            if flag & 2:
                rng.random(out=self.UNIF[i])
                self._su_pos[i, 1] = 0
        e0 = self.envs[0]
        VK.vector_step_kernel(
            active, cmds, self.T, e0.dt, e0.h, self.S, self.C, self.TP, self.TF, self.GP,
            self.GF, self.PARP, self.PARF, self.DP, self.DF, self.NODES, self.DERIVS,
            self.WORK, self.SF, self.SI, self.NORM, self.UNIF, self.NOISE, self.OS, self.OT,
            self.OV, self.OK, self.NOUT, self.NCLIP, self.FX, self.FP, self.FF, self.FI,
            self.CODE, self.TASK, self.TPAR, self.WPS, self.NWP, self.WIDX, self.WLAST,
            self.WPOS, self.WDONE, e0.max_depth, e0.attitude_limit,
            _OBS_KIND[e0.settings["observation"]], self._obs, self.REW, self.TERM,
            self.WITHIN, self.EX, self.ESTD, self.EERR, 2.0)
        bad = np.flatnonzero(active & (self.CODE != VK.V_OK))
        if bad.size:
            self._raise(int(bad[0]))
        out = self._fu_out
        c = self.COUNT
        act = active.astype(np.int64)
        c["clipped_actions"] += self.NCLIP * act
        c["sensor_samples"] += self.NOUT * act
        c["gated_updates"] += out[:, O_GATED] * act
        c["divergence_resets"] += out[:, O_RESETS] * act
        cnt = self._su_counters
        c["dropouts"][active] = cnt[active, :, SK.K_DROPOUTS].sum(axis=1)
        c["spikes"][active] = cnt[active, :, SK.K_SPIKES].sum(axis=1)
        if self._compass:
            c["invalid_compass"][active] = cnt[active][:, self._compass, SK.K_INVALID].sum(1)
        dof = out[:, O_DOF]
        self.NIS = np.where(active & (dof > 0), self._fu_consts[:, NIS_SUM], np.nan)
        self.NISDOF = np.where(active, dof, 0)
        self._filter_bookkeeping(active)
        rewards = np.where(active, self.REW, 0.0)
        terminated = active & self.TERM
        self._elapsed[active] += 1
        truncated = np.zeros(N, np.bool_)
        if self.max_episode_steps is not None:
            truncated = active & (self._elapsed >= self.max_episode_steps) & ~terminated
        infos = self._infos(active)
        for i in np.flatnonzero(resetting).tolist():
            self.sync_one(i)
            self._obs[i], info = self.envs[i].reset()
            self._load(i)
            self._elapsed[i] = 0
            self._put_info(infos, i, info)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def sync_one(self, i: int) -> None:
        env = self.envs[i]
        env.t = float(self.T[i])
        for key, arr in self.COUNT.items():
            env.counters[key] = int(arr[i])

    def _filter_bookkeeping(self, active) -> None:
        """What CompiledFusion.fuse does after its kernel, for every active vehicle; the
        reset events (rare) in Python."""
        out = self._fu_out
        steps = out[:, O_STEPS]
        for i in np.flatnonzero(active & (out[:, O_EVENTS] > 0)).tolist():
            fusion = self.envs[i].estimator._fusion[1]
            est, f = self.envs[i].estimator, self.envs[i].estimator.filter
            from estimators import kernels as _k
            from estimators._common import ResetEvent
            for count, step, status in self.FI["events"][i, :out[i, O_EVENTS]].tolist():
                f.resets.append(ResetEvent(f.n_steps + count, "update" if step else "predict",
                                           _k.STATUS_TEXT[status]))
            f.n_resets += int(out[i, O_RESETS])
            del est, fusion
        # the per-filter counters, kept exact on the objects (a few attribute writes)
        for i in np.flatnonzero(active).tolist():
            env = self.envs[i]
            est, f = env.estimator, env.estimator.filter
            o = out[i]
            if steps[i]:
                f.nis = float(self._fu_consts[i, NIS_LAST])
                f.n_steps += int(steps[i])
            if o[O_GATED]:
                f.n_gated += int(o[O_GATED])
            if o[O_UPDATES]:
                est.n_updates += int(o[O_UPDATES])

    def _infos(self, active) -> dict[str, Any]:
        N = self.num_envs
        mask = active.copy()
        info = {
            "state": self.S.copy(), "estimate": self.EX.copy(),
            "estimate_std": self.ESTD.copy(), "estimation_error": self.EERR.copy(),
            "nis": self.NIS.copy(), "nis_dof": self.NISDOF.copy(),
            "thrust": self.TP.copy(), "time": self.T.copy(),
            "within_tolerance": self.WITHIN & active,
            "counters": {k: np.where(active, v, 0) for k, v in self.COUNT.items()},
        }
        out: dict[str, Any] = {}
        for k, v in info.items():
            out[k] = v
            out["_" + k] = mask.copy()
        out["_counters"] = mask.copy()
        for k in self.COUNT:
            out["counters"]["_" + k] = mask.copy()
        del N
        return out

    def _put_info(self, infos, i: int, info) -> None:
        for k, v in info.items():
            if k == "counters":
                for ck, cv in v.items():
                    infos["counters"][ck][i] = cv
                    infos["counters"]["_" + ck][i] = True
            else:
                infos[k][i] = v
            infos["_" + k][i] = True

    def _raise(self, i: int) -> None:
        code, env = int(self.CODE[i]), self.envs[i]
        if code == VK.V_STATE_NONFINITE:
            raise ValueError(f"the plant state of vehicle {i} became non-finite at "
                             f"t = {self.T[i]:.3f} s")
        if code == VK.V_SUITE_OVERFLOW:
            raise RuntimeError("sensor latency queue overflow (step longer than expected)")
        err = int(self.NOUT[i])
        if err == ERR_U_NONFINITE:
            raise ValueError(f"u has non-finite entries: {self.TF[i]!r}")
        if err == ERR_Z_NONFINITE:
            raise ValueError(f"z has non-finite entries (vehicle {i})")
        raise RuntimeError(f"vehicle {i}: a fusion interval fell off the sensor time grid; "
                           "build with compiled=False for this configuration")
        del env

    def render(self):
        if self.render_mode is None:
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

