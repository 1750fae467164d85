"""Process noise the filter raises from its own innovations when, and only when, they say
its model is wrong (issue 11, section 3: a default that is consistent *and* keeps a margin).

The white process noise of a filter is ``q_linear`` / ``q_angular`` (a floor; the
``DERIVED`` tuning's 1e-50) plus ``beta`` times a ceiling ``q_adapt_max`` on every degree of
freedom, ``0 <= beta <= 1``. ``beta`` is a covariance-inflation factor driven by a
windowed NIS test over ALL the filter's samples (accepted, gated, or only tested while a
sensor is isolated), the idea of innovation-based adaptive estimation (Mehra 1972,
"Approaches to adaptive filtering", IEEE Trans. Automatic Control 17(5); Mohamed and
Schwarz 1999, "Adaptive Kalman filtering for INS/GPS", J. Geodesy 73; Akhlaghi, Zhou and
Huang 2017, "Adaptive adjustment of noise covariance in Kalman filter for dynamic state
estimation", IEEE PES GM) made one-sided and test-gated so that on a plant the model
matches it stays at the floor:

* each sensor has its own window (a heading error shows in the compass's 60 dof/s, not in
  the pooled 1000 of all sensors): every sample adds its NIS, capped at the per-sample
  gate ``chi2.ppf(gate, dim)`` (one outlier, which the gate removes, moves the window by
  at most the gate), to its sensor's sum ``s``, its dimension to ``d`` and to ``e``; over
  a predict of ``h`` seconds ``s`` and ``d`` fade by ``w = exp(-h / q_adapt_window_s)``
  and ``e`` by ``w^2``, so ``d`` is the window's weighted dof and ``e`` the sum of its
  squared weights (times dof);
* the window's test: for white innovations of the right covariance ``s`` has mean ``d``
  and variance ``2 e``; Satterthwaite's (1946) moment match takes it as ``c chi2(nu)``
  with ``c = e / d``, ``nu = d^2 / e``, and the test fails when ``s / d`` exceeds
  ``chi2.ppf(1 - q_adapt_false_alarm, nu) / nu`` (the quantile by Wilson and Hilferty's
  1931 cube-root approximation, closed form, so the compiled predict computes it);
* at each predict of ``h`` seconds, before the fade, in the log domain (an integral
  controller of time constant ``T = q_adapt_time_s`` on the NIS per dof, whose fixed point
  is the covariance-matching one, NIS per dof 1): if some window fails its test the factor
  starts from at least :data:`BETA_START` and is multiplied by ``r^(UP_GAIN h / T)``, ``r``
  the largest failing window's NIS per dof; otherwise, while it is above 0, it is multiplied
  by the pooled NIS per dof of all windows to the same power, and set to exactly 0 once
  below :data:`BETA_START` (the filter is then the floor's filter bit for bit). On a plant
  the model matches it stays at 0 but for a false alarm (``q_adapt_false_alarm`` per
  test), after which the extra noise makes the filter pessimistic, the pooled NIS falls
  below 1 and so does the factor; with a constant model error it settles near the q that
  makes the NIS per dof 1 (a scalar random walk's closed form,
  ``tests/test_adaptive_noise.py``).

The state is ``1 + 3 n_sensors`` numbers per filter (:func:`aq_size`), ``st.aq`` in the
compiled records and ``filter.adapt`` in the Python reference
(:class:`~kambara_env.fusion.estimation.StateEstimator`); both call :func:`adapt_predict`
and :func:`adapt_note` and nothing else of it, so the rule is written once. Off
(``q_adapt_max = 0``, the default) nothing here runs.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import stats

from kambara_env.fusion.process_noise import white_noise
from kambara_env.fusion.records import KERNEL_OPTIONS, N_AQC

AQ_BETA = 0
"""``aq[AQ_BETA]``: the factor; then per sensor ``i`` its window, ``aq[1 + 3 i + AQ_S]`` the
faded NIS sum s, ``AQ_D`` the dof sum d, ``AQ_E`` the squared-weight sum e
(:func:`aq_size`)."""
AQ_S, AQ_D, AQ_E = range(3)
AQC_ON, AQC_Z, AQC_TAU, AQC_TIME = range(N_AQC)
"""Entries of the rule's constants, :func:`config_array`."""
BETA_START = 0.01
"""The factor a failed test starts from (and below which a falling one is set to 0)."""
UP_GAIN = 5.0
"""How much faster a failed test raises the factor than the pooled NIS moves it (strong
evidence of a wrong model acts within ``q_adapt_time_s / UP_GAIN``)."""
MIN_DOF = 6.0
"""No decision on a window with fewer weighted degrees of freedom than this."""


def aq_size(n_sensors: int) -> int:
    """Length of the adaptation state of a filter with ``n_sensors`` sensors."""
    return 1 + 3 * n_sensors


def config_array(settings) -> np.ndarray:
    """The rule's constants from :class:`~kambara_env.fusion.settings.EstimatorSettings`:
    on flag, the normal quantile of ``1 - q_adapt_false_alarm``, window and time constant [s]."""
    on = 1.0 if settings.q_adapt_max > 0.0 else 0.0
    return np.array([on, float(stats.norm.isf(settings.q_adapt_false_alarm)),
                     settings.q_adapt_window_s, settings.q_adapt_time_s])


@numba.njit(**KERNEL_OPTIONS)
def chi2_ratio_quantile(nu, z):
    """chi2.ppf(p, nu) / nu with z = norm.ppf(p), Wilson-Hilferty:
    (1 - 2/(9 nu) + z sqrt(2/(9 nu)))^3."""
    a = 2.0 / (9.0 * nu)
    c = 1.0 - a + z * math.sqrt(a)
    return c * c * c


@numba.njit(**KERNEL_OPTIONS)
def adapt_note(aq, sensor, nis, dim, gate):
    """One sample's NIS (``dim`` outputs, per-sample gate ``gate``; NaN: nothing) into
    sensor ``sensor``'s window."""
    if not math.isfinite(nis):
        return
    o = 1 + 3 * sensor
    aq[o + AQ_S] += min(nis, gate)
    aq[o + AQ_D] += dim
    aq[o + AQ_E] += dim


@numba.njit(**KERNEL_OPTIONS)
def adapt_predict(aq, cfg, h):
    """Advance the factor over a predict of ``h`` seconds (module docstring) and fade the
    window; returns the factor this predict applies to the ceiling's process noise."""
    if cfg[AQC_ON] == 0.0 or not h > 0.0:
        return aq[AQ_BETA]
    r_up = 0.0  # the largest NIS per dof of a window that fails its test
    s_all = d_all = 0.0
    for o in range(1, aq.shape[0], 3):
        s, d, e = aq[o + AQ_S], aq[o + AQ_D], aq[o + AQ_E]
        s_all += s
        d_all += d
        if d >= MIN_DOF and e > 0.0:
            nu = d * d / e
            if s / d > chi2_ratio_quantile(nu, cfg[AQC_Z]):
                r_up = max(r_up, s / d)
    beta = aq[AQ_BETA]
    g = h / cfg[AQC_TIME]
    if r_up > 0.0:
        beta = min(1.0, max(beta, BETA_START) * r_up ** (UP_GAIN * g))
    elif beta > 0.0 and d_all >= MIN_DOF:
        beta = min(1.0, beta * (s_all / d_all) ** g)
        if beta < BETA_START:
            beta = 0.0
    aq[AQ_BETA] = beta
    w = math.exp(-h / cfg[AQC_TAU])
    for o in range(1, aq.shape[0], 3):
        aq[o + AQ_S] *= w
        aq[o + AQ_D] *= w
        aq[o + AQ_E] *= w * w
    return beta


def adaptive_noise(est, Q: np.ndarray, h: float) -> np.ndarray:
    """The Python reference's white process noise of a predict over ``h``: ``Q`` plus the
    factor of :func:`adapt_predict` times the ceiling's
    :func:`~kambara_env.fusion.process_noise.white_noise` (``est`` a
    :class:`~kambara_env.fusion.estimation.StateEstimator`; ``Q`` itself when off or at
    the floor). The compiled predicts add the same after F P F' + Q
    (:func:`kambara_env.fusion.kernels.filter_step_predict`)."""
    if est._aqc[AQC_ON] == 0.0:
        return Q
    beta = adapt_predict(est.filter.adapt, est._aqc, h)
    if beta == 0.0:
        return Q
    return Q + beta * white_noise(est.n, h, est.settings.q_adapt_max)


@numba.njit(**KERNEL_OPTIONS)
def add_scaled(P, Qk, beta):
    """P += beta Qk (Qk symmetric), upper triangle mirrored so P stays exactly symmetric."""
    n = P.shape[0]
    for i in range(n):
        for j in range(i, n):
            q = Qk[i, j]
            if q != 0.0:
                v = P[i, j] + beta * q
                P[i, j] = v
                P[j, i] = v
