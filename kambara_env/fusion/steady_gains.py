"""Steady-state Kalman gains of one channel of the ``complementary`` filter
(:mod:`kambara_env.fusion.complementary`, ``gains: steady_state``).

A complementary filter with fixed gains IS the steady-state Kalman filter of its
channel model (Higgins 1975, "A comparison of complementary and Kalman filtering", IEEE
Trans. Aerospace and Electronic Systems 11(3), 321-325), so its gains follow from the
channel's noise models instead of hand-set time constants:

* *value and rate* (an alpha-beta tracker, ``value += alpha y``, ``rate += beta / T y``):
  the constant-velocity channel with a white acceleration, read every T s with noise
  variance r. Its steady-state Kalman gains are Kalata's closed form (Kalata 1984, "The
  tracking index: a generalized parameter for alpha-beta and alpha-beta-gamma target
  trackers", IEEE TAES 20(2), 174-182; Bar-Shalom, Li and Kirubarajan 2001, *Estimation
  with Applications to Tracking and Navigation*, eq. 6.5.3-10/-11) in the tracking index
  lambda = sigma_w T^2 / sigma_v::

      alpha = -(lambda^2 + 8 lambda - (lambda + 4) sqrt(lambda^2 + 8 lambda)) / 8
      beta  = (lambda^2 + 4 lambda - lambda sqrt(lambda^2 + 8 lambda)) / 4

  for the discrete white noise acceleration model (the acceleration sigma_w^2 held over
  each period: Q = sigma_w^2 G G', G = (T^2 / 2, T)). The channel's process noise is
  given as a white acceleration density q [unit^2 / s^3] (the filter's own Q, rate-rate
  entry per second); the held acceleration with the same rate variance per period is
  sigma_w^2 = q / T, so lambda = sqrt(q T^3 / r).
* *value only* (``value += alpha y``): a random walk of density q [unit^2 / s] read every
  T s. The scalar Riccati p = p r / (p + r) + q T (p the prior variance) gives
  alpha = p / (p + r) with alpha^2 / (1 - alpha) = lambda^2 = q T / r (the alpha
  filter's tracking index, Kalata 1984)::

      alpha = (sqrt(lambda^4 + 4 lambda^2) - lambda^2) / 2
            = 2 lambda / (sqrt(lambda^2 + 4) + lambda)

Both are evaluated in forms without cancellation (the differences multiplied out): Kalata's
pair is alpha = 2 rho / (lambda + 4 + rho), beta = 4 lambda / (lambda + 4 + rho) with
rho = sqrt(lambda^2 + 8 lambda), so the gains of lambda ~ 1e-20 keep full precision.

Limits: q -> 0 gives alpha, beta -> 0 (alpha ~ sqrt(2 lambda), the filter follows its
model; the ``complementary``'s expanding-memory start,
:func:`~kambara_env.fusion.complementary.startup_gains`, then carries the start), and
lambda -> infinity gives alpha -> 1 (the measurement taken as it is), beta -> 2 for the
alpha-beta pair. ``tests/test_steady_gains.py`` checks both forms against the discrete
algebraic Riccati equation (``scipy.linalg.solve_discrete_are``) and by iteration.
"""

from __future__ import annotations

import math

GAINS = ("fixed", "steady_state")
"""Values of the ``complementary``'s ``gains`` setting: ``fixed`` (the hand-set time
constants, the default) or ``steady_state`` (this module, from the noise models)."""


def _check(period: float, r: float, q: float) -> None:
    """A clear error for a period, noise variance or process noise out of range."""
    for name, v, lo_open in (("period", period, True), ("r", r, True), ("q", q, False)):
        bad = (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
               or (v <= 0.0 if lo_open else v < 0.0))
        if bad:
            raise ValueError(f"steady-state gain: {name} = {v!r}; expected a finite number "
                             f"{'> 0' if lo_open else '>= 0'}")


def tracking_index(period: float, r: float, q: float, second_order: bool = True) -> float:
    """Kalata's tracking index lambda of a channel read every ``period`` s with noise
    variance ``r``: sqrt(q T^3 / r) for white acceleration density ``q`` on a
    (value, rate) pair, sqrt(q T / r) for a random walk of density ``q`` (module
    docstring)."""
    _check(period, r, q)
    return math.sqrt(q * period ** (3 if second_order else 1) / r)


def steady_alpha_beta(period: float, r: float, q: float) -> tuple[float, float]:
    """(alpha, beta) of the steady-state Kalman filter of a constant-velocity channel
    (Kalata's closed form, module docstring); ``beta`` in the filter's convention
    ``rate += beta / period * y``."""
    lam = tracking_index(period, r, q, True)
    den = lam + 4.0 + math.sqrt(lam * lam + 8.0 * lam)
    return 2.0 * math.sqrt(lam * lam + 8.0 * lam) / den, 4.0 * lam / den


def steady_alpha(period: float, r: float, q: float) -> float:
    """alpha of the steady-state Kalman filter of a random walk of density ``q`` read every
    ``period`` s with noise variance ``r`` (module docstring)."""
    lam = tracking_index(period, r, q, False)
    return 2.0 * lam / (math.sqrt(lam * lam + 4.0) + lam)


def alpha_beta_variance(alpha: float, beta: float, r: float) -> tuple[float, float]:
    """Steady-state (value, rate*T) error variances of the alpha-beta filter on white
    measurement noise of variance ``r`` (no process noise; Kalata 1984). The rate's
    variance in (unit/s)^2 is the second entry over T^2."""
    d = alpha * (4.0 - 2.0 * alpha - beta)
    return (r * (2 * alpha**2 + 2 * beta - 3 * alpha * beta) / d, r * 2 * beta**2 / d)
