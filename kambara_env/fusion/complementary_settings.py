"""The tuning of the ``complementary`` built-in (:mod:`kambara_env.fusion.complementary`):
:class:`ComplementarySettings`, every field of which the env's ``estimator_config`` sets;
its consistent preset is :data:`kambara_env.fusion.settings.COMPLEMENTARY_DERIVED`."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from kambara_env.fusion.settings import QUANTISATION
from kambara_env.fusion.steady_gains import GAINS

LATENCY = ("ignore", "backward")
"""Values of ``latency``."""


@dataclass(frozen=True)
class ComplementarySettings:
    """Time constants [s] and process noise; every field can be set in
    ``estimator_config`` (``initial_std`` is the env's and is accepted and ignored).
    :data:`~kambara_env.fusion.settings.COMPLEMENTARY_DERIVED` is the consistent tuning
    (README *Consistency*)."""

    depth_tau_s: float = 0.5
    attitude_tau_s: float = 0.5
    tilt_tau_s: float = 5.0
    velocity_tau_s: float = 1.0
    position_tau_s: float = 3.0
    q_linear: float = 1.0e-5
    """White acceleration noise density of x, y, z [(m/s^2)^2 s]: what the believed
    model's mean misses (the predict follows the model, so this is smaller than the
    Kalman filters' 4e-4)."""
    q_angular: float = 1.0e-5
    """White angular acceleration noise density [(rad/s^2)^2 s]."""
    accel_bias_tau_s: float = 10.0
    """Time constant of the accelerometers' fixed-gain bias estimate."""
    plant_step_s: float = 0.0
    """The plant's RK4 step [s]: > 0 adds, each predict, the process noise of the model
    error the ``ekf`` gets (it predicts with RK4 of the believed model like the
    ``ekf``): :func:`~kambara_env.fusion.model_error.model_error_covariance` with
    ``own_rk4``; 0, the default, none."""
    model_error_time_s: float | tuple[float, ...] = 0.0
    """Correlation time [s] of that model error (one, or one per degree of freedom;
    :func:`~kambara_env.fusion.model_error.coherence_factors`)."""
    quantisation: str = "white"
    """``white`` (a quantised output's step Delta as white noise Delta^2/12 in R, the
    default) or ``interval`` (the reading as the interval [z - Delta/2, z + Delta/2],
    :mod:`estimators.quantised`; the fixed gain acts on the interval's conditional mean
    innovation, :meth:`ComplementaryFilter._interval`)."""
    latency: str = "ignore"
    """``ignore`` (a sample read as the present state's, the default) or ``backward``
    (read as h(e^{-A L} x), the state L = ``latency_s`` before, as the Kalman filters
    read it: :meth:`~kambara_env.fusion.linear_kf.LinearKFModel.backward`)."""
    gate_probability: float | None = 0.9999
    gains: str = "fixed"
    """``fixed`` (the time constants above, the default) or ``steady_state``: each
    correction's gain that of the steady-state Kalman filter of its channel
    (:mod:`kambara_env.fusion.steady_gains`) from the sensor's R and period and the
    channel's process noise, ``q_linear`` / ``q_angular`` plus ``design_q``; the
    accelerometers' bias gain from their ``bias_walk`` (the ``*_tau_s`` fields are then
    unused)."""
    design_q: float | tuple[float, ...] = 0.0
    """With ``gains: steady_state``: the white acceleration density [m^2/s^3, rad^2/s^3]
    of the model error at the design operating point, one or six (x, y, z, roll, pitch,
    heading), added to ``q_linear`` / ``q_angular`` (:data:`~kambara_env.fusion.settings.
    DESIGN_Q`, measured by ``scripts/gain_design.py``)."""

    @classmethod
    def from_config(cls, config: dict) -> ComplementarySettings:
        names = {f.name for f in fields(cls)}
        cfg = {k: v for k, v in config.items() if k != "initial_std"}
        bad = sorted(set(cfg) - names)
        if bad:
            raise ValueError(f"estimator 'complementary': estimator_config key(s) {bad} "
                             f"unknown; valid: {sorted(names)} (and initial_std); its "
                             "consistent tuning, the counterpart of the Kalman filters' "
                             "DERIVED, is kambara_env.fusion.settings.COMPLEMENTARY_DERIVED")
        for key in ("model_error_time_s", "design_q"):
            if isinstance(cfg.get(key), list):
                cfg[key] = tuple(cfg[key])
        out = cls(**cfg)
        for f in fields(cls):
            v = getattr(out, f.name)
            ok, expected = _field_ok(f.name, v)
            if not ok:
                raise ValueError(f"estimator 'complementary': estimator_config '{f.name}' = "
                                 f"{v!r}; expected {expected}")
        return out


def _field_ok(name: str, v) -> tuple[bool, str]:
    """(valid?, what is expected) of one :class:`ComplementarySettings` field."""
    def number(x, lo_open):
        return (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                and (x > 0 if lo_open else x >= 0))

    if name == "gate_probability":
        return (v is None or (isinstance(v, float) and 0.0 < v < 1.0),
                "a probability in (0, 1) or null")
    if name in ("quantisation", "latency", "gains"):
        allowed = {"quantisation": QUANTISATION, "latency": LATENCY, "gains": GAINS}[name]
        return v in allowed, f"one of {list(allowed)}"
    if name == "plant_step_s":
        return number(v, False), "a number >= 0 of seconds (0: no model error)"
    if name in ("model_error_time_s", "design_q"):
        taus = v if isinstance(v, tuple) else (v,)
        unit = "of seconds" if name == "model_error_time_s" else "[unit^2/s^3]"
        return (len(taus) in (1, 6) and all(number(t, False) for t in taus),
                f"a number >= 0 {unit} or six (x, y, z, roll, pitch, heading)")
    return number(v, True), "a positive number"
