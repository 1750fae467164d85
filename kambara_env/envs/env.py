"""KambaraEnv: the Gymnasium environment with the estimator inside the observation pipeline."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from estimators.angles import wrap_angle
from kambara_env.envs import config as env_config
from kambara_env.envs import python_step, state_checks, step_buffers, step_info
from kambara_env.envs import target_schedule as schedules
from kambara_env.envs.observation import task_bounds
from kambara_env.envs.tasks import make_task, out_of_bounds
from kambara_env.fusion.estimation import StateEstimator
from kambara_env.fusion.health import HealthMonitor, split_config
from kambara_env.fusion.hosted import build_estimator
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, PSI
from kambara_env.vehicle.thrusters import Thrusters

RESET_OPTIONS = ("initial_state", "target", "initial_estimate", "initial_std",
                 "target_schedule")


class KambaraEnv(gym.Env):
    """The AUV Kambara with its thesis sensor suite and a Kalman filter.

    ## Description
    The ground-frame nonlinear 6-DOF model of the AUV Kambara (thesis section 4.2.2.1)
    driven by five thrusters, measured by the thesis' sensors (depth transmitter, Summit
    accelerometer, TCM2 compass; others by config), each sampled at its own rate between
    control steps, and estimated by a Kalman filter (``kf``, the thesis' linear filter;
    ``ekf`` or ``ukf`` on the nonlinear model). The controller may see the truth, the
    filtered estimate (optionally with its standard deviations) or the raw sensors;
    the task is always scored on the truth.

    ## Action Space
    ``Box(-1, 1, (5,), float32)``: normalised commands of T1, T2 (forward, port and
    starboard), T3, T4 (vertical, fore), T5 (vertical, aft). Commands outside [-1, 1]
    are clipped and counted (``info["counters"]["clipped_actions"]``); thrusters add a
    deadband, limits (20 N forward, 15 N reverse by default) and a 0.1 s lag.

    ## Observation Space
    ``truth``, ``filtered``: 14 float32 in one task-relative layout
    (:mod:`kambara_env.envs.observation`): target error in body axes, body velocity, roll,
    pitch, sin/cos of the heading error, Euler rates, depth. ``filtered_uncertainty``
    appends the estimate's 12 standard deviations (26). ``sensors``: the latest valid
    sample of every sensor (zero-order hold; SI), then the target [x, y, z, sin(psi),
    cos(psi)].

    ## Rewards
    Per task (on the true state), see :mod:`kambara_env.envs.tasks`:
    StationKeeping 0.6 exp(-(d/0.5)^2) + 0.4 exp(-(e_psi/0.35)^2) - 0.02 mean(a^2);
    DepthHeading 0.6 exp(-(e_z/0.3)^2) + 0.4 exp(-(e_psi/0.35)^2) - 0.01 |rates|^2 -
    0.02 mean(a^2); Waypoint: progress [m] per step, +5 per waypoint reached.

    ## Starting State
    StationKeeping: within ``initial_position_m`` (0.5 m) and ``initial_heading_deg``
    (30 deg) of a target at 1-2 m depth. DepthHeading: depth U(0.5, 2.5) m, any heading,
    target depth U(0.5, 2.5) m, any heading. Waypoint: 1.5 m depth, three waypoints in
    [-5, 5]^2 x [0.5, 2.5] m. The initial estimate is the truth plus a draw from the
    filter's initial covariance. ``reset(options=...)`` pins ``initial_state`` (12,),
    ``target`` (task-shaped), ``initial_estimate`` (12,) and ``initial_std`` (12,), and
    takes a ``target_schedule`` for the episode (target changes during it:
    :mod:`kambara_env.envs.target_schedule`, also :meth:`set_target`).

    ## Episode End
    Terminated when the vehicle breaks the surface (z < 0), passes ``max_depth``
    (3.0 m: the depth sensor saturates at about 3.4 m), rolls or pitches past
    ``attitude_limit_deg`` (60 deg), or (Waypoint) reaches the last waypoint.
    Truncated by ``max_episode_steps`` (TimeLimit): 600 (30 s), 600, 1800.

    ## Info
    ``state`` (12,) truth; ``estimate``, ``estimate_std``, ``estimation_error`` (12,);
    ``nis``, ``nis_dof``: this step's NIS sum over the *accepted* updates and their
    degrees of freedom (NaN, 0 with none); ``nis_all``, ``nis_all_dof``: the same over
    *every* valid sample of the step, gated and isolated ones included; ``thrust`` (5,)
    [N]; ``time`` [s]; ``within_tolerance``; ``counters`` (running counts:
    clipped_actions, dropouts, spikes, gated_updates, divergence_resets,
    invalid_compass, sensor_samples). ``health`` (:mod:`kambara_env.fusion.health`, from
    the filter's own signals, no truth; counts since reset, flags as decided at the end
    of this step, applied from the next):

    * ``sensors[name]``: ``accepted`` / ``rejected`` samples (fused / not fused: gated,
      isolated, reset); ``nis_window``, ``window_dof``: the NIS sum of all its samples
      over the last ``window_s`` seconds and its dof; ``p_value``: the chi-square upper
      tail of that sum (1: no sample in the window); ``consecutive_rejections``:
      samples in a row above the per-sample gate; ``fault``: the window test failed
      (``p_value < false_alarm``), or the rejection run reached ``max_rejections``, or
      the output has been frozen for ``max_frozen_s``; ``isolated``: not fused from the
      next step (the rejection run or the frozen limit: evidence against every recent
      sample, not only the window); ``transitions``:
      changes of ``fault`` and of ``isolated``.
    * ``filter``: ``diverged`` (bool) and ``reason`` ("" or the reasons: every sensor
      flagged, a non-finite or negative covariance diagonal, a divergence reset within
      the window, the fused sensors' window NIS above its quantile).
    * ``fault``: any sensor flagged or the filter diverged.

    Settings: ``estimator_config={"health": {window_s: 1.0, false_alarm: 1e-5,
    max_rejections: 25, isolate: true, lower_tail: false, max_frozen_s: 1.5,
    settle_s: 4.0}}`` (:class:`~kambara_env.fusion.health.HealthSettings`; no flag in
    the first ``settle_s`` seconds of an episode).

    ## Arguments
    ``task``, ``observation`` (truth | sensors | filtered | filtered_uncertainty),
    ``estimator`` (kf | ekf | ukf | complementary, an import path
    ``"package.module:Class"`` or a class/factory: :mod:`kambara_env.fusion.protocol`),
    ``sensors`` (config name, YAML path or mapping),
    ``vehicle`` ("thesis", YAML path or mapping), ``control_period`` [s], ``substeps``
    (RK4 steps per control period), ``randomize`` (per-episode ranges: noise_scale,
    mass_scale, inertia_scale; initial_position_m, initial_heading_deg),
    ``estimator_mismatch`` (what the filter believes: mass_scale, inertia_scale,
    noise_scale), ``estimator_config`` (:class:`EstimatorSettings` fields for kf/ekf/ukf; passed
    unchanged to any other estimator),
    ``thruster_failures`` (list of {thruster, mode, value, onset_s, duration_s}),
    ``target_schedule`` (list of {time_s, depth_m, heading_deg, ...}), ``max_depth``,
    ``attitude_limit_deg``, ``config`` (a YAML under ``configs/env/`` with these keys),
    ``render_mode``; ``plant`` (``thesis``, the default, or ``hydrodynamic``: the Fossen-form
    truth of :mod:`kambara_env.vehicle.hydro`, which the filter does not know), ``hydro``
    (its coefficients: a YAML path or mapping, default ``configs/vehicle/kambara_hydro.yaml``)
    and ``current`` (:class:`kambara_env.vehicle.hydro_params.CurrentParams` fields).

    ## Bounds
    Checked at make/reset (``ValueError`` naming the field; numpy scalars are numbers):
    ``control_period`` in [0.001, 1] s; ``substeps`` 1..1000 with ``control_period /
    substeps`` <= 0.1 s; ``attitude_limit_deg`` in (0, 85]; mass/inertia scales in
    [0.1, 10]; noise scales in (0, 100]; ``q_linear``/``q_angular`` in (0, 100],
    ``q_thrusting`` in [0, 100]; ``plant_step_s`` 0 or this env's ``control_period /
    substeps``;
    ``initial_state`` and ``initial_estimate`` |entry| <= 1000 m, 10 m/s, 2 pi rad,
    10 rad/s (position, velocity, angle, rate); ``initial_std`` in (0, 100 m, 10 m/s,
    1 rad, 10 rad/s]; a sensor's ``rate_hz`` <= 1000 Hz and ``latency_s`` <= 10 s
    (:mod:`kambara_env.envs.config`). A suite with no enabled sensor needs
    ``observation="truth"``. ``step()`` before ``reset()`` raises ``ResetNeeded``; a step
    after termination warns once. Copies (deepcopy, pickle) continue bit for bit.

    ## Version History
    * v0: first release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(self, task=None, observation=None, estimator=None, sensors=None, vehicle=None,
                 control_period=None, substeps=None, randomize=None, estimator_mismatch=None,
                 estimator_config=None, thruster_failures=None, max_depth=None,
                 attitude_limit_deg=None, config=None, render_mode=None, plant=None,
                 hydro=None, current=None, target_schedule=None):
        given = dict(target_schedule=target_schedule, task=task, observation=observation,
                     estimator=estimator, sensors=sensors,
                     vehicle=vehicle, control_period=control_period, substeps=substeps,
                     randomize=randomize, estimator_mismatch=estimator_mismatch,
                     estimator_config=estimator_config, thruster_failures=thruster_failures,
                     max_depth=max_depth, attitude_limit_deg=attitude_limit_deg, plant=plant,
                     hydro=hydro, current=current)
        s = self.settings = env_config.resolve_settings(given, config)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; expected one of "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        rnd = s["randomize"]
        self.task = make_task(s["task"], **{k: rnd[k] for k in ("initial_position_m",
                                                                "initial_heading_deg") if k in rnd})
        self._schedule = schedules.check_schedule(s["target_schedule"], s["task"],
                                                        "KambaraEnv kwargs")
        self.params = env_config.load_vehicle(s["vehicle"])
        self.hydro_plant = env_config.load_plant(s)  # None for the thesis plant
        self.dt = float(s["control_period"])
        self.substeps = int(s["substeps"])
        self.h = self.dt / self.substeps
        self.suite = env_config.load_suite(s["sensors"], self.params)
        if not len(self.suite) and s["observation"] != "truth":
            raise ValueError(f"sensors = {s['sensors']!r}: no enabled sensor; observation "
                             f"{s['observation']!r} needs at least one (only 'truth' works "
                             "without sensors)")
        mm = s["estimator_mismatch"]
        believed = dataclasses.replace(self.params, mass_scale=float(mm.get("mass_scale", 1.0)),
                                       inertia_scale=float(mm.get("inertia_scale", 1.0)))
        est_config, health = split_config(s["estimator_config"])
        self.estimator = build_estimator(s["estimator"], self.suite, believed, est_config,
                                         mm.get("noise_scale"))
        gate = (self.estimator.settings.gate_probability
                if isinstance(self.estimator, StateEstimator) else None)
        self.health = HealthMonitor(health, self.suite, self.dt, gate)
        self._suite_noise_scale = self.suite.noise_scale
        self.plant_thrusters = Thrusters(self.params)
        self.filter_thrusters = Thrusters(self.params)
        for failure in s["thruster_failures"]:  # entries checked by resolve_settings
            try:
                self.plant_thrusters.set_failure(failure["thruster"], failure["mode"],
                                                 failure.get("value"),
                                                 failure.get("onset_s", 0.0),
                                                 failure.get("duration_s"))
            except ValueError as exc:
                raise ValueError(f"thruster_failures entry {failure!r}: {exc}") from None
        self.max_depth = float(s["max_depth"])
        self.attitude_limit = math.radians(s["attitude_limit_deg"])
        self.action_space = spaces.Box(-1.0, 1.0, (N_THRUST,), np.float32)
        self.observation_space = self._make_observation_space(s["observation"])
        self._nodes = np.zeros((self.substeps + 1, N_STATE))
        self._derivs = np.zeros((self.substeps + 1, N_STATE))
        self._filter_thrust = np.zeros((1, N_THRUST))
        self._work = np.empty((5, N_STATE))
        self.state = np.zeros(N_STATE)
        self._renderer = None
        self._episode_over = None  # None: no reset yet; True: terminated; "warned"
        self._rows = None  # the compiled step's record (step_buffers.StepRows), bound lazily
        self._compiled_why = step_buffers.unsupported(self)

    # ---- spaces --------------------------------------------------------------------
    def _make_observation_space(self, source: str) -> spaces.Box:
        if source == "sensors":
            self._sensor_slices, lows, highs, start = [], [], [], 0
            for sensor in self.suite.sensors:
                rng = sensor.output_range
                lows.append(rng[:, 0])
                highs.append(rng[:, 1])
                self._sensor_slices.append(slice(start, start + sensor.dim))
                start += sensor.dim
            lows.append([-1e3, -1e3, -1e3, -1.0, -1.0])
            highs.append([1e3, 1e3, 1e3, 1.0, 1.0])
            low, high = np.concatenate(lows), np.concatenate(highs)
            self._sensor_low, self._sensor_high = low, high
            self._held = np.zeros(start)
            return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        low, high = task_bounds(with_std=source == "filtered_uncertainty")
        return spaces.Box(low, high, dtype=np.float32)

    # ---- episode -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        bad = sorted(set(options) - set(RESET_OPTIONS))
        if bad:
            raise ValueError(f"reset options {bad} unknown; valid: {list(RESET_OPTIONS)}")
        rng = self.np_random
        rnd = self.settings["randomize"]
        scales = {k: (rng.uniform(*rnd[k]) if k in rnd else 1.0)
                  for k in ("noise_scale", "mass_scale", "inertia_scale")}
        self.episode_scales = scales
        self.plant_params = dataclasses.replace(self.params, mass_scale=scales["mass_scale"],
                                                inertia_scale=scales["inertia_scale"])
        self._c = self.plant_params.kernel_constants()
        if self.hydro_plant is not None:  # its own stream: the sensors' draws stay paired
            self._plant_rng = rng.spawn(1)[0]
            self.hydro_plant.reset(self.plant_params, self._plant_rng)
        self.task.reset(rng, state_checks.check_target_option(options["target"])
                        if "target" in options else None)
        self.task.start_schedule(self._schedule if "target_schedule" not in options else
                                 schedules.check_schedule(options["target_schedule"],
                                                                self.task.name, "reset option"))
        if "initial_state" in options:
            self.state = state_checks.check_state(options["initial_state"],
                                                "reset option 'initial_state'")
        else:
            self.state = self.task.initial_state(rng)
        self.task.update(self.state)
        self.plant_thrusters.reset()
        self.filter_thrusters.reset()
        self.suite.reset(0.0, noise_scale=self._suite_noise_scale * scales["noise_scale"])
        std = (np.asarray(self.settings["estimator_config"].get(
            "initial_std", env_config.DEFAULT_INITIAL_STD), dtype=np.float64)
            if "initial_std" not in options
            else state_checks.check_std(options["initial_std"], "reset option 'initial_std'"))
        if "initial_estimate" in options:
            x0 = state_checks.check_state(options["initial_estimate"],
                                        "reset option 'initial_estimate'")
        else:
            x0 = self.state + std * rng.standard_normal(N_STATE)
            x0[PSI] = wrap_angle(x0[PSI])
        self.estimator.reset(x0, np.diag(std**2))
        # what the estimator started from, for `kambara record` (agents/record.py)
        self.initial_estimate, self.initial_std = x0.copy(), std.copy()
        self.t = 0.0
        self.n_steps = 0
        self.counters = dict(clipped_actions=0, dropouts=0, spikes=0, gated_updates=0,
                             divergence_resets=0, invalid_compass=0, sensor_samples=0)
        if self.settings["observation"] == "sensors":
            self._held[:] = 0.0
        self._last_samples = (np.zeros(0, np.int32), np.zeros(0), np.zeros((0, 6)),
                              np.zeros(0, bool))
        self._nis = (float("nan"), 0)
        self.health.reset()
        self._episode_over = False
        if self._rows is not None and not self._rows.load(self._row):
            self._rows = None  # more waypoints than the records hold: new ones next step
        if self.render_mode is not None:
            self._get_renderer().reset()
            self._renderer.record()
        return step_info.observation(self), step_info.python_info(self)

    def set_target(self, **fields) -> None:
        """Change the task's target from the next step on, e.g. ``set_target(depth_m=2.0,
        heading_deg=90)`` (the fields of :mod:`kambara_env.envs.target_schedule`; the
        ones left out keep their value). Raises ``ValueError`` naming a bad field."""
        if self._episode_over is None:
            raise gym.error.ResetNeeded("KambaraEnv.set_target() before reset(): call "
                                        "reset() first")
        row = schedules.target_row(fields, self.task.name, "set_target", timed=False)
        if self._rows is not None:  # (the vector env writes its tasks back at resets only)
            self._rows.sync_task(self._row)
        self.task.change_target(row)
        if self._rows is not None:
            self._rows.load_target(self._row)

    def step(self, action):
        if self._episode_over is not False:
            self._after_episode()
        if self._compiled_why is None and self.estimator.use_compiled:
            return self._step_compiled(action)
        return python_step.step(self, action)

    def _step_compiled(self, action):
        """:meth:`step` through the compiled step (:mod:`kambara_env.envs.step_kernel`),
        the vector env's with N = 1: the same arithmetic, the same info."""
        rows = self._rows
        if rows is None:
            rows = step_buffers.StepRows([self])
        v, i = self._views, self._row
        v.set_command(action)
        rows.refill_one(i)
        v.run()
        if v.code.item():
            self._raise_code(v.code.item())
        rows.account(i)
        self._nis = self.estimator.step_nis()
        self.n_steps += 1
        self.t = v.t.item()
        self._last_samples, self._last_n = None, v.n_out.item()
        self.counters = rows.counters(i)
        rows.sync_task(i)  # also StationKeeping's: a target schedule moves its target
        terminated = v.terminated.item()
        self._note_terminated(terminated)
        self._render_step()
        return v.obs.copy(), v.reward.item(), terminated, False, step_info.compiled_info(self)

    def _raise_code(self, code: int) -> None:
        step_buffers.raise_step_error(self, code)

    def _note_terminated(self, terminated: bool) -> None:
        if terminated and self._episode_over is False:
            self._episode_over = True

    def _render_step(self) -> None:
        if self._renderer is not None:
            self._renderer.record()
            if self.render_mode == "human":
                self.render()

    def _after_episode(self) -> None:
        """A step before the first reset is an error; one after termination warns once."""
        if self._episode_over is None:
            raise gym.error.ResetNeeded("KambaraEnv.step() before reset(): call reset() first")
        if self._episode_over is True:
            gym.logger.warn("KambaraEnv.step() after the episode terminated: call reset() "
                            "first (the vehicle keeps moving, the task no longer scores it)")
            self._episode_over = "warned"

    def _terminated(self) -> bool:
        return bool(out_of_bounds(self.state, self.max_depth, self.attitude_limit))

    # ---- outputs -------------------------------------------------------------------
    def last_samples(self):
        """The sensor samples of the last step: (sensor index, time, values, valid)."""
        if self._last_samples is None:
            suite, n = self.suite, self._last_n
            self._last_samples = (suite.out_sensor[:n].copy(), suite.out_t[:n].copy(),
                                  suite.out_value[:n].copy(), suite.out_valid[:n].copy())
        return self._last_samples

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return self._get_renderer().draw(human=self.render_mode == "human")

    def _get_renderer(self):
        if self._renderer is None:
            from kambara_env.envs.render import Renderer

            self._renderer = Renderer(self)
        return self._renderer

    def __getstate__(self):
        # The matplotlib figure is not picklable; a copy draws its own frames.
        state = self.__dict__.copy()
        state["_renderer"] = None
        for key in ("_rows", "_views"):  # the copy binds its own records
            state[key] = None
        return state

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

