"""How the built-in Kalman filters are tuned: :class:`EstimatorSettings`, every field of
which the env's ``estimator_config`` can set."""

from __future__ import annotations

import math
from dataclasses import dataclass

from kambara_env.fusion.process_noise import THRUST_DIRECTION
from kambara_env.vehicle.dynamics import N_STATE, STATE_NAMES

ACCEL_COUPLING = ("model", "measured")
"""Values of ``accel_coupling``; the index is the tables' ``acoup`` code."""

QUANTISATION = ("white", "interval")
"""Values of ``quantisation`` (:mod:`estimators.quantised`)."""

Q_WHITE = 4.0e-4
"""Default ``q_linear`` and ``q_angular``: white process noise on every degree of freedom
[(m/s^2)^2 s], [(rad/s^2)^2 s]. The fault-free thesis plant has none (see :data:`DERIVED`),
so at rest this makes the filters pessimistic (NEES/dof about 0.5, README *Consistency*);
it is kept as the default because it is the margin that lets them survive what their
model lacks: with :data:`DERIVED` a dead or stuck thruster leaves the estimate 1e5 sigma
off for the rest of the episode (README *Robustness*), and a 100 s run of random thrust
overconfident in roll and pitch."""

LEGACY = {"q_linear": Q_WHITE, "q_angular": Q_WHITE, "thrust_direction": "off",
          "accel_coupling": "measured", "quantisation": "white"}
"""The ``estimator_config`` of the filters before issue 11 section 3 (and the defaults):
white process noise 4e-4 on every degree of freedom, no thrust-direction term, the
accelerometer's attitude coupling at the measured specific force, quantisation as white
noise. The exactness fixtures (``tests/test_step_fixture.py``) were recorded with it."""

Q_FLOOR = 1.0e-15
"""``q_linear`` and ``q_angular`` of :data:`DERIVED`: the fault-free thesis plant has no
white process noise, so this is only a numerical floor that keeps every rate's variance from
decaying towards rounding over long runs. It is small enough not to matter within an
episode: on the best-read state, the heading (compass 2.3 mrad at 20 Hz, R dt =
2.6e-7 rad^2 s), a white angular acceleration q sets the steady variance
sqrt(2) q^(1/4) (R dt)^(3/4) = 2.8e-9 rad^2 for q = 1e-15, 8 % of what 30 s (one
episode) of compass samples leave without it (4 R / N = 3.5e-8 rad^2)."""


DERIVED = {"q_linear": Q_FLOOR, "q_angular": Q_FLOOR, "thrust_direction": "linearised",
           "accel_coupling": "model", "quantisation": "interval"}
"""The consistent tuning for the fault-free plant (issue 11 section 3, README
*Consistency*): process noise only from the models (a :data:`Q_FLOOR` of white noise, the
``kf``'s thrust-direction error linearised), the accelerometer's coupling at the
model's specific force, and quantised outputs read as intervals (the TCM2's 0.2 deg grid
holds a level vehicle's roll and pitch on one grid point: NIS/dof 0.95 with ``white``,
1.00 with ``interval``, README). ``estimator_config=DERIVED`` (or any of its entries); not the
default, for the reason given at :data:`Q_WHITE`."""

ADAPTIVE = {**DERIVED, "q_adapt_max": Q_WHITE}
""":data:`DERIVED` with process noise raised from the filter's own innovations when they
say its model is wrong, up to the old white :data:`Q_WHITE`
(:mod:`kambara_env.fusion.adaptive_noise`): the floor's filter on the plant it models,
and bounded where the plant differs (the hydrodynamic truth: NEES/dof 10-39 where
:data:`DERIVED` reaches 5e10). Not the default: at a thruster fault's onset it has less
margin than :data:`LEGACY` (a dead T3 leaves NEES/dof 1e5 and false alarms after it, a
stuck T1 an unobservable y 10 sigma off without a flag; README *Adaptive process
noise*)."""

PRESETS = {"LEGACY": LEGACY, "DERIVED": DERIVED, "ADAPTIVE": ADAPTIVE}
"""The named tunings (``kambara faults --estimator-config NAME``)."""


@dataclass(frozen=True)
class EstimatorSettings:
    """How the filter is tuned; every field can be set from the env's ``estimator_config``."""

    q_linear: float = Q_WHITE
    """Spectral density of unmodelled white linear acceleration [(m/s^2)^2 s], added to the
    derived process noise (:data:`Q_WHITE`; :data:`DERIVED` sets the :data:`Q_FLOOR`)."""
    q_angular: float = Q_WHITE
    """Spectral density of unmodelled white angular acceleration [(rad/s^2)^2 s]."""
    thrust_direction: str = "off"
    """``kf`` only: the thrust turned with the estimated attitude
    (:mod:`kambara_env.fusion.process_noise`): ``linearised`` (its exact linearisation,
    as the EKF has it; :data:`DERIVED`), ``consider`` (its covariance only) or ``off``
    (the default)."""
    accel_coupling: str = "measured"
    """``kf`` only: the accelerometer's attitude coupling dR/d(angle) f taken at the
    model's specific force R_hat' (a_hat - g), the thrust's body-fixed share left out
    (``model``, :func:`~kambara_env.fusion.kf_update.model_specific_force`), or at the
    measured one (``measured``, the default; a tilt error then reads as heading
    information, the ``kf``'s heading transient)."""
    q_adapt_max: float = 0.0
    """Ceiling of the innovation-driven white process noise added to ``q_linear`` and
    ``q_angular`` on every degree of freedom, same units
    (:mod:`kambara_env.fusion.adaptive_noise`; :data:`ADAPTIVE` sets :data:`Q_WHITE`); 0,
    the default, turns the adaptation off."""
    q_adapt_window_s: float = 2.0
    """Time constant [s] of the fading window of NIS over which the adaptation tests."""
    q_adapt_false_alarm: float = 1e-4
    """Probability that the window's chi-square test fails on white innovations of the
    right covariance (each failure raises the process noise for one predict)."""
    q_adapt_time_s: float = 1.0
    """Time constant [s] of the factor's log-domain controller: a window NIS per dof of r
    multiplies it by r every ``q_adapt_time_s`` seconds."""
    quantisation: str = "white"
    """How a quantised sensor output (``resolution`` > 0) is read: ``white`` (its step
    Delta as white noise Delta^2/12 in R, the default) or ``interval`` (the reading as
    the interval [z - Delta/2, z + Delta/2], :mod:`estimators.quantised`: the
    moment-matched update of Curry 1970, every quantised output of every sensor; the
    ``kf`` reads its ground-frame accelerometer and DVL rows in the body frame of the
    quantised axes)."""
    gate_probability: float | None = 0.9999
    """Chi-square gate on each update's NIS (None: no gating)."""
    initial_std: tuple[float, ...] = (0.3, 0.05, 0.3, 0.05, 0.1, 0.05,
                                      0.05, 0.02, 0.05, 0.02, 0.1, 0.02)
    """Initial (and reset) standard deviation of each state, thesis order, SI."""
    noise_scale: float = 1.0
    """Multiplies every sensor's believed noise std (a global mismatch knob)."""

    def __post_init__(self):
        for name in ("q_linear", "q_angular", "noise_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator setting '{name}' = {v!r}; expected a positive number")
        v = self.q_adapt_max
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"estimator setting 'q_adapt_max' = {v!r}; expected a number "
                             ">= 0 (0: no adaptive process noise)")
        for name in ("q_adapt_window_s", "q_adapt_time_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator setting '{name}' = {v!r}; expected a positive "
                                 "number of seconds")
        v = self.q_adapt_false_alarm
        if not (isinstance(v, (int, float)) and 0 < v < 0.5):
            raise ValueError(f"estimator setting 'q_adapt_false_alarm' = {v!r}; expected a "
                             "probability in (0, 0.5)")
        for name, allowed in (("thrust_direction", THRUST_DIRECTION),
                              ("accel_coupling", ACCEL_COUPLING),
                              ("quantisation", QUANTISATION)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"estimator setting '{name}' = {getattr(self, name)!r}; "
                                 f"expected one of {list(allowed)}")
        if len(self.initial_std) != N_STATE or not all(s > 0 for s in self.initial_std):
            raise ValueError(f"estimator setting 'initial_std' = {self.initial_std!r}; expected "
                             f"{N_STATE} positive standard deviations ({', '.join(STATE_NAMES)})")
