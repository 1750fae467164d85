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

The compiled part (records, :func:`health_update`) is
:mod:`kambara_env.fusion.health_kernels`; its names are re-exported here.

Settings: ``estimator_config={"health": {...}}`` with the fields of
:class:`HealthSettings` (the ``health`` key is the env's, never passed to the estimator).
"""

from __future__ import annotations

import numpy as np
from scipy import special

from kambara_env.fusion.health_kernels import (  # noqa: F401 (re-exported)
    DEFAULT_GATE,
    R_ALL_FLAGGED,
    R_COVARIANCE,
    R_NIS,
    R_RESET,
    REASON_TEXT,
    REASONS,
    S_FUSED,
    S_NONE,
    S_REJECTED,
    SENSOR_KEYS,
    build_tables,
    health_update,
    reason_text,
    state_dtype,
    tables_dtype,
)
from kambara_env.fusion.health_settings import (  # noqa: F401 (re-exported)
    HEALTH_KEY,
    HealthSettings,
    design_dropout,
    silence_periods,
    split_config,
)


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
