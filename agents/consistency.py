"""Consistency diagnosis by elimination (issue 11, section 3): the matched-model run.

A plant that *is* the filter's model: the ``kf``'s own linear transition (F, Gamma, Q of
:meth:`~kambara_env.fusion.estimation.StateEstimator._augmented_interval`, bias states
included) drives the truth with process noise ``plant_q_scale`` times the filter's Q,
and every sensor sample is the filter's own measurement model (each sensor's ``h`` at
the state it was measured at, plus its bias states) plus Gaussian noise of exactly the
filter's R, fused at its own time stamp; the initial error is drawn from N(0, P0). A
correct filter scored at the right time has E[e' P^-1 e] = n at every step (Bar-Shalom,
Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001,
section 5.4.2: the NEES of a consistent filter is chi-square with n dof), so

* ``plant_q_scale = 1``: NEES/dof 1; anything else is a bug in the filter or the scoring
  (Q added twice or not scaled by the interval, R unlike the noise, NEES taken at
  another time than the truth, a heading not wrapped, P0 unlike the initial error);
* ``plant_q_scale = 0`` is the env's fault-free thesis plant at rest (no process noise
  at all): the filter's Q is then pure pessimism, and the NEES falls below 1 by how much
  Q dominates P (``scripts/consistency.py --diagnose`` prints both).
"""

from __future__ import annotations

import math

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.fusion.estimation import EstimatorSettings, StateEstimator
from kambara_env.sensors.suite import SensorSuite
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, PSI, Z
from kambara_env.vehicle.params import VehicleParams


def _events(suite: SensorSuite, duration_s: float, control_period: float):
    """Sorted (time, kind, sensor index): kind 0 a sample delivered at tick / rate +
    latency, kind 1 the end of a control step (where the NEES is scored, as the env does)."""
    ev = []
    for i, s in enumerate(suite.sensors):
        for k in range(int(math.ceil(duration_s * s.rate_hz - 1e-9))):
            ev.append((k / s.rate_hz + s.latency_s, 0, i))
    for k in range(1, int(round(duration_s / control_period)) + 1):
        ev.append((k * control_period, 1, -1))
    return sorted(ev)


def matched_model_run(suite: str | dict = "positioning", seed: int = 0,
                      duration_s: float = 10.0, plant_q_scale: float = 1.0,
                      settings: EstimatorSettings | None = None,
                      control_period: float = 0.05):
    """One matched-model episode of the Python ``kf``.

    Returns ``(nees, ratio)``: the NEES e' P^-1 e over the 12 vehicle states at the end
    of every control step (shape (steps,)), and e_i^2 / P_ii per state and step
    (shape (steps, 12)). Every draw comes from ``numpy.random.default_rng(seed)``.
    """
    params = VehicleParams()
    sensors = SensorSuite(suite, params=params)
    est = StateEstimator("kf", sensors, params, settings or EstimatorSettings())
    rng = np.random.default_rng(seed)
    n, thrust = est.n, np.zeros(N_THRUST)
    x = np.zeros(n)
    x[Z] = 1.5
    x0 = x[:N_STATE] + np.sqrt(np.diag(est.P0)) * rng.standard_normal(N_STATE)
    est.reset(x0, est.P0)
    chol: dict[float, np.ndarray] = {}
    t, nees, ratio = 0.0, [], []
    for te, kind, i in _events(sensors, duration_s, control_period):
        h = te - t
        if h > 1e-12:
            est.predict(thrust, h)
            F, _, Q = est._augmented_interval(h)
            key = round(h, 12)
            if key not in chol:  # Q's bias block is diagonal, the vehicle block PSD
                w, V = np.linalg.eigh(plant_q_scale * Q)
                chol[key] = V * np.sqrt(np.maximum(w, 0.0))
            x = F @ x + chol[key] @ rng.standard_normal(n)
            t = te
        if kind == 0:
            s = sensors.sensors[i]
            R = est._R[i]
            z = est._measurement(x, thrust, s, i) + np.sqrt(np.diag(R)) * rng.standard_normal(s.dim)
            est.update(s.name, z, te)
        else:
            e = x[:N_STATE] - est.x
            e[PSI] = wrap_angle(e[PSI])
            P = est.P
            nees.append(float(e @ np.linalg.solve(P, e)))
            ratio.append(e**2 / np.diag(P))
    return np.asarray(nees), np.asarray(ratio)
