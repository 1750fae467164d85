"""The vehicle records of :mod:`kambara_env.envs.step_kernel`, bound to the env objects.

:class:`StepRows` allocates one structured array with a record per vehicle
(:func:`vehicle_dtype`) and re-binds every per-vehicle array of the given
:class:`~kambara_env.envs.env.KambaraEnv` objects (plant state, thrusters, the sensor
suite's packed buffers and random-number buffers) as views of its record, and points
every ``kf``/``ekf``/``ukf`` fusion at its row of one array of fusion states
(:mod:`kambara_env.fusion.records`; the filter's ``x`` and ``P`` are views of that row)
with one table set shared by all, and every hydrodynamic plant at its row of one array
of plant records (:data:`~kambara_env.vehicle.hydro_plant.PLANT_DTYPE`), so the compiled
step and the Python objects see the same numbers. What lives in plain Python attributes
(time, counters, task progress, the filter's step and gate counters) is written back
after each step.
The single env builds one for itself (N = 1); the vector env one for its N envs, which
replaces theirs.
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env.envs import step_kernel as SK_
from kambara_env.envs.bound_step import BoundStep
from kambara_env.envs.target_schedule import FIELDS, MAX_CHANGES
from kambara_env.envs.target_schedule import WIDTH as SCHEDULE_WIDTH
from kambara_env.fusion.compiled import (
    ERR_BAD_STATE,
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    NIS_LAST,
    NIS_SUM,
    O_EVENTS,
    O_ROW,
    O_STEPS,
    CompiledFusion,
    account,
    bad_state_message,
    time_grid,
)
from kambara_env.fusion.estimation import StateEstimator
from kambara_env.fusion.nonlinear import NonlinearFusion
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, STATE_NAMES
from kambara_env.vehicle.hydro_plant import N_CURRENT_NORMALS, PLANT_DTYPE

OBS_KIND = {"truth": SK_.OBS_TRUTH, "filtered": SK_.OBS_FILTERED,
            "filtered_uncertainty": SK_.OBS_FILTERED_STD}
TASK_KIND = {"StationKeeping": SK_.TASK_SK, "DepthHeading": SK_.TASK_DH,
             "Waypoint": SK_.TASK_WP}
PLANT_KIND = {"thesis": SK_.PLANT_THESIS, "hydrodynamic": SK_.PLANT_HYDRO}
FUSIONS = {"kf": CompiledFusion, "ekf": NonlinearFusion, "ukf": NonlinearFusion}
"""The compiled fusion of each estimator kind the step runs (its records pick the
filter's predict and update inside :func:`~kambara_env.fusion.kernels.fuse_kernel`)."""


def unsupported(env) -> str | None:
    """Why the compiled step does not apply to ``env`` (None: it does)."""
    s = env.settings
    if s["plant"] not in PLANT_KIND:
        return f"plant = {s['plant']!r}"
    if s["observation"] not in OBS_KIND:
        return f"observation = {s['observation']!r}"
    if not isinstance(env.estimator, StateEstimator) or env.estimator.kind not in FUSIONS:
        return f"estimator = {env.settings['estimator']!r}"
    if env.estimator.filter.on_divergence != "reset":
        return "on_divergence != 'reset'"
    if env.task.name not in TASK_KIND:
        return f"task {env.task.name!r}"
    sensors = env.suite.sensors
    if time_grid([1.0 / x.rate_hz for x in sensors], env.dt,
                 [x.latency_s for x in sensors]) is None:  # (the tables are built later)
        return "the sensor rates have no common time grid"
    return None


def raise_step_error(env, code: int) -> None:
    """Raise the Python path's error for ``env``'s failed compiled step (``code``)."""
    if code == SK_.V_STATE_NONFINITE:
        raise ValueError(f"the plant state became non-finite at t = {env.t:.3f} s: "
                         f"{dict(zip(STATE_NAMES, env.state.tolist()))}")
    if code == SK_.V_FUSE:
        err = int(env._views.n_out[0])
        if err == ERR_U_NONFINITE:
            raise ValueError(f"u has non-finite entries: {env._filter_thrust[0]!r}")
        if err == ERR_Z_NONFINITE:
            raise ValueError("z has non-finite entries")
        if err == ERR_BAD_STATE:
            f = _fusion(env)
            raise ValueError(bad_state_message(f.state, f.row))
        raise RuntimeError("a fusion interval fell off the sensor time grid")
    raise RuntimeError("sensor latency queue overflow (step longer than expected)")


def _fusion(env) -> CompiledFusion | None:
    est = env.estimator
    cached = est.__dict__.get("_fusion")
    if cached is None or cached[0] != env.dt:
        cached = est._fusion = (env.dt, FUSIONS[est.kind].build(est, env.dt))
    return cached[1]


def vehicle_dtype(env, n_waypoints: int, len_n: int, len_u: int) -> np.dtype:
    """The record of one vehicle shaped for ``env`` (all vehicles of an env share it)."""
    su, nodes = env.suite, env._nodes.shape
    out_len = len(su.out_t)
    f8 = "f8"
    return np.dtype([
        ("t", f8), ("state", f8, (N_STATE,)), ("consts", f8, env.params.kernel_constants().shape),
        ("thrust_p", f8, (N_THRUST,)), ("target_p", f8, (N_THRUST,)),
        ("par_p", f8, (8, N_THRUST)), ("decay_p", f8, (N_THRUST,)),
        ("thrust_f", f8, (N_THRUST,)), ("target_f", f8, (N_THRUST,)),
        ("par_f", f8, (8, N_THRUST)), ("decay_f", f8, (N_THRUST,)),
        ("nodes", f8, nodes), ("derivs", f8, nodes), ("work", f8, env._work.shape),
        ("sF", f8, su._F.shape), ("sI", "i8", su._I.shape),
        ("normals", f8, (len_n,)), ("unif", f8, (len_u,)), ("noise", f8),
        ("out_sensor", "i4", (out_len,)), ("out_t", f8, (out_len,)),
        ("out_value", f8, (out_len, SK.MAX_DIM)), ("out_valid", "u1", (out_len,)),
        ("n_out", "i8"), ("code", "i8"),
        ("tpar", f8, (4,)), ("sched", f8, (MAX_CHANGES, SCHEDULE_WIDTH)), ("nsched", "i8"),
        ("sidx", "i8"), ("wps", f8, (n_waypoints, 3)), ("nwp", "i8"), ("widx", "i8"),
        ("wlast", f8), ("wpos", f8, (3,)), ("wdone", "?"),
        ("obs", "f4", env.observation_space.shape), ("reward", f8), ("terminated", "?"),
        ("within", "?"), ("est_x", f8, (N_STATE,)), ("est_std", f8, (N_STATE,)),
        ("est_err", f8, (N_STATE,)), ("counters", "i8", (len(SK_.COUNTER_NAMES),)),
        ("nis", f8), ("nis_dof", "i8"),
    ], align=True)


class StepRows:
    """The records of ``envs`` (one configuration) and their binding to the objects."""

    def __init__(self, envs, n_waypoints: int = 3):
        self.envs = list(envs)
        e0 = self.envs[0]
        for env in self.envs:
            env.suite._prepare(e0.dt)
        _, nn, nu = e0.suite._need
        self.need = (nn, nu)
        # the sizes SensorSuite.step_arrays allocates, so the refills fall where they do
        len_n, len_u = max(4096, 16 * nn), max(4096, 16 * nu)
        fusions = [_fusion(env) for env in self.envs]
        self.tables = CompiledFusion.shared_tables(fusions)  # one table set for all
        cap = max([2 * len(e0.suite.out_t) + 2] + [f.cap for f in fusions])
        self.fstate = type(fusions[0])._new_state(len(self.envs), e0.estimator.n, cap,
                                                  len(e0.suite.sensors))
        self.htables = e0.health.tables
        for i, env in enumerate(self.envs[1:], start=1):
            for name in self.htables.dtype.names:
                if not np.array_equal(self.htables[name], env.health.tables[name]):
                    raise ValueError(f"health table '{name}' of vehicle {i} differs from "
                                     "vehicle 0's; expected one monitor setting for all")
        self.hstate = np.concatenate([env.health.state for env in self.envs])
        nwp = max([n_waypoints] + [len(getattr(e.task, "waypoints", ())) for e in self.envs])
        self.rec = np.zeros(len(self.envs), vehicle_dtype(e0, nwp, len_n, len_u))
        self.hydro = np.zeros(len(self.envs), PLANT_DTYPE)  # zeros on the thesis plant
        self.setup = self._setup(e0)
        self.task_kind = int(self.setup[0]["task"])
        self.refill = np.zeros(len(self.envs), np.int64)
        # filter-object counts not yet written to the objects (account_all): the summed
        # O_* columns of steps without reset events, their NIS sum, the last NIS and
        # whether there is one
        self.pending = np.zeros_like(self.fstate["out"])
        self.pending_nis = np.zeros(len(self.envs))
        self.last_nis = np.full(len(self.envs), np.nan)
        self.has_nis = np.zeros(len(self.envs), np.bool_)
        offs = e0.suite._I[2:]
        self._pos_off = int(offs[len(SK.F_FIELDS) + SK.I_FIELDS.index("pos")])
        for i, (env, f) in enumerate(zip(self.envs, fusions, strict=True)):
            own = f.state[f.row]  # what the fusion carries between steps (its last good x)
            for name in own.dtype.names:
                if name not in ("events", "snis", "scode"):
                    self.fstate[name][i] = own[name]
            self._bind(i, env, f)
            if "_c" in env.__dict__:  # reset already: its episode goes on in the record
                self.load(i)

    @property
    def fu_out(self) -> np.ndarray:
        """The fusion step's counters, (N, N_OUT) (the ``O_*`` columns)."""
        return self.fstate["out"]

    @property
    def fu_nis(self) -> np.ndarray:
        """The fusion step's NIS, (N, 2) (``NIS_SUM``, ``NIS_LAST``)."""
        return self.fstate["nis"]

    @staticmethod
    def _setup(env) -> np.ndarray:
        setup = np.zeros(1, SK_.SETUP_DTYPE)
        c = setup[0]
        c["dt"], c["h"] = env.dt, env.h
        c["max_depth"], c["attitude_limit"] = env.max_depth, env.attitude_limit
        c["obs_kind"] = OBS_KIND[env.settings["observation"]]
        c["task"] = TASK_KIND[env.task.name]
        so = env.suite._I[2:]
        c["su_counters"] = int(so[len(SK.F_FIELDS) + SK.I_FIELDS.index("counters")])
        c["n_sensors"] = len(env.suite.sensors)
        c["compass_mask"] = sum(1 << i for i, s in enumerate(env.suite.sensors)
                                if s.TYPE == "tcm2")
        c["plant"] = PLANT_KIND[env.settings["plant"]]
        plant = env.hydro_plant
        c["current_gm"] = plant is not None and plant.current_params.model == "gauss_markov"
        return setup

    def _bind(self, i: int, env, fusion: CompiledFusion) -> None:
        """Make the env's arrays views of record ``i`` (their values copied in)."""
        r, dt = self.rec, env.dt
        for thr, tag in ((env.plant_thrusters, "p"), (env.filter_thrusters, "f")):
            r["thrust_" + tag][i], r["target_" + tag][i] = thr.thrust, thr.target
            r["par_" + tag][i] = (thr.forward_max, thr.reverse_max, thr.deadband, thr.scale,
                                  thr.stuck, thr.stuck_value, thr.fail_on, thr.fail_off)
            r["decay_" + tag][i] = thr.decay(dt)
        su = env.suite
        for j, name in enumerate(("normals", "unif")):
            own = getattr(su, "_" + name)
            if len(own) == len(r[name][i]):  # keep the unread numbers (a bound copy goes on alike)
                r[name][i] = own
            else:
                su._pos[j] = len(r[name][i])  # read fresh ones at the next step
        r["sF"][i], r["sI"][i] = su._F, su._I
        if "_c" in env.__dict__:
            r["state"][i] = env.state
        if env.hydro_plant is not None:
            env.hydro_plant.use_row(self.hydro, i)  # its record's values copied in
        self.rebind(i, env, fusion)

    def rebind(self, i: int, env, fusion: CompiledFusion) -> None:
        """Point ``env``'s arrays at record ``i`` and its fusion at row ``i`` of the fusion
        states, as they are (no values copied in): also how a copied vector env
        (deepcopy, pickle: each view copied on its own) re-joins its copied records."""
        r = self.rec
        for thr, tag in ((env.plant_thrusters, "p"), (env.filter_thrusters, "f")):
            thr.thrust, thr.target = r["thrust_" + tag][i], r["target_" + tag][i]
        env._filter_thrust = r["thrust_f"][i:i + 1]
        env._nodes, env._derivs, env._work = r["nodes"][i], r["derivs"][i], r["work"][i]
        su = env.suite
        su.use_buffers(r["sF"][i], r["sI"][i])
        su._normals, su._unif = r["normals"][i], r["unif"][i]
        su.out_sensor, su.out_t = r["out_sensor"][i], r["out_t"][i]
        su.out_value, su.out_valid = r["out_value"][i], r["out_valid"][i].view(np.bool_)
        if "_c" in env.__dict__:
            env.state = r["state"][i]
        if env.hydro_plant is not None:
            env.hydro_plant.use_row(self.hydro, i, copy=False)
        fusion.use_state(self.fstate, i)
        env.health.state = self.hstate[i:i + 1]
        f = env.estimator.__dict__.get("filter")
        if f is not None and "_c" in env.__dict__:
            fusion.bind(f)  # f.x, f.P become views of the row (their values are the row's)
        env._rows, env._row = self, i
        env._views = BoundStep(self, i, env.health.state)

    def load(self, i: int) -> bool:
        """After ``envs[i].reset()``: copy what the reset made new into record ``i``;
        False if its Waypoint target has more waypoints than the records hold (then
        build new records)."""
        env, r = self.envs[i], self.rec
        r["state"][i] = env.state
        env.state = r["state"][i]
        r["consts"][i] = env._c
        r["noise"][i] = env.suite.noise_scale
        r["t"][i] = env.t
        env.estimator._fusion[1].bind(env.estimator.filter)  # its x, P: views of row i
        self.fstate["iso"][i] = env.health.isolated  # the monitor was reset too
        task, kind = env.task, TASK_KIND[env.task.name]
        if kind != SK_.TASK_WP:
            r["tpar"][i] = task.target_params()
            n = len(task.schedule)
            r["sched"][i] = 0.0
            r["sched"][i, :n] = task.schedule
            r["nsched"][i], r["sidx"][i] = n, task.schedule_index
        else:
            wps = task.waypoints
            if len(wps) > r["wps"].shape[1]:
                return False
            r["wps"][i, :len(wps)] = wps
            r["nwp"][i], r["widx"][i] = len(wps), task.index
            r["wlast"][i] = math.nan if task._last_distance is None else task._last_distance
            r["wpos"][i], r["wdone"][i] = task._pos, task.done_success
        r["counters"][i] = [env.counters[k] for k in SK_.COUNTER_NAMES]
        return True

    def load_target(self, i: int) -> None:
        """After ``envs[i].set_target()``: copy the task's new target into record ``i``."""
        task = self.envs[i].task
        k = len(FIELDS[task.name])
        self.rec["tpar"][i, :k] = task.target_params()[:k]

    def refill_rng(self, active) -> None:
        """Refill the random-number rows that would run short this step, each from its
        vehicle's own Generator (as :meth:`SensorSuite.step_arrays` does)."""
        if self.setup[0]["current_gm"]:
            short = active & (self.hydro["pos"] + 2 > N_CURRENT_NORMALS)
            for i in np.flatnonzero(short).tolist():
                self.envs[i].hydro_plant.refill(self.envs[i]._plant_rng)
        SK_.refill_mask(self.rec, self._pos_off, self.need[0], self.need[1], self.refill)
        if not self.refill.any():
            return
        r = self.rec
        for i in np.flatnonzero(self.refill).tolist():
            if not active[i]:
                continue
            rng, flag, si = self.envs[i].np_random, self.refill[i], r["sI"][i]
            if flag & 1:
                rng.standard_normal(out=r["normals"][i])
                si[self._pos_off] = 0
            if flag & 2:
                rng.random(out=r["unif"][i])
                si[self._pos_off + 1] = 0

    def account(self, i: int) -> None:
        """The filter object's step, gate, reset and NIS bookkeeping of vehicle ``i``'s
        step (:func:`kambara_env.fusion.compiled.account`, as the fusion's own step)."""
        v = self.envs[i]._views
        out, nis = v.fu_out.tolist(), v.fu_nis.tolist()
        account(self.envs[i].estimator, out, nis[NIS_SUM], nis[NIS_LAST], v.events)

    def refill_one(self, i: int) -> None:
        """:meth:`refill_rng` for vehicle ``i`` alone (the single env)."""
        env = self.envs[i]
        if env.hydro_plant is not None:
            env.hydro_plant.refill(env._plant_rng)
        su, (nn, nu) = env.suite, self.need
        p_normals, p_unif = su._pos.tolist()
        if p_normals + nn > len(su._normals):
            env.np_random.standard_normal(out=su._normals)
            su._pos[0] = 0
        if p_unif + nu > len(su._unif):
            env.np_random.random(out=su._unif)
            su._pos[1] = 0

    def counters(self, i: int) -> dict[str, int]:
        """Record ``i``'s counters as the env's ``counters`` dict."""
        return dict(zip(SK_.COUNTER_NAMES, self.envs[i]._views.counters.tolist(), strict=True))

    def account_all(self, active) -> None:
        """:meth:`account` for every ``active`` vehicle, the counts gathered in arrays
        and written to the filter objects by :meth:`flush` (no Python per vehicle; a
        vehicle with reset events is accounted at once)."""
        out = self.fu_out
        events = active & (out[:, O_EVENTS] > 0)
        for i in np.flatnonzero(events).tolist():
            self.flush(i)
            self.account(i)
        act = active & ~events
        self.pending += np.where(act[:, None], out, 0)
        nis = self.fu_nis
        self.pending_nis += np.where(act, nis[:, NIS_SUM], 0.0)
        stepped = act & (out[:, O_STEPS] > 0)
        self.last_nis[stepped] = nis[stepped, NIS_LAST]
        self.has_nis |= stepped

    def flush(self, i: int) -> None:
        """Write vehicle ``i``'s pending counts (:meth:`account_all`) to its objects."""
        out = self.pending[i].tolist()
        out[O_ROW] = 0  # (a sample row, not a count)
        account(self.envs[i].estimator, out, float(self.pending_nis[i]),
                float(self.last_nis[i]))  # O_STEPS > 0 exactly when has_nis
        self.pending[i] = 0
        self.pending_nis[i] = 0.0
        self.has_nis[i] = False

    def sync(self, i: int) -> None:
        """Write record ``i``'s time, counters and task progress back to ``envs[i]``."""
        env = self.envs[i]
        env.t = float(self.rec["t"][i])
        env.counters = self.counters(i)
        self.sync_task(i)
        self.flush(i)

    def sync_task(self, i: int) -> None:
        """Write record ``i``'s task progress (DepthHeading, Waypoint) and scheduled
        target changes to its task."""
        kind = self.task_kind
        task, view = self.envs[i].task, self.envs[i]._views
        if kind != SK_.TASK_WP and len(task.schedule):  # its target may have changed
            task.set_target_params(view.tpar)
            task.schedule_index = int(view.sidx[0])
        if kind == SK_.TASK_DH:
            task._xy = view.tpar[2:4].copy()
        elif kind == SK_.TASK_WP:
            task.index = int(view.widx[0])
            last = float(view.wlast[0])
            task._last_distance = None if math.isnan(last) else last
            task._pos = view.wpos.copy()
            task.done_success = bool(view.wdone[0])
