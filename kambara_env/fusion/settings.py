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

Q_FLOOR = 1.0e-50
"""``q_linear`` and ``q_angular`` of :data:`DERIVED`: the fault-free thesis plant has no
white process noise, so this is only a floor that keeps the covariance of the stable modes
in the normal range of doubles over long runs. Its share of the posterior, from the
noise models (README *Consistency*): the linear model's roll, pitch and rate modes and the
velocities are damped (roll: eigenvalues -0.50 +- 4.0i), so with no process noise their
posterior variance decays like the error itself, exp(2 Re(lambda) t); a white acceleration
of density q holds it at the model's stationary variance q L (Lyapunov:
A L + L A' + G G' = 0; L = 0.031 s^3 for roll, 0.50 s for its rate, 1.3 s for the
heading rate, 5.5 s for each velocity). On a 90 s Waypoint episode at rest the
filter's own P of roll is 8e-48 rad^2 at the end (its rate 1e-46, pitch 1e-45, heading
rate 4e-38), so q = 1e-15 set roll's P 4e30 times too high there (NEES/dof 0.56-0.58) and
q <= 5e-48 keeps the floor below 3 %; 1e-50 leaves it below 0.05 %. Without any floor,
roll's P would leave the normal doubles (2.2e-308) after about 700 s at rest; with it,
it settles near 3e-52. Where the vehicle moves, the model error of :data:`PLANT_STEP` is
added."""

Q_THRUSTING = 1.0e-22
"""The ``q_thrusting`` floor :data:`DERIVED` had before :data:`PLANT_STEP` replaced it
(white process noise on every degree of freedom while any thruster pushes, the smallest
value of those tried with no runaway on Waypoint under PID): kept as a named value for
comparisons (``--config q_thrusting=1e-22 plant_step_s=0``); a measured bound, not a
derived noise."""

PLANT_STEP = 0.025
"""``plant_step_s`` of :data:`DERIVED`: the env's RK4 step at its defaults
(``control_period`` 0.05 s / ``substeps`` 2), whose local truncation error, and for the
``kf`` its linear model's error, the filters take as process noise while the vehicle
moves (:mod:`kambara_env.fusion.model_error`; zero at rest). An env with another step
refuses a different nonzero value (set ``plant_step_s`` to ``control_period /
substeps``)."""

MODEL_ERROR_TIME = (0.4, 0.3, 0.0, 0.1, 0.1, 0.5)
"""``model_error_time_s`` of :data:`DERIVED` [s] (x, y, z, roll, pitch, heading): the
correlation time of the plant's RK4 truncation error along fault-free PID manoeuvres,
measured from the plant's own error series, not from the filters
(``scripts/model_error_coherence.py``, Waypoint under PID, 4 seeds per suite: x 0.29
(thesis) and 0.49 (positioning), y 0.32 and 0.29, z 0 (its errors alternate: the
coherent sum is 0.13-0.15 of the white one), roll 0.09 and 0.08, pitch 0.10 and 0.10,
heading 0.53 and 0.52; the ``kf``'s linear-model error in roll and pitch 0.16-0.18).
The errors follow the manoeuvre: the heading's follows the smooth heading command, roll
and pitch's the 4 rad/s oscillation of their restoring modes."""

LINEAR_ERROR = ("off", "on")
"""Values of ``linear_error``."""


DERIVED = {"q_linear": Q_FLOOR, "q_angular": Q_FLOOR, "plant_step_s": PLANT_STEP,
           "model_error_time_s": MODEL_ERROR_TIME, "linear_error": "on",
           "thrust_direction": "linearised", "accel_coupling": "model",
           "quantisation": "interval"}
"""The consistent tuning for the fault-free plant (issue 11 section 3, README
*Consistency*): process noise only from the models (a :data:`Q_FLOOR` of white noise,
the plant integrator's truncation error and the ``kf``'s linear-model error at the
estimate while it moves (:data:`PLANT_STEP`), the ``kf``'s thrust-direction error linearised
and its thrust turned at the interval's midpoint attitude), the accelerometer's coupling at the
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

DESIGN_Q = (3.1e-21, 1.2e-21, 8.3e-24, 1.3e-17, 9.6e-18, 1.4e-22)
"""``design_q`` of :data:`COMPLEMENTARY_DERIVED` [m^2/s^3, rad^2/s^3] (x, y, z, roll, pitch,
heading): the white acceleration density of the model error its own predict adds
(:data:`PLANT_STEP`, :data:`MODEL_ERROR_TIME`) along the fault-free PID manoeuvres, the
design operating point of its steady-state gains: sum Q[rate, rate] / sum dt over full
episodes, the mean over the three tasks, both suites, seeds 0-3 (24 episodes;
``scripts/gain_design.py --seeds 4``, two significant figures; the largest episode's is
1.5-6 times it, the task means within a factor 2-9 of it). At rest it is 0 (the
:data:`Q_FLOOR` remains)."""

COMPLEMENTARY_DERIVED = {"q_linear": Q_FLOOR, "q_angular": Q_FLOOR,
                         "plant_step_s": PLANT_STEP, "model_error_time_s": MODEL_ERROR_TIME,
                         "quantisation": "interval", "latency": "backward",
                         "gains": "steady_state", "design_q": DESIGN_Q}
"""The consistent tuning of the ``complementary`` built-in
(:class:`~kambara_env.fusion.complementary_settings.ComplementarySettings`), the
counterpart of :data:`DERIVED`: the :data:`Q_FLOOR` in place of its white 1e-5, the
model error of its RK4 predict (the ``ekf``'s, :data:`PLANT_STEP`,
:data:`MODEL_ERROR_TIME`), quantised outputs read as intervals with the fixed gain on the
conditional mean innovation, and the USBL's latency read as the Kalman filters read it
(h(e^{-A L} x)), and its fixed gains those of each channel's steady-state Kalman filter
(``gains: steady_state``, :mod:`~kambara_env.fusion.steady_gains`: Kalata's alpha-beta
from the sensor's R and period and the model error :data:`DESIGN_Q` measured along the
PID manoeuvres, the accelerometers' bias gain from their ``bias_walk``) in place of the
hand-set time constants. The process noise is so small that every vehicle channel's
derived gain is below 2.5e-4 (compass roll 2.5e-4, i.e. a time constant of 200 s at
20 Hz; USBL 3e-5, DVL 5e-9, depth 1e-6): within any episode the least-squares start-up
gains (:func:`~kambara_env.fusion.complementary.startup_gains`, larger until 480-8e8 s)
carry each channel, as the Kalman filters with :data:`DERIVED` follow their model; the
bias gain is 0.0097 (1.0 s at 100 Hz; it was 10 s). Not the default, for the reason
given at :data:`Q_WHITE` (the fault table of README *Robustness* rests on the default)."""

PRESETS = {"LEGACY": LEGACY, "DERIVED": DERIVED, "ADAPTIVE": ADAPTIVE,
           "COMPLEMENTARY_DERIVED": COMPLEMENTARY_DERIVED}
"""The named tunings (``kambara faults --estimator-config NAME``)."""


@dataclass(frozen=True)
class EstimatorSettings:
    """How the filter is tuned; every field can be set from the env's ``estimator_config``."""

    q_linear: float = Q_WHITE
    """Spectral density of unmodelled white linear acceleration [(m/s^2)^2 s], added to the
    derived process noise (:data:`Q_WHITE`; :data:`DERIVED` sets the :data:`Q_FLOOR`)."""
    q_angular: float = Q_WHITE
    """Spectral density of unmodelled white angular acceleration [(rad/s^2)^2 s]."""
    q_thrusting: float = 0.0
    """Spectral density of white acceleration, linear and angular alike (units of
    ``q_linear`` / ``q_angular``), added to them on every degree of freedom while any
    thrust is not zero (:func:`~kambara_env.fusion.process_noise.thrusting_noise`;
    :data:`Q_THRUSTING`, which :data:`DERIVED` set before :data:`PLANT_STEP`); 0, the
    default, adds nothing."""
    plant_step_s: float = 0.0
    """The plant's RK4 step [s] (the env's ``control_period / substeps``): each predict
    adds the process noise of its local truncation error at the estimate, h_p^5 / 120
    J^4 f, over the plant steps of the interval
    (:func:`~kambara_env.fusion.model_error.model_error_vector`; :data:`DERIVED` sets
    :data:`PLANT_STEP`); 0, the default, adds nothing."""
    model_error_time_s: float | tuple[float, ...] = 0.0
    """Correlation time [s] of that model error, one number or one per degree of freedom
    (x, y, z, roll, pitch, heading; :func:`~kambara_env.fusion.model_error.
    coherence_factors`; :data:`DERIVED` sets :data:`MODEL_ERROR_TIME`); 0, the default:
    each plant step's error independent."""
    linear_error: str = "off"
    """``kf`` only, with ``plant_step_s`` > 0: ``on`` adds the linear model's error against
    the nonlinear restoring moments at the estimate to that process noise
    (:mod:`kambara_env.fusion.model_error`; :data:`DERIVED`); ``off``, the default, not."""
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
        for name, off in (("q_adapt_max", "no adaptive process noise"),
                          ("q_thrusting", "none added while thrusting"),
                          ("plant_step_s", "no integrator error")):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"estimator setting '{name}' = {v!r}; expected a number "
                                 f">= 0 (0: {off})")
        tau = self.model_error_time_s
        taus = tau if isinstance(tau, (tuple, list)) else (tau,)
        if len(taus) not in (1, 6) or not all(
                isinstance(t, (int, float)) and math.isfinite(t) and t >= 0 for t in taus):
            raise ValueError(f"estimator setting 'model_error_time_s' = {tau!r}; expected a "
                             "number >= 0 of seconds or six (x, y, z, roll, pitch, heading)")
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
                              ("quantisation", QUANTISATION),
                              ("linear_error", LINEAR_ERROR)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"estimator setting '{name}' = {getattr(self, name)!r}; "
                                 f"expected one of {list(allowed)}")
        if len(self.initial_std) != N_STATE or not all(s > 0 for s in self.initial_std):
            raise ValueError(f"estimator setting 'initial_std' = {self.initial_std!r}; expected "
                             f"{N_STATE} positive standard deviations ({', '.join(STATE_NAMES)})")
