"""The health monitor's compiled part: its tables and state records and the per-step
update (:func:`health_update`) the step kernel and :class:`~kambara_env.fusion.health.
HealthMonitor` both call. What it computes and why: :mod:`kambara_env.fusion.health`."""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import stats

from kambara_env.fusion.health_settings import HealthSettings, silence_periods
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
