"""KambaraVectorEnv: N vehicles behind Gymnasium's ``VectorEnv`` API (NEXT_STEP autoreset).

``gym.make_vec("Kambara-DepthHeading-v0", num_envs=N)`` builds it through the registered
``vector_entry_point``. Vehicle i is a :class:`~kambara_env.envs.env.KambaraEnv` seeded with
``seed + i`` (as ``SyncVectorEnv`` does), so its trajectory equals the single env's with
that seed; observations, rewards and flags are returned as arrays and the per-vehicle
info as Gymnasium's vector info dict (``info[key]`` arrays with ``info["_" + key]``
masks). Nested dicts (``counters``, ``health`` and its levels) keep their nesting, each
level with its masks: ``info["health"]["sensors"]["depth"]["fault"]`` is a bool (N,)
array, ``info["health"]["filter"]["reason"]`` an object (N,) array of str, both paths
alike (what ``VectorEnv._add_info`` builds from the single envs' dicts).

Two paths:

* compiled (``vec.compiled`` True): one record per vehicle
  (:class:`~kambara_env.envs.step_buffers.StepRows`; every per-vehicle array of the N
  single envs becomes a view of its record) and one call of the compiled step
  (:mod:`kambara_env.envs.step_kernel`, the one the single env runs with N = 1) steps all
  N vehicles, split across ``num_threads`` threads. Before the call each vehicle whose
  random-number rows run short refills them from its own Generator, so every vehicle
  consumes exactly the numbers its single env consumes and the trajectories equal the
  single envs' bit for bit, whatever the number of threads. Resets (autoreset included)
  run the vehicle's own :meth:`KambaraEnv.reset`, which copies its new state into its
  record. Used for the ``kf`` estimator on a common sensor time grid with the ``truth``,
  ``filtered`` or ``filtered_uncertainty`` observation and no rendering, on either plant
  (``thesis`` or ``hydrodynamic``).
* Python loop (otherwise: ``ekf``/``ukf``, ``complementary`` or a user's estimator,
  off-grid sensor rates, the ``sensors`` observation, ``render_mode``): ``env.step``
  per vehicle.

Speed: ``benchmarks/vector_env.py`` (figures in the README's Speed section).

SB3 takes its own ``VecEnv`` (use ``stable_baselines3.common.env_util.make_vec_env`` on
the single env).
"""

from __future__ import annotations

import math
import os
from collections.abc import MutableMapping
from typing import Any

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from kambara_env._config import is_integer
from kambara_env.envs import step_buffers
from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.step_kernel import COUNTER_NAMES, V_OK, step_parallel, step_serial
from kambara_env.fusion.health import health_batch
from kambara_env.fusion.hosted import EstimatorError
from kambara_env.vehicle.thrusters import check_command


def quiet_omp_wait(environ: MutableMapping[str, str] = os.environ,
                   started: bool | None = None) -> bool:
    """Set ``OMP_WAIT_POLICY=PASSIVE`` in ``environ`` unless it is set already or numba's
    thread pool has ``started`` (None: ask numba); True if it was set.

    Numba's default threading layer here is OpenMP (libgomp), whose idle threads spin
    (busy-wait) for a while after each parallel region and while a sibling thread is
    still busy: the spinning is counted as this process's CPU time and takes a core from
    the single-threaded Python part of each step and from other processes. A passive
    policy makes them sleep instead. libgomp reads the variable once, when numba loads it
    on the first threaded step, so it is set before that (the README's Speed section has
    the measurements). The threads' arithmetic is unchanged."""
    if started is None:
        from numba.np.ufunc import parallel
        started = bool(getattr(parallel, "_is_initialized", True))
    if started or "OMP_WAIT_POLICY" in environ:
        return False
    environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return True


class KambaraVectorEnv(VectorEnv):
    """``num_envs`` Kambara vehicles; kwargs as :class:`KambaraEnv` plus
    ``max_episode_steps`` (truncation, applied per vehicle), ``compiled`` (None: the
    compiled path where it applies; False: always the Python loop; True: require it) and
    ``num_threads`` (threads of the compiled step; default all of numba's, at most
    ``numba.config.NUMBA_NUM_THREADS``; the results do not depend on it). With more
    than one thread it sets ``OMP_WAIT_POLICY=PASSIVE`` if unset (:func:`quiet_omp_wait`)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": KambaraEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, compiled: bool | None = None,
                 num_threads: int | None = None, **kwargs: Any):
        if not (is_integer(num_envs) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}; expected an integer >= 1")
        if max_episode_steps is not None and not (is_integer(max_episode_steps)
                                                  and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps = {max_episode_steps!r}; expected an "
                             "integer >= 1 or None")
        most = numba.config.NUMBA_NUM_THREADS
        if num_threads is None:
            num_threads = most
        if not (is_integer(num_threads) and 1 <= num_threads <= most):
            raise ValueError(f"num_threads = {num_threads!r}; expected an integer in "
                             f"[1, {most}] (numba.config.NUMBA_NUM_THREADS) or None")
        num_envs = int(num_envs)
        max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.num_threads = int(num_threads)
        self._n_waypoints = 3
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
            if self.num_threads > 1:
                quiet_omp_wait()

    # ---- compiled path: the records -------------------------------------------------
    def _compiled_unsupported(self) -> str | None:
        if self.render_mode is not None:
            return "render_mode"
        return step_buffers.unsupported(self.envs[0])

    def _stack(self) -> None:
        """One record per vehicle (:class:`~kambara_env.envs.step_buffers.StepRows`): every
        env's arrays become views of its record."""
        self._rows = step_buffers.StepRows(self.envs, n_waypoints=self._n_waypoints)
        self._active = np.ones(self.num_envs, np.bool_)

    def _load(self, i: int) -> None:
        if self.envs[i]._rows is not self._rows:  # the reset needed larger records
            self._n_waypoints = len(self.envs[i].task.waypoints)
            self._stack()

    def __setstate__(self, state) -> None:
        # A copy (deepcopy, pickle) copies each view of the records on its own: point
        # every vehicle's arrays at the copied records again (they hold the same values).
        self.__dict__.update(state)
        if not self.compiled:
            return
        for i, env in enumerate(self.envs):
            self._rows.rebind(i, env, env.estimator._fusion[1])

    @property
    def FX(self) -> np.ndarray:
        """The filters' states, (N, n) (compiled path: a view of the fusion states)."""
        return self._rows.fstate["x"]

    @property
    def FP(self) -> np.ndarray:
        """The filters' covariances, (N, n, n) (compiled path: a view of the fusion
        states)."""
        return self._rows.fstate["P"]

    def sync(self) -> None:
        """Write the compiled path's per-vehicle bookkeeping (time, counters, task
        progress, the filter objects' step/gate/update counts and last NIS) back into
        the single env objects (``self.envs``), e.g. to inspect them; done for a vehicle
        before each of its resets."""
        if self.compiled:
            for i in range(self.num_envs):
                self._rows.sync(i)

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
            if self.compiled:
                self._rows.flush(i)
            try:  # (bad options are every vehicle's: their error is not prefixed)
                self._obs[i], info = env.reset(seed=s, options=options)
            except EstimatorError as err:
                raise _for_vehicle(err, i) from err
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
            try:
                info = self._step_vehicle(i, env, actions[i], rewards, terminated, truncated)
            except (ValueError, RuntimeError) as err:
                raise _for_vehicle(err, i) from err
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _step_vehicle(self, i: int, env, action, rewards, terminated, truncated) -> dict:
        """Vehicle ``i``'s part of the Python loop's step, its ``info``; the step after
        its episode ended resets it instead and ignores the action (NEXT_STEP)."""
        if self._autoreset[i]:
            self._obs[i], info = env.reset()
            self._elapsed[i] = 0
            return info
        self._obs[i], rewards[i], terminated[i], _, info = env.step(action)
        self._elapsed[i] += 1
        truncated[i] = (self.max_episode_steps is not None
                        and self._elapsed[i] >= self.max_episode_steps and not terminated[i])
        return info

    def _step_compiled(self, actions):
        N, rows = self.num_envs, self._rows
        cmds = np.ascontiguousarray(actions, dtype=np.float64)
        if not math.isfinite(float(np.einsum("ij,ij->", cmds, cmds))):
            bad = np.flatnonzero(~np.isfinite(cmds).all(axis=1))
            if bad.size:  # the single env's message, naming the vehicle
                try:
                    check_command(cmds[bad[0]], "action")
                except ValueError as err:
                    raise _for_vehicle(err, int(bad[0])) from None
        resetting = self._autoreset.copy()
        active = ~resetting
        rows.refill_rng(active)
        kernel = step_serial if self.num_threads == 1 else step_parallel
        before = numba.get_num_threads()
        numba.set_num_threads(self.num_threads)
        try:
            kernel(rows.rec, rows.setup, rows.tables, rows.fstate, rows.htables, rows.hstate,
                   rows.hydro, cmds, active)
        finally:
            numba.set_num_threads(before)
        r = rows.rec
        bad = np.flatnonzero(active & (r["code"] != V_OK))
        if bad.size:
            self._raise(int(bad[0]))
        rows.account_all(active)
        rewards = np.where(active, r["reward"], 0.0)
        terminated = active & r["terminated"]
        self._elapsed[active] += 1
        truncated = np.zeros(N, np.bool_)
        if self.max_episode_steps is not None:
            truncated = active & (self._elapsed >= self.max_episode_steps) & ~terminated
        infos = self._infos(active)
        obs = r["obs"].copy()
        for i in np.flatnonzero(resetting).tolist():
            rows.sync(i)
            obs[i], info = self.envs[i].reset()
            self._load(i)
            self._elapsed[i] = 0
            self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return obs, rewards, terminated, truncated, infos

    def _infos(self, active) -> dict[str, Any]:
        r = self._rows.rec
        nis = np.where(active & (r["nis_dof"] > 0), r["nis"], np.nan)
        counters = np.ascontiguousarray(r["counters"])  # one pass over the records
        h = self._rows.hstate
        e0 = self.envs[0]
        info = {
            "state": r["state"].copy(), "estimate": r["est_x"].copy(),
            "estimate_std": r["est_std"].copy(), "estimation_error": r["est_err"].copy(),
            "nis": nis, "nis_dof": np.where(active, r["nis_dof"], 0),
            "nis_all": np.where(active & (h["step_dof"] > 0), h["step_nis"], np.nan),
            "nis_all_dof": np.where(active, h["step_dof"], 0),
            "thrust": r["thrust_p"].copy(), "time": r["t"].copy(),
            "within_tolerance": r["within"] & active,
            "counters": {k: np.where(active, counters[:, j], 0)
                         for j, k in enumerate(COUNTER_NAMES)},
        }
        out: dict[str, Any] = {}
        for k, v in info.items():
            out[k] = v
            out["_" + k] = active.copy()
        for k in COUNTER_NAMES:
            out["counters"]["_" + k] = active.copy()
        out["health"] = health_batch(h, e0.health.names, active, e0.health.settings.lower_tail)
        out["_health"] = active.copy()
        return out

    def _raise(self, i: int) -> None:
        """The single env's error for vehicle ``i``'s failed step."""
        try:
            self.envs[i]._raise_code(int(self._rows.rec["code"][i]))
        except (ValueError, RuntimeError) as err:
            raise _for_vehicle(err, i) from None

    def render(self):
        if self.render_mode is None:
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


def _for_vehicle(err: Exception, i: int) -> Exception:
    """``err`` (a ValueError or RuntimeError, e.g. an
    :class:`~kambara_env.fusion.hosted.EstimatorError`) of the same type with its
    message prefixed by ``vehicle i: `` (the base type if its constructor wants more)."""
    message = f"vehicle {i}: {err}"
    try:
        return type(err)(message)
    except TypeError:
        return ValueError(message) if isinstance(err, ValueError) else RuntimeError(message)
