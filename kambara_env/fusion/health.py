"""Fault detection and isolation from the filter's own signals (no truth).

The monitor watches every sample the estimator is given, accepted or not, and answers
two questions after every control step: is a sensor lying, and has the filter lost its
way? It works the same for every estimator: the ``kf``'s compiled step calls
:func:`health_update` inside the step kernel, every other path (``kf``/``ekf``/``ukf`` in
Python, ``complementary``, user estimators) calls it through :meth:`HealthMonitor.step`
with the NIS each ``update`` reported (:class:`~kambara_env.fusion.protocol.UpdateResult`).

Per sensor, over a sliding window of the last ``K = round(window_s / dt)`` control
steps (a time window of ``window_s`` seconds at step granularity):

* ``nis_window``: the sum of the NIS of ALL its samples in the window (fused, gated by the
  filter, or only tested while isolated); ``window_dof``: their degrees of freedom. For a
  consistent filter the innovations are white, so the sum is chi-square with
  ``window_dof`` degrees of freedom.
* the test: ``p_value = 1 - F(s)`` (F: the chi-square CDF of ``window_dof``, scipy);
  the flag uses the same test on the window without its largest sample (the sum minus
  that sample's NIS, on ``window_dof - dim`` dof), so that a single outlier, which the
  gate removes, is not called a fault; it fails when that p-value is below
  ``false_alarm``, i.e. the sum is above the upper ``false_alarm`` quantile. With
  ``lower_tail`` it is two-sided,
  ``p_value = 2 min(F(s), 1 - F(s))`` (a sum below the lower ``false_alarm / 2``
  quantile fails too: a stuck sensor's innovations shrink while the filter believes R).
* ``consecutive_rejections``: samples in a row whose NIS exceeded the per-sample gate
  (``chi2.ppf(gate_probability, dim)``; the filter's ``gate_probability``, 0.9999 where it
  has none), whether the filter rejected them or they were only tested.
* ``fault``: the test failed, or ``consecutive_rejections >= max_rejections``, or the
  sensor has delivered no valid sample for its silence limit (a dropout burst, a TCM2
  field out of range: silence is a fault the NIS cannot show): ``m + 0.5`` sample
  periods, ``m`` the fewest lost samples in a row as rare as ``false_alarm`` at the
  sensor's design dropout rate, at most ``max_silent_periods``
  (:func:`~kambara_env.fusion.health_settings.silence_periods`).
  A window with no sample keeps the previous flag otherwise: no evidence, no change. No flag is
  raised in the first ``settle_s`` seconds after a reset (the filter's start-up
  transient, :class:`HealthSettings`).

Isolation (``isolate``, default on), at step granularity: the flags decided at the end
of step k apply from step k + 1. A sensor is isolated when the evidence is against its
recent samples one by one, not only against the window: ``consecutive_rejections >=
max_rejections`` (a bias step) or a frozen output (stuck). Its samples are still given
to the filter's test (the innovation and NIS at the current estimate) but not fused; it
is re-admitted at the end of the first step where neither holds and its window test
passes: one sample inside the gate is not enough, because while the sensor is out the
covariance of the states only it observes grows until a bias that persists passes the
gate, and fusing it then would absorb the bias (the filter follows it, its NIS looks
fine, the estimate sits hundreds of sigma off with no flag). A window failure alone
(outliers the gate already removes, or a model mismatch
such as a weak thruster, which makes the compass disagree with the filter's yaw model)
flags the sensor but keeps it fused: isolating the only heading sensor for that would
leave the heading to the wrong model. Every change of ``fault`` or ``isolated`` counts
one in ``transitions``.

Filter level, ``diverged`` with a ``reason`` (the reasons that hold, joined by "; "):
every sensor is flagged; the covariance has a non-finite or negative diagonal; a
divergence reset happened within the window; the window NIS of the sensors not flagged,
summed, is above its upper chi-square quantile (after ``settle_s``).

Settings: ``estimator_config={"health": {...}}`` with the fields of
:class:`HealthSettings` (the ``health`` key is the env's, never passed to the estimator).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import special, stats

from kambara_env.fusion.health_settings import (  # noqa: F401 (re-exported)
    HEALTH_KEY,
    HealthSettings,
    design_dropout,
    silence_periods,
    split_config,
)
from kambara_env.sensors._kernels import MAX_DIM

DEFAULT_GATE = 0.9999
"""Per-sample gate probability of ``consecutive_rejections`` when the filter has none."""

# per-sample codes (what the fusion reports for sample row r)
S_NONE, S_REJECTED, S_FUSED = -1, 0, 1
"""No sample (invalid row), a sample not fused (gated, isolated, or a reset), a sample
fused into the estimate."""

R_ALL_FLAGGED, R_COVARIANCE, R_RESET, R_NIS = 1, 2, 4, 8
REASONS = ((R_ALL_FLAGGED, "every sensor is flagged"),
           (R_COVARIANCE, "covariance has a non-finite or negative diagonal"),
           (R_RESET, "divergence reset within the window"),
           (R_NIS, "window NIS of the fused sensors above its chi-square quantile"))
SENSOR_KEYS = ("accepted", "rejected", "nis_window", "window_dof", "p_value",
               "consecutive_rejections", "fault", "isolated", "transitions")
"""The keys of ``info["health"]["sensors"][name]``."""


def tables_dtype(n_sensors: int, n_dof: int) -> np.dtype:
    """The monitor's constants: per-sensor dims and frozen-output limits, the window
    length, the chi-square quantiles of every window dof ``0..n_dof``, the per-sample
    gates."""
    s, i8, f8 = n_sensors, np.int64, np.float64
    return np.dtype([
        ("n_sensors", i8), ("K", i8), ("max_run", i8), ("isolate", i8), ("settle", i8),
        ("dims", i8, (s,)), ("max_frozen", i8, (s,)), ("max_silent", i8, (s,)),
        ("hi", f8, (n_dof + 1,)), ("lo", f8, (n_dof + 1,)),  # upper, lower quantiles
        ("gate", f8, (MAX_DIM + 1,)),  # per-sample gate by dim
    ], align=True)


def state_dtype(n_sensors: int, k: int) -> np.dtype:
    """One vehicle's monitor state (counts since reset, the window ring, the flags)."""
    s, i8, f8 = n_sensors, np.int64, np.float64
    return np.dtype([
        ("accepted", i8, (s,)), ("rejected", i8, (s,)), ("run", i8, (s,)),
        ("transitions", i8, (s,)), ("fault", i8, (s,)), ("isolated", i8, (s,)),
        ("ring_nis", f8, (k, s)), ("ring_dof", i8, (k, s)), ("ring_res", i8, (k,)),
        ("ring_max", f8, (k, s)),  # the largest sample NIS of each step
        ("pos", i8), ("win_nis", f8, (s,)), ("win_dof", i8, (s,)),
        ("step_nis", f8), ("step_dof", i8), ("diverged", i8), ("reason", i8),
        ("steps", i8), ("frozen", i8, (s,)), ("last", f8, (s, MAX_DIM)),
        ("silent", i8, (s,)),  # control steps since the sensor's last valid sample
    ], align=True)


def build_tables(settings: HealthSettings, dims, rates_hz, dt: float,
                 gate_probability: float | None, dropout=None) -> np.ndarray:
    """The one-record tables for sensors of ``dims`` sampled at ``rates_hz`` with control
    period ``dt`` and design dropout probabilities ``dropout`` (None: none drop; the
    silence limits, :func:`silence_periods`); quantiles from scipy's chi-square, up to
    the most dof a window of every sensor can hold."""
    k = max(1, int(round(settings.window_s / dt)))
    per_step = [int(d) * (int(math.ceil(r * dt)) + 2) for d, r in zip(dims, rates_hz,
                                                                      strict=True)]
    n_dof = k * max(1, sum(per_step))
    tab = np.zeros(1, tables_dtype(len(dims), n_dof))
    t = tab[0]
    t["n_sensors"], t["K"] = len(dims), k
    t["max_run"], t["isolate"] = int(settings.max_rejections), int(bool(settings.isolate))
    t["settle"] = int(math.ceil(settings.settle_s / dt - 1e-9))
    t["dims"] = np.asarray(dims, np.int64)
    frozen = settings.max_frozen_s
    t["max_frozen"] = [0 if not frozen else max(2, int(math.ceil(frozen * r)))
                       for r in rates_hz]
    drops = [0.0] * len(dims) if dropout is None else dropout
    quiet = [silence_periods(settings, p) for p in drops]
    t["max_silent"] = [0 if not q else max(1, int(math.ceil(q / (r * dt) - 1e-9)))
                       for q, r in zip(quiet, rates_hz, strict=True)]
    d = np.arange(1, n_dof + 1)
    t["hi"][0], t["lo"] = math.inf, -math.inf
    if settings.lower_tail:
        a = settings.false_alarm / 2
        t["hi"][1:], t["lo"][1:] = stats.chi2.isf(a, d), stats.chi2.ppf(a, d)
    else:
        t["hi"][1:] = stats.chi2.isf(settings.false_alarm, d)
    g = DEFAULT_GATE if gate_probability is None else gate_probability
    t["gate"][0] = math.inf
    t["gate"][1:] = stats.chi2.ppf(g, np.arange(1, MAX_DIM + 1))
    return tab


@numba.njit(cache=True)
def _frozen(tab, st, i, values, r):
    """Count a sample equal (every output, bit for bit) to the sensor's previous one."""
    same = True
    for j in range(tab.dims[i]):
        if values[r, j] != st.last[i, j]:
            same = False
        st.last[i, j] = values[r, j]
    st.frozen[i] = st.frozen[i] + 1 if same else 0


@numba.njit(cache=True)
def _record_samples(tab, st, n, sensor_idx, values, snis, scode, resets):
    """Counts and this step's slot of the window rings from the step's samples."""
    s, pos = tab.n_sensors, st.pos
    for i in range(s):
        st.ring_nis[pos, i], st.ring_dof[pos, i], st.ring_max[pos, i] = 0.0, 0, 0.0
    st.ring_res[pos] = resets
    st.step_nis, st.step_dof = 0.0, 0
    for i in range(s):
        st.silent[i] += 1
    for r in range(n):
        c = scode[r]
        if c == S_NONE:
            continue
        i = sensor_idx[r]
        st.silent[i] = 0
        d, v = tab.dims[i], snis[r]
        _frozen(tab, st, i, values, r)
        if c == S_FUSED:
            st.accepted[i] += 1
        else:
            st.rejected[i] += 1
        if not math.isfinite(v):
            continue  # no innovation statistic: no evidence either way
        if v > tab.gate[d]:
            st.run[i] += 1
        else:
            st.run[i] = 0
        st.ring_nis[pos, i] += v
        st.ring_dof[pos, i] += d
        st.ring_max[pos, i] = max(st.ring_max[pos, i], v)
        st.step_nis += v
        st.step_dof += d
    st.pos = (pos + 1) % tab.K


@numba.njit(cache=True)
def _window_test(tab, nis, dof):
    """True if a window sum ``nis`` over ``dof`` dof fails the test (``hi``/``lo``)."""
    if dof <= 0:
        return False
    d = min(dof, tab.hi.shape[0] - 1)
    return nis > tab.hi[d] or nis < tab.lo[d]


@numba.njit(cache=True)
def _sensor_flags(tab, st, i, settled):
    """(fault, isolate) of sensor ``i`` from its window, rejection run and frozen count;
    returns the window NIS, dof and largest sample NIS of its samples too."""
    w, wd, wmax = 0.0, 0, 0.0
    for k in range(tab.K):
        w += st.ring_nis[k, i]
        wd += st.ring_dof[k, i]
        wmax = max(wmax, st.ring_max[k, i])
    if not settled:
        return 0, 0, w, wd, wmax
    stuck = tab.max_frozen[i] > 0 and st.frozen[i] >= tab.max_frozen[i]
    hard = stuck or st.run[i] >= tab.max_run  # evidence against every recent sample
    if tab.max_silent[i] > 0 and st.silent[i] >= tab.max_silent[i]:
        return 1, st.isolated[i], w, wd, wmax  # silent: nothing to fuse or to isolate
    if wd == 0 and not hard:  # no evidence: keep the flags
        return st.fault[i], st.isolated[i], w, wd, wmax
    # the window test leaves out the window's largest sample: one outlier (the USBL's
    # designed 2 % spikes, which the gate removes) is not a fault, two are evidence
    failed = _window_test(tab, w - wmax, wd - tab.dims[i])
    # an isolated sensor stays out until its whole window passes, not only one sample
    # the gate: while it is out, P of the states only it observes grows, so a persisting
    # bias soon passes the per-sample gate and, fused, would be absorbed unflagged
    iso = tab.isolate and (hard or (st.isolated[i] != 0 and failed))
    return (1 if hard or failed else 0), (1 if iso else 0), w, wd, wmax


@numba.njit(cache=True)
def health_update(tab, st, n, sensor_idx, values, snis, scode, resets, P, iso_out):
    """The monitor after one control step (module docstring): the step's ``n`` sample
    rows (``sensor_idx``, ``values``, NIS ``snis``, code ``scode``: ``S_*``), the
    divergence resets of the step and the covariance ``P`` at its end. Writes the
    isolation mask of the next step into ``iso_out`` (n_sensors,)."""
    _record_samples(tab, st, n, sensor_idx, values, snis, scode, resets)
    s, K = tab.n_sensors, tab.K
    st.steps += 1
    settled = st.steps > tab.settle
    n_flagged, tot, tot_dof, res, big, big_dof = 0, 0.0, 0, 0, 0.0, 0
    for k in range(K):
        res += st.ring_res[k]
    for i in range(s):
        fault, iso, w, wd, wmax = _sensor_flags(tab, st, i, settled)
        st.win_nis[i], st.win_dof[i] = w, wd
        st.transitions[i] += (fault != st.fault[i]) + (iso != st.isolated[i])
        st.fault[i], st.isolated[i] = fault, iso
        iso_out[i] = iso
        if fault:
            n_flagged += 1
        else:
            tot += w
            tot_dof += wd
            if wmax > big:
                big, big_dof = wmax, tab.dims[i]
    reason = 0
    if s > 0 and n_flagged == s:
        reason |= R_ALL_FLAGGED
    for j in range(P.shape[0]):
        if not (P[j, j] >= 0.0 and math.isfinite(P[j, j])):
            reason |= R_COVARIANCE
            break
    if res > 0:
        reason |= R_RESET
    # as each sensor's test, without the largest sample (one gated outlier is no fault)
    if settled and _window_test(tab, tot - big, tot_dof - big_dof):
        reason |= R_NIS
    st.reason = reason
    st.diverged = 1 if reason else 0


def reason_text(code: int) -> str:
    """The ``reason`` string of a reason bit set ("" when the filter is healthy)."""
    return "; ".join(text for bit, text in REASONS if code & bit)


REASON_TEXT = np.array([reason_text(code) for code in range(sum(b for b, _ in REASONS) + 1)],
                       object)
"""``reason_text`` of every reason bit set, indexed by the set (for N vehicles at once)."""


def p_values(nis, dof, lower_tail: bool = False) -> np.ndarray:
    """Chi-square p-values of window sums ``nis`` with ``dof``: the upper tail, or with
    ``lower_tail`` the two-sided ``2 min(F, 1 - F)``; 1 where the window holds no dof (no
    evidence against the sensor; a number, not NaN, so that equal steps give equal
    ``info`` dicts, as Gymnasium's determinism check compares them)."""
    dof = np.asarray(dof)
    return np.where(dof > 0, _test_p(nis, dof, lower_tail), 1.0)


def _test_p(nis, dof, lower_tail: bool) -> np.ndarray:
    """:func:`p_values` before the 1 of the empty windows (NaN at dof 0, without a
    warning); the ufuncs cast int64 ``dof`` to float64 as they take it."""
    p = special.chdtrc(dof, nis)
    if lower_tail:
        p = np.minimum(1.0, 2.0 * np.minimum(special.chdtr(dof, nis), p))
    return p


_INFO_FIELDS = ("accepted", "rejected", "win_nis", "win_dof", "run", "fault", "isolated",
                "transitions", "diverged", "reason")
"""The state fields ``info["health"]`` reads (:meth:`HealthMonitor.info`)."""


class HealthMonitor:
    """One vehicle's monitor: the tables (:func:`build_tables`) and a one-row state
    (:func:`state_dtype`; the vector env re-binds ``state`` to its row of all vehicles')."""

    def __init__(self, settings: HealthSettings, suite, dt: float,
                 gate_probability: float | None):
        sensors = suite.sensors
        self.settings = settings
        self.names = [s.name for s in sensors]
        self.tables = build_tables(settings, [s.dim for s in sensors],
                                   [s.rate_hz for s in sensors], dt, gate_probability,
                                   [design_dropout(s) for s in sensors])
        self.state = np.zeros(1, state_dtype(len(sensors), int(self.tables[0]["K"])))
        self._snis, self._scode = np.zeros(64), np.full(64, S_NONE, np.int64)
        self._iso = np.zeros(len(sensors), np.int64)
        self.reset()

    @property
    def state(self) -> np.ndarray:
        """The one-row state (:func:`state_dtype`); assigning a row (the vector env's)
        points the views :meth:`info` reads at it."""
        return self._state

    @state.setter
    def state(self, value: np.ndarray) -> None:
        self._state = value
        self._fields = tuple(value[name][0] if value.dtype[name].shape else value[name]
                             for name in _INFO_FIELDS)  # (n_sensors,) views; (1,) scalars
        self._step = (value["step_nis"], value["step_dof"])

    def __getstate__(self):
        state = self.__dict__.copy()
        # views: a copy (deepcopy, pickle) points its own at its own state
        del state["_fields"], state["_step"]
        return state

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        self.state = state["_state"]

    @property
    def isolated(self) -> np.ndarray:
        """The isolation mask of the next step (n_sensors,), 1 = isolated."""
        return self.state["isolated"][0]

    def reset(self) -> None:
        """Counts, windows and flags back to zero (in place: the vector env's row)."""
        self.state[:] = np.zeros(1, self.state.dtype)
        self.state["last"] = np.nan  # no previous sample: the first is never "frozen"

    def scratch(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample NIS and code rows for ``n`` samples (the Python path fills them)."""
        if len(self._snis) < n:
            self._snis, self._scode = np.zeros(2 * n), np.zeros(2 * n, np.int64)
        self._scode[:n] = S_NONE
        return self._snis, self._scode

    def step(self, n: int, sensor_idx, values, snis, scode, resets: int, P,
             iso_out=None) -> None:
        """:func:`health_update` on this monitor's state."""
        health_update(self.tables[0], self.state[0], n, sensor_idx, values, snis, scode,
                      int(resets), np.asarray(P, np.float64),
                      self._iso if iso_out is None else iso_out)

    def step_nis(self) -> tuple[float, int]:
        """The last step's NIS sum over every sample (gated and isolated ones included)
        and its degrees of freedom (``info["nis_all"]``, ``info["nis_all_dof"]``)."""
        return self._step[0].item(), self._step[1].item()

    def info(self) -> dict:
        """``info["health"]`` of this vehicle (the keys: module docstring and the env
        docstring), new dicts of Python scalars read from the state's views;
        :func:`health_batch` is the same for N vehicles in the vector layout."""
        acc, rej, win, wd, run, fault, iso, trans, div, reason = self._fields
        wd_list = wd.tolist()
        p = _test_p(win, wd, self.settings.lower_tail).tolist()  # p_values, on lists:
        p = [pv if d > 0 else 1.0 for pv, d in zip(p, wd_list)]  # (numpy's where costs more)
        fault = list(map(bool, fault.tolist()))  # (int64 flags: 0 or 1)
        sensors = {name: {"accepted": a, "rejected": r, "nis_window": w, "window_dof": d,
                          "p_value": pv, "consecutive_rejections": c, "fault": f,
                          "isolated": i != 0, "transitions": tr}
                   for name, a, r, w, d, pv, c, f, i, tr in zip(
                       self.names, acc.tolist(), rej.tolist(), win.tolist(), wd_list, p,
                       run.tolist(), fault, iso.tolist(), trans.tolist())}
        div = div.item() != 0
        return {"sensors": sensors,
                "filter": {"diverged": div, "reason": REASON_TEXT[reason.item()]},
                "fault": div or any(fault)}


def health_batch(states: np.ndarray, names, active: np.ndarray,
                 lower_tail: bool = False) -> dict:
    """``info["health"]`` of N vehicles in Gymnasium's vector-info layout (what
    ``VectorEnv._add_info`` builds from the single envs' dicts): every leaf an (N,)
    array (int64, float64, bool; ``reason`` an object array of str), every key ``k``
    with its ``_k`` mask (``active``) at every level."""
    mask = np.asarray(active, np.bool_)

    def masked(d: dict) -> dict:
        out = {}
        for k, v in d.items():
            out[k], out["_" + k] = v, mask.copy()
        return out

    # each field gathered from the records once (one pass over N records, not one per
    # sensor), then split into per-sensor arrays
    f = {name: np.ascontiguousarray(states[name]) for name in _INFO_FIELDS}
    p = p_values(f["win_nis"], f["win_dof"], lower_tail)
    flagged, iso = f["fault"] != 0, f["isolated"] != 0
    sensors = {}
    for i, name in enumerate(names):
        sensors[name] = masked({
            "accepted": f["accepted"][:, i].copy(),
            "rejected": f["rejected"][:, i].copy(),
            "nis_window": f["win_nis"][:, i].copy(),
            "window_dof": f["win_dof"][:, i].copy(),
            "p_value": p[:, i].copy(),
            "consecutive_rejections": f["run"][:, i].copy(),
            "fault": flagged[:, i].copy(),
            "isolated": iso[:, i].copy(),
            "transitions": f["transitions"][:, i].copy()})
    diverged = f["diverged"] != 0
    reason = REASON_TEXT[f["reason"]]
    fault = diverged | flagged.any(axis=1)
    return masked({"sensors": masked(sensors),
                   "filter": masked({"diverged": diverged, "reason": reason}),
                   "fault": fault})
