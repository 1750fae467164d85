"""One compiled kernel per control step for the ``kf`` estimator.

:meth:`KambaraEnv._fuse <kambara_env.envs.env.KambaraEnv._fuse>` with the ``kf`` kind fuses
every valid sample of the step at its own time: predict to it, update with the
attitude-compensated measurement of its sensor type, and finally predict to the end of
the control step (:meth:`StateEstimator.predict`, :meth:`StateEstimator._kf_update`).
:func:`fuse_kernel` does exactly that, in one call, through the compiled
:func:`estimators.kernels.kf_predict` and :func:`~estimators.kernels.kf_update`,
with the same gating, NIS bookkeeping and divergence resets as
:class:`estimators.KalmanFilter`.

Intervals: the sensor clocks are periodic, so every interval between two fusion times
is a multiple of one time step ``delta``, the largest step of which every sensor period,
every latency and the control period are integer multiples (:func:`time_grid`). The
transition F, Gamma and Q of the augmented state (bias states appended) are tabulated
for ``k delta``, ``k = 0..K``, with the estimator's own
:meth:`~kambara_env.fusion.estimation.StateEstimator._augmented_interval`, so they are the very
matrices the Python path uses. A suite with no such grid (incommensurate rates) keeps
the Python path; so does a step whose intervals fall off the grid (checked before
anything changes).

Fast pass: where the tabulated F split the states into blocks of at most two (the
linear model couples only each position/angle with its rate; the bias states are
diagonal; :func:`estimators.kernels.block2_layout`, detected once when the tables are
built, header ``I[6]``), the step first runs with
:func:`~estimators.kernels.kf_predict_block2` (O(n^2), the same operations as
``kf_predict``'s sparse branch, so bit for bit the same ``P``) and
:func:`~estimators.kernels.kf_update_unchecked`, checking only that every diagonal of
``P`` stays >= 0 after each call, and one full :func:`~estimators.kernels.kf_health`
(finiteness and Cholesky) at the end of the step. Any sign of trouble (a non-OK
status, a negative or NaN diagonal, a failed final check) restores ``x``/``P`` from the
start of the step and re-runs it with the checked ``kf_predict``/``kf_update`` calls,
so resets, their step numbers and the error codes are those of the checked path. The
one case the fast pass cannot see: a covariance that loses positive semi-definiteness
inside a step with every diagonal >= 0 and regains it by the end of the step (a
rounding pathology; the start-of-step ``P`` has passed the full check).

Packing: the constant tables, the per-sensor parameters and the scratch live in one
float64 and one int64 buffer (views into them), so the kernel call dispatches 13
arguments. Int header: I[0] states, I[1] sensors, I[2] tables (K + 1), I[3] room for
reset events, I[4] Joseph form, I[5] symmetrize, I[6] fast pass (block F), I[8:] the
offsets of ``F_FIELDS + I_FIELDS``.

Caching: the kernel (:mod:`kambara_env.fusion.kernels`) is ``cache=True``, and numba
keys its cache on that file only; after a change to :mod:`estimators.kernels` delete
``kambara_env/__pycache__/fusion_kernels.*.nb*``
(or touch this file) so the kernel is rebuilt with the new filter kernels.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from estimators import kernels as _k
from estimators._common import ResetEvent, gate_threshold
from kambara_env import _packing as packing
from kambara_env.fusion.kernels import (  # noqa: F401  (re-exported)
    _K_TOL,
    C_DELTA,
    C_G,
    C_INV_MASS,
    C_LAST_NIS,
    C_NIS_SUM,
    ERR_OFF_GRID,
    ERR_U_NONFINITE,
    ERR_Z_NONFINITE,
    F_FIELDS,
    GRID_RTOL,
    I_FIELDS,
    MAX_DIM,
    MAX_TABLE,
    N_CONSTS,
    N_HEAD,
    N_OUT,
    O_DOF,
    O_EVENTS,
    O_GATED,
    O_RESETS,
    O_ROW,
    O_STEPS,
    O_UPDATES,
    fuse_kernel,
)
from kambara_env.sensors import _kernels as SK
from kambara_env.vehicle.dynamics import DDX_ROWS, N_STATE, N_THRUST

_EMPTY = np.zeros(0)


def field_shapes(n: int, n_sensors: int, k1: int, cap: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the packed fields (``n`` states, ``k1`` tables, ``cap`` reset events)."""
    s, d = n_sensors, MAX_DIM
    return {"ftab": (k1, n, n), "qtab": (k1, n, n), "gb0": (k1, n, N_THRUST),
            "gd": (k1, n, 3), "hbase": (s, d, n), "rbase": (s, d, d), "fbias": (s, d),
            "mount": (s, 3), "aang": (3, N_STATE), "bang": (3, N_THRUST),
            "gates": (d + 1,), "consts": (N_CONSTS,), "xinit": (n,), "p0r": (n, n),
            "xgood": (n,), "work": (3, n, n), "bmat": (n, N_THRUST), "zb": (d,),
            "hb": (d * n,), "rb": (d * d,), "db": (d * N_THRUST,), "yb": (d,),
            "sb": (d * d,), "kb": (n * d,), "rot4": (4, 3, 3), "xsave": (n,),
            "psave": (n, n),
            "typ": (s,), "dims": (s,), "nb": (s,), "bch": (s, d), "bcol": (s, d),
            "hoff": (s,), "out": (N_OUT,), "events": (cap, 3), "blk": (n, 2)}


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


class CompiledFusion:
    """The packed tables of one :class:`~kambara_env.fusion.estimation.StateEstimator` (``kf``)
    for one control period; :meth:`fuse` runs one step. Build with :meth:`build`."""

    def __init__(self, est, dt: float, delta: float, k: int):
        suite, model = est.suite, est._model
        n, ns = est.n, len(suite.sensors)
        self.dt, self.delta, self.K = float(dt), float(delta), int(k)
        self.n = n
        self._cap = 0
        self._n_sensors = ns
        self._alloc(est, max(64, 2 * len(suite.out_t) + 2))
        v = self._views
        b_nd = model.b.copy()
        b_nd[list(DDX_ROWS)] = 0.0
        for j in range(k + 1):
            Fa, Ga, Qa = est._augmented_interval(round(j * self.delta, 12))
            v["ftab"][j], v["qtab"][j] = Fa, Qa
            v["gb0"][j] = Ga @ b_nd
            v["gd"][j] = Ga[:, list(DDX_ROWS)]
        hoff = 0
        for i, sensor in enumerate(suite.sensors):
            d = sensor.dim
            v["typ"][i], v["dims"][i] = sensor.CODE, d
            H = np.zeros((d, n))
            H[:, :N_STATE] = est._kf_H[i]
            cols, chans = est.bias_states[i], est._bias_channels[i]
            H[chans, cols] = 1.0
            v["hbase"][i, :d] = H
            v["rbase"][i, :d, :d] = est._R[i]
            v["fbias"][i, :d] = sensor.filter_bias
            v["mount"][i] = sensor.sp[SK.P_R:SK.P_R + 3]
            v["nb"][i] = len(chans)
            v["bch"][i, :len(chans)] = chans
            v["bcol"][i, :len(chans)] = cols
            v["hoff"][i] = hoff
            hoff += d
        blk = _k.block2_layout(list(v["ftab"]))
        self._I[6] = 0 if blk is None else 1
        if blk is not None:
            v["blk"][:] = blk
        rows = [r + 1 for r in (6, 8, 10)]
        v["aang"][:] = model.a[rows]
        v["bang"][:] = model.b[rows]
        v["consts"][C_INV_MASS] = model.inv_mass
        v["consts"][C_G] = model.gravity[2]
        v["consts"][C_DELTA] = self.delta
        self._gate_p = object()  # the gate probability the thresholds were made for
        self._x_initial = None  # the filter whose x0 / P0_reset are loaded

    @classmethod
    def build(cls, est, dt: float) -> CompiledFusion | None:
        """The tables for ``est`` at control period ``dt``, or None (no grid, not kf)."""
        if est.kind != "kf":
            return None
        sensors = est.suite.sensors
        grid = time_grid([1.0 / s.rate_hz for s in sensors], dt,
                         [s.latency_s for s in sensors])
        if grid is None:
            return None
        return cls(est, dt, *grid)

    def _alloc(self, est, cap: int) -> None:
        """(Re)allocate the packed buffers with room for ``cap`` reset events per step."""
        shapes = field_shapes(self.n, self._n_sensors, self.K + 1, cap)
        f_off, i_off, f_len, i_len = packing.layout(shapes, F_FIELDS, I_FIELDS, N_HEAD)
        F, I = np.zeros(f_len), np.zeros(i_len, np.int64)
        I[0], I[1], I[2], I[3] = self.n, self._n_sensors, self.K + 1, cap
        I[8:N_HEAD] = np.concatenate([f_off, i_off])
        views = packing.views(F, I, shapes, F_FIELDS, I_FIELDS, I[8:N_HEAD])
        if self._cap:  # keep the constant part (and the filter flags of the header)
            I[4:8] = self._I[4:8]
            for name, view in self._views.items():
                if name != "events":
                    view_new = views[name]
                    view_new[...] = view
        self._F, self._I, self._views, self._cap = F, I, views, cap

    def _bind(self, f) -> None:
        """Load what belongs to the filter object (a reset makes a new one)."""
        v = self._views
        v["xinit"][:] = f._x_initial
        v["p0r"][:] = f.P0_reset
        self._I[4] = 1 if f.joseph else 0
        self._I[5] = 1 if f.symmetrize else 0
        if f.gate_probability != self._gate_p:
            for dof in range(1, MAX_DIM + 1):
                v["gates"][dof] = (np.inf if f.gate_probability is None
                                   else gate_threshold(dof, f.gate_probability))
            self._gate_p = f.gate_probability
        self._x_initial = f._x_initial

    def fuse(self, est, t: float, thrust: np.ndarray, n: int, sensor_idx, times, values,
             valid, held=None) -> bool:
        """One control step [t, t + dt) on ``est.filter``; False (nothing changed) when a
        step falls off the grid. ``held`` (optional) receives every valid sample at the
        sensor's offset in the concatenated outputs (zero-order hold)."""
        f = est.filter
        if f._x_initial is not self._x_initial or f.gate_probability != self._gate_p:
            self._bind(f)
        if 2 * n + 2 > self._cap:
            self._alloc(est, 2 * n + 2)
        code = fuse_kernel(t, self.dt, thrust, n, sensor_idx, times, values, valid, f.x, f.P,
                           _EMPTY if held is None else held, self._F, self._I)
        if code == ERR_OFF_GRID:
            return False
        gated, resets, steps, n_events, updates, dof, row, _ = self._views["out"].tolist()
        if code == ERR_U_NONFINITE:
            raise ValueError(f"u has non-finite entries: {thrust!r}")
        if code == ERR_Z_NONFINITE:
            raise ValueError(f"z has non-finite entries: sample {row} of sensor "
                             f"{int(sensor_idx[row])}: {values[row]!r}")
        consts = self._views["consts"]
        if steps:
            f.nis = float(consts[C_LAST_NIS])
        if n_events:
            for count, step, status in self._views["events"][:n_events].tolist():
                f.resets.append(ResetEvent(f.n_steps + count, "update" if step else "predict",
                                           _k.STATUS_TEXT[status]))
            f.n_resets += resets
        f.n_steps += steps
        if gated:
            f.n_gated += gated
        if updates:
            est.nis_sum += float(consts[C_NIS_SUM])
            est.nis_dof += dof
            est.n_updates += updates
        return True

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_views"] = None  # rebuilt from the buffers on unpickling
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.use_buffers(self._F, self._I)

    def use_buffers(self, F: np.ndarray, I: np.ndarray) -> None:
        """Keep the packed tables and state in ``F``/``I`` (same layout and contents):
        the vector env points each vehicle's fusion at a row of its stacked buffers."""
        shapes = field_shapes(self.n, self._n_sensors, self.K + 1, self._cap)
        self._views = packing.views(F, I, shapes, F_FIELDS, I_FIELDS, I[8:N_HEAD])
        self._F, self._I = F, I
        self._x_initial = None  # re-bind on the next step (the filter was copied too)


