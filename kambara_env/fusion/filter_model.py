"""The model a :class:`~kambara_env.fusion.estimation.StateEstimator` filters with, on the
vehicle it believes: the bias states of the drifting sensor outputs, the quantised
outputs' intervals, the predict's (F, Gamma, Q) with the bias states appended, and the
``ekf``/``ukf`` callables: the transition (RK4 of the vehicle over the interval) and the
measurement of a sensor (its latency and bias states included), with their Jacobians.

:class:`FilterModel` is the part of the estimator that sets these up and evaluates them;
the estimator (its subclass) owns the filter, the predict/update calls and the
bookkeeping. The attributes it reads are set by
:meth:`StateEstimator.__init__ <kambara_env.fusion.estimation.StateEstimator>`:
``suite``, ``params``, ``settings``, ``_c`` (the believed kernel constants), ``_model``
(:class:`~kambara_env.fusion.linear_kf.LinearKFModel`), ``_h`` (the interval of the
predict under way), ``_work`` (RK4 scratch) and ``_delay`` (per sensor, e^{-A L} or None).
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env.vehicle.dynamics import N_STATE, rk4_kernel
from kambara_env.vehicle.linear import linearize


class FilterModel:
    """The set-up and the callables of the estimator's model (module docstring)."""

    def _bias_layout(self) -> None:
        """Every kind estimates every drifting sensor output as an extra state.

        A drift the filter ignores makes it overconfident where it hurts most: an
        accelerometer bias walk of 1e-3 m/s^2/sqrt(s) is, through the friction term,
        a velocity error of M b / mu, several times the filter's own velocity sigma after
        a minute. Each output with ``bias_walk > 0`` gets a state b (random walk, or
        Gauss-Markov with ``bias_tau_s``); the sample reads h(x) + b: in the sensor's own
        frame for ``ekf``/``ukf``, as R_hat b after the ``kf``'s attitude compensation for
        body-frame vectors. :attr:`x`, :attr:`P` and :attr:`std` are the 12 vehicle states.
        """
        self.bias_states: list[np.ndarray] = []
        self._bias_walk, self._bias_tau = [], []
        n = N_STATE
        for sensor in self.suite.sensors:
            channels = np.flatnonzero(sensor.bias_walk > 0)
            self.bias_states.append(np.arange(n, n + len(channels)))
            self._bias_walk.extend(sensor.bias_walk[channels])
            self._bias_tau.extend([sensor.bias_tau_s or math.inf] * len(channels))
            n += len(channels)
        self.n = n
        self._bias_walk = np.asarray(self._bias_walk)
        self._bias_tau = np.asarray(self._bias_tau)
        self._bias_channels = [np.flatnonzero(s.bias_walk > 0) for s in self.suite.sensors]
        self._bias_decay = np.ones(n - N_STATE)
        self._aug_cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    KF_ROTATED = {"accelerometer": 0, "motionpak": 3, "dvl": 0}
    """The first of the three rows the ``kf`` reads as R_hat b (a body-frame vector in
    the ground frame, :func:`~kambara_env.fusion.kf_update.kf_update`): its interval
    model reads b's quantised axes there
    (:func:`~estimators.quantised.interval_innovation_rotated`)."""

    def _sensor_quantum(self, sensor, scale2: float):
        """(delta, noise_var) of the sensor's outputs for ``quantisation: interval``
        (:mod:`estimators.quantised`; the noise is R's without the delta^2/12), or None:
        the white model (the setting, or no quantised output)."""
        delta = sensor.resolution
        if self.settings.quantisation == "white" or not np.any(delta > 0):
            return None
        return delta, scale2 * sensor.noise_var

    def _augmented_interval(self, h: float):
        """(F, Gamma, Q) of the state with bias states appended."""
        key = round(h, 12)
        hit = self._aug_cache.get(key)
        if hit is None:
            F, gamma, Q = self._model.interval(h)
            n = self.n
            Fa, Ga, Qa = np.eye(n), np.zeros((n, N_STATE)), np.zeros((n, n))
            Fa[:N_STATE, :N_STATE], Ga[:N_STATE], Qa[:N_STATE, :N_STATE] = F, gamma, Q
            decay = np.exp(-key / self._bias_tau)
            b = np.arange(N_STATE, n)
            Fa[b, b] = decay
            finite = np.isfinite(self._bias_tau)
            tau = np.where(finite, self._bias_tau, 1.0)
            qb = np.where(finite, self._bias_walk**2 * tau / 2 * (1 - decay**2),
                          self._bias_walk**2 * key)
            Qa[b, b] = qb
            hit = (Fa, Ga, Qa)
            if len(self._aug_cache) < 4096:
                self._aug_cache[key] = hit
        return hit

    def _transition(self, x, u):
        """EKF/UKF transition: RK4 of the vehicle over the interval; bias states decay
        (Gauss-Markov) or stay (random walk)."""
        s = np.array(x, dtype=np.float64)
        rk4_kernel(s[:N_STATE], np.asarray(u, dtype=np.float64), self._c, self._h, self._work)
        s[N_STATE:] *= self._bias_decay
        return s

    def _transition_jacobian(self, x, u):
        a, _ = linearize(self.params, x[:N_STATE], u)
        ah = a * self._h
        jac = np.diag(np.concatenate([np.ones(N_STATE), self._bias_decay]))
        jac[:N_STATE, :N_STATE] = np.eye(N_STATE) + ah + 0.5 * ah @ ah
        return jac

    def _measured_state(self, x, index):
        """The vehicle state the sample was measured at: x, or e^{-A L} x for a sensor
        with latency L (:meth:`LinearKFModel.backward`)."""
        delay = self._delay[index]
        return x[:N_STATE] if delay is None else delay @ x[:N_STATE]

    def _measurement(self, x, u, sensor, index):
        """A sensor's h on the vehicle states plus its bias states (sensor frame)."""
        z = sensor.h(self._measured_state(x, index), u)
        z[self._bias_channels[index]] += x[self.bias_states[index]]
        return z

    def _measurement_jacobian(self, x, u, sensor, index):
        H = np.zeros((sensor.dim, self.n))
        H[:, :N_STATE] = sensor.jacobian(self._measured_state(x, index), u)
        delay = self._delay[index]
        if delay is not None:
            H[:, :N_STATE] = H[:, :N_STATE] @ delay
        H[self._bias_channels[index], self.bias_states[index]] = 1.0
        return H
