"""One compiled kernel per control step for the ``kf`` estimator.

:func:`kambara_env.envs.python_step.fuse` with the ``kf`` kind fuses
every valid sample of the step at its own time: predict to it, update with the
attitude-compensated measurement of its sensor type, and finally predict to the end of
the control step (:meth:`StateEstimator.predict`, :meth:`StateEstimator._kf_update`).
:func:`fuse_kernel` does exactly that, in one call, with block predicts and updates
through the Cholesky factor of S (:mod:`kambara_env.fusion.update_kernels`): the same
estimate and covariance to rounding, and the same gating, NIS bookkeeping and
divergence resets as :class:`estimators.KalmanFilter`.

Intervals: the sensor clocks are periodic, so every interval between two fusion times
is a multiple of one time step ``delta``, the largest step of which every sensor period,
every latency and the control period are integer multiples (:func:`time_grid`). The
transition F, Gamma and Q of the augmented state (bias states appended) are tabulated
for ``k delta``, ``k = 0..K``, with the estimator's own
:meth:`~kambara_env.fusion.estimation.StateEstimator._augmented_interval`, so they are the very
matrices the Python path uses. A suite with no such grid (incommensurate rates) keeps
the Python path; so does a step whose intervals fall off the grid (checked before
anything changes).

The kernel (:mod:`kambara_env.fusion.kernels`, update in
:mod:`kambara_env.fusion.update_kernels`) takes two records
(:mod:`kambara_env.fusion.records`): the tables, read only and shareable between
vehicles, and the states, one record per vehicle. A
:class:`CompiledFusion` owns a table set and a row of a state (its own one-row state,
or a vector env's, :meth:`CompiledFusion.use_state`); while it is bound to a filter the
filter's ``x`` and ``P`` are views of that row.

Caching: the kernels are ``cache=True``; numba keys each cache on its own file, so
after a change to :mod:`estimators.kernels` delete ``kambara_env/fusion/__pycache__/*.nb*``
(or touch the fusion kernel files) so the kernels are rebuilt.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from estimators import kernels as _k
from estimators._common import ResetEvent, gate_threshold
from kambara_env.fusion.adaptive_noise import config_array
from kambara_env.fusion.kernels import (  # noqa: F401  (re-exported)
    _K_TOL,
    GRID_RTOL,
    MAX_TABLE,
    fuse_kernel,
)
from kambara_env.fusion.model_error import coherence_factors
from kambara_env.fusion.process_noise import THRUST_DIRECTION, white_noise
from kambara_env.fusion.records import (  # noqa: F401  (re-exported)
    C_DELTA,
    C_G,
    C_INV_MASS,
    ERR_BAD_STATE,
    ERR_OFF_GRID,
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    FLAG_JOSEPH,
    MAX_DIM,
    N_OUT,
    NIS_LAST,
    NIS_SUM,
    O_DOF,
    O_EVENTS,
    O_GATED,
    O_RESETS,
    O_ROW,
    O_STEPS,
    O_UPDATES,
    state_dtype,
    tables_dtype,
)
from kambara_env.fusion.settings import ACCEL_COUPLING
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import DDX_ROWS, N_STATE, N_THRUST

_EMPTY = np.zeros(0)


def new_state(N: int, n: int, cap: int, n_sensors: int = 16) -> np.ndarray:
    """Zeroed states (:func:`~kambara_env.fusion.records.state_dtype`) for ``N`` vehicles of
    ``n`` states with room for ``cap`` reset events and samples per step and
    ``n_sensors`` sensors (no sensor isolated)."""
    st = np.zeros(N, state_dtype(n, cap, n_sensors))
    st["n"] = n
    st["rot_at"] = np.nan  # no rotation computed yet
    return st


def bad_state_message(states, v: int) -> str:
    """The error for a state record whose ``n`` is not its number of states
    (``ERR_BAD_STATE``)."""
    return (f"fusion state of vehicle {v}: field 'n' = {int(states['n'][v])}, expected "
            f"{states['x'].shape[1]} (the number of states; build the records with "
            "new_state, which sets it)")


def _blocks(ftab) -> np.ndarray:
    """The diagonal blocks (a, b) of the tabulated F (b = -1: a block of one), or an
    empty (0, 2) array when F has no such structure (the dense predict)."""
    blk = _k.block2_layout(list(ftab))
    if blk is None:
        return np.zeros((0, 2), np.int64)
    return np.array([(a, b) for i, (a, b) in enumerate(blk.tolist()) if a == i],
                    np.int64).reshape(-1, 2)


def build_tables(est, delta: float, k: int) -> np.ndarray:
    """The tables (one record of :func:`~kambara_env.fusion.records.tables_dtype`) of
    ``est`` (kf) on the grid ``j delta``, ``j = 0..k``:
    F, Gamma, Q of the augmented state from the estimator's own
    :meth:`~kambara_env.fusion.estimation.StateEstimator._augmented_interval`, so they are
    the very matrices the Python path uses."""
    suite, model, n = est.suite, est._model, est.n
    ns, d = len(suite.sensors), MAX_DIM
    z, i8 = np.zeros, np.int64
    b_nd = model.b.copy()
    b_nd[list(DDX_ROWS)] = 0.0
    ftab, qtab, gb0, gd = z((k + 1, n, n)), z((k + 1, n, n)), z((k + 1, n, N_THRUST)), \
        z((k + 1, n, 3))
    qadd, qthr = z((k + 1, n, n)), z((k + 1, n, n))
    for j in range(k + 1):
        h = round(j * delta, 12)
        Fa, Ga, Qa = est._augmented_interval(h)
        ftab[j], qtab[j], gb0[j], gd[j] = Fa, Qa, Ga @ b_nd, Ga[:, list(DDX_ROWS)]
        qadd[j] = white_noise(n, h, est.settings.q_adapt_max)
        qthr[j] = white_noise(n, h, est.settings.q_thrusting)
    hbase, rbase, fbias, mount = z((ns, d, n)), z((ns, d, d)), z((ns, d)), z((ns, 3))
    qd, qv, qrot = z((ns, d)), z((ns, d)), np.full(ns, -1, i8)
    typ, dims, nb, hoff = z(ns, i8), z(ns, i8), z(ns, i8), z(ns, i8)
    bch, bcol = z((ns, d), i8), z((ns, d), i8)
    offset = 0
    for i, sensor in enumerate(suite.sensors):
        m = sensor.dim
        typ[i], dims[i], hoff[i] = sensor.CODE, m, offset
        offset += m
        H = np.zeros((m, n))
        H[:, :N_STATE] = est._kf_H[i]
        cols, chans = est.bias_states[i], est._bias_channels[i]
        H[chans, cols] = 1.0
        hbase[i, :m], rbase[i, :m, :m] = H, est._R[i]
        fbias[i, :m], mount[i] = sensor.filter_bias, sensor.sp[SK.P_R:SK.P_R + 3]
        nb[i] = len(chans)
        if est._quantum[i] is not None:
            qd[i, :m], qv[i, :m] = est._quantum[i]
            if est.kind == "kf":
                qrot[i] = est.KF_ROTATED.get(sensor.TYPE, -1)
        bch[i, :len(chans)], bcol[i, :len(chans)] = chans, cols
    rows = [r + 1 for r in (6, 8, 10)]
    st = est.settings
    consts = np.array([model.inv_mass, model.gravity[2], delta, st.q_thrusting,
                       st.plant_step_s, float(est.kind != "kf"),
                       float(est.kind == "kf" and st.linear_error == "on")])
    blocks = _blocks(ftab)
    tab = np.zeros(1, tables_dtype(n, ns, k + 1))
    fields = dict(ftab=ftab, qtab=qtab, gb0=gb0, gd=gd, nblocks=len(blocks), hbase=hbase,
                  rbase=rbase, fbias=fbias, qd=qd, qv=qv, qrot=qrot, mount=mount,
                  aang=model.a[rows], bang=model.b[rows], typ=typ, dims=dims, nb=nb,
                  bch=bch, bcol=bcol, hoff=hoff, consts=consts, c=est._c,
                  mefac=coherence_factors(model.a, st.plant_step_s, st.model_error_time_s),
                  tdir=THRUST_DIRECTION.index(est.settings.thrust_direction),
                  acoup=ACCEL_COUPLING.index(est.settings.accel_coupling),
                  qadd=qadd, aqc=config_array(est.settings), qthr=qthr)
    for name, value in fields.items():
        tab[name][0] = value
    tab["blocks"][0, :len(blocks)] = blocks
    return tab


def time_grid(periods, control_period: float, latencies=()) -> tuple[float, int] | None:
    """(delta, K): the largest step of which every period, latency and the control period
    are integer multiples (within :data:`GRID_RTOL`), and the number of steps in a
    control period plus the longest latency; ``None`` if there is no such step (or it
    needs more than :data:`MAX_TABLE` table entries)."""
    values = [float(p) for p in periods] + [float(control_period)]
    values += [float(v) for v in latencies if v > 0]
    fracs = []
    for v in values:
        if not (math.isfinite(v) and v > 0):
            return None
        f = Fraction(v).limit_denominator(1_000_000)
        if f <= 0 or abs(float(f) - v) > GRID_RTOL * v:
            return None
        fracs.append(f)
    den = 1
    for f in fracs:
        den = den * f.denominator // math.gcd(den, f.denominator)
    g = 0
    for f in fracs:
        g = math.gcd(g, f.numerator * (den // f.denominator))
    delta = Fraction(g, den)
    for v in values:
        q = v / float(delta)
        if abs(q - round(q)) > GRID_RTOL * max(1.0, q):
            return None
    lat = max([float(v) for v in latencies if v > 0] + [0.0])
    k = int(round(float(control_period) / float(delta))) + int(math.ceil(lat / float(delta)
                                                                      - 1e-9))
    if k > MAX_TABLE:
        return None
    return float(delta), k


def account(est, out, nis_sum: float, nis_last: float, events=None) -> None:
    """The filter bookkeeping of fused steps, written to ``est`` and its filter (the one
    place for it: :meth:`CompiledFusion.fuse` after its kernel, and the compiled env step
    through :mod:`kambara_env.envs.step_buffers`): ``out`` the ``O_*`` counts (of one step,
    or summed over several without reset events), ``nis_sum`` the accepted updates' NIS
    sum, ``nis_last`` the last update's NIS (used when ``out[O_STEPS]`` > 0), ``events``
    the step's reset events (``out[O_EVENTS]`` rows)."""
    f = est.filter
    steps, n_events = out[O_STEPS], out[O_EVENTS]
    if steps:
        f.nis = nis_last
    if n_events:
        for count, step, status in events[:n_events].tolist():
            f.resets.append(ResetEvent(f.n_steps + count, "update" if step else "predict",
                                       _k.STATUS_TEXT[status]))
    f.n_resets += out[O_RESETS]
    f.n_steps += steps
    f.n_gated += out[O_GATED]
    if out[O_UPDATES]:
        est.nis_sum += nis_sum
        est.nis_dof += out[O_DOF]
        est.n_updates += out[O_UPDATES]


class CompiledFusion:
    """The tables of one :class:`~kambara_env.fusion.estimation.StateEstimator` (``kf``) for
    one control period and the state row it fuses into; :meth:`fuse` runs one step.
    Build with :meth:`build`."""

    kernel = staticmethod(fuse_kernel)
    """The step kernel; a subclass for other filters brings its own, with its records."""
    _build_tables = staticmethod(build_tables)
    _new_state = staticmethod(new_state)

    def __init__(self, est, dt: float, delta: float, k: int):
        self.dt, self.delta, self.K = float(dt), float(delta), int(k)
        self.n, self.n_sensors = est.n, len(est.suite.sensors)
        self.tables = self._build_tables(est, self.delta, self.K)
        self.state, self.row = self._new_state(1, self.n,
                                               max(64, 2 * len(est.suite.out_t) + 2),
                                               self.n_sensors), 0
        self._bound = None  # the filter whose x, P are views of the row
        self._gate_p = object()  # the gate probability the thresholds were made for

    @classmethod
    def build(cls, est, dt: float) -> CompiledFusion | None:
        """The tables for ``est`` at control period ``dt``, or None (no grid, not kf)."""
        if est.kind != "kf":
            return None
        return cls._on_time_grid(est, dt)

    @classmethod
    def _on_time_grid(cls, est, dt: float):
        """``cls(est, dt, delta, K)`` on the sensors' common time grid, or None."""
        sensors = est.suite.sensors
        grid = time_grid([1.0 / s.rate_hz for s in sensors], dt,
                         [s.latency_s for s in sensors])
        if grid is None:
            return None
        return cls(est, dt, *grid)

    @staticmethod
    def shared_tables(fusions) -> np.ndarray:
        """The one table set of several vehicles' fusions (a ValueError names the first
        table that differs: then the vehicles cannot share one)."""
        first = fusions[0].tables
        for i, f in enumerate(fusions[1:], start=1):
            for name in first.dtype.names:
                if not np.array_equal(first[name], f.tables[name]):
                    raise ValueError(f"fusion table '{name}' of vehicle {i} differs from "
                                     "vehicle 0's; expected one filter model for all")
        return first

    @property
    def cap(self) -> int:
        """Room for reset events per step."""
        return self.state["events"].shape[1]

    def use_state(self, state: np.ndarray, row: int) -> None:
        """Fuse into row ``row`` of ``state`` (a vector env's state of N vehicles); the
        filter is bound to it on the next step."""
        self.state, self.row, self._bound = state, row, None

    def grow(self, cap: int) -> None:
        """A one-row state with room for ``cap`` reset events, keeping the row's contents."""
        old, v = self.state, self.row
        new = self._new_state(1, self.n, cap, self.n_sensors)
        for name in old.dtype.names:
            if name not in ("events", "snis", "scode"):
                new[name][0] = old[name][v]
        self.state, self.row = new, 0
        if self._bound is not None:
            self._bound.x, self._bound.P = new["x"][0], new["P"][0]
            self._bound.adapt = new["aq"][0]

    def bind(self, f) -> None:
        """Load what belongs to the filter object (a reset makes a new one) into the row,
        and make its ``x`` and ``P`` views of the row."""
        st, v = self.state, self.row
        st["x"][v], st["P"][v] = f.x, f.P
        f.x, f.P = st["x"][v], st["P"][v]
        st["aq"][v] = f.adapt
        f.adapt = st["aq"][v]
        st["xinit"][v], st["p0r"][v] = f._x_initial, f.P0_reset
        st["flags"][v, FLAG_JOSEPH] = 1 if getattr(f, "joseph", True) else 0
        for dof in range(1, MAX_DIM + 1):
            st["gates"][v, dof] = (np.inf if f.gate_probability is None
                                else gate_threshold(dof, f.gate_probability))
        self._gate_p = f.gate_probability
        self._bound = f

    def fuse(self, est, t: float, thrust: np.ndarray, n: int, sensor_idx, times, values,
             valid, held=None, health=None) -> bool:
        """One control step [t, t + dt) on ``est.filter``; False (nothing changed) when a
        step falls off the grid. ``held`` (optional) receives every valid sample at the
        sensor's offset in the concatenated outputs (zero-order hold). ``health``
        (optional, :class:`~kambara_env.fusion.health.HealthMonitor`) sets which sensors
        are isolated and takes the step's per-sample NIS afterwards."""
        f = est.filter
        if f is not self._bound or f.gate_probability != self._gate_p:
            self.bind(f)
        if 2 * n + 2 > self.cap:
            self.grow(2 * n + 2)
        st, v = self.state, self.row
        if health is not None:
            st["iso"][v] = health.isolated
        code = self.kernel(self.tables, st, v, t, self.dt, thrust, n, sensor_idx, times,
                           values, valid, _EMPTY if held is None else held)
        if code == ERR_OFF_GRID:
            return False
        if code == ERR_BAD_STATE:
            raise ValueError(bad_state_message(st, v))
        rec = st[v]
        if code == ERR_U_NONFINITE:
            raise ValueError(f"u has non-finite entries: {thrust!r}")
        if code == ERR_Z_NONFINITE:
            row = int(rec["out"][O_ROW])
            raise ValueError(f"z has non-finite entries: sample {row} of sensor "
                             f"{int(sensor_idx[row])}: {values[row]!r}")
        out = rec["out"].tolist()
        account(est, out, float(rec["nis"][NIS_SUM]), float(rec["nis"][NIS_LAST]),
                rec["events"])
        if health is not None:
            health.step(n, sensor_idx, values, st["snis"][v], st["scode"][v], out[O_RESETS],
                        st["P"][v], st["iso"][v])
        return True

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_bound"] = None  # a copied filter has its own x, P: bind it again
        return state
