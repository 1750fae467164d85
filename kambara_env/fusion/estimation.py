"""The estimator inside the observation pipeline: sensor samples in, a 12-state estimate out.

Three kinds, all on the ground-frame state of :mod:`kambara_env.vehicle.dynamics`:

``kf``
    The thesis' linear Kalman filter (sections 2.2.2-2.2.3), made to work at any heading
    the way the thesis proposes: the transition is the ZOH-discretised linear model
    (F = e^{A h}, friction and small-angle restoring moments), and the thrust enters
    through B rotated by the *estimated* attitude, Bd = (int_0^h e^{A s} ds) B(x_hat).
    Measurements are brought into the model's frame with the estimated attitude, so
    every H is constant:

    * depth -> z;  compass (TCM2, DGS3) -> phi, theta, psi (heading innovation wrapped);
    * accelerometer specific force f at the mount r ->
      a = R_hat (f - w x (w x r)) + (0, 0, g), modelled as rows DX, DY, DZ of A x + B u;
    * gyros -> the Euler rates;  DVL -> R_hat (v_b - w x r);  USBL -> p - R_hat r.
    * a sample delivered L s after it was measured (the USBL's 0.5 s) reads the state
      x(t - L) = e^{-A L} x(t): its H is H e^{-A L} (all three kinds,
      :meth:`~kambara_env.fusion.linear_kf.LinearKFModel.backward`).

    F and the process noise do not depend on the state, but the covariance does: the
    accelerometer's lever-arm rows of H are taken at the estimate (R_hat, the rates;
    :func:`~kambara_env.fusion.linear_kf.add_lever_arm`), and which samples are fused
    depends on the innovations through the gate (and on the health monitor's isolation).
``ekf``, ``ukf``
    The estimators library's EKF/UKF on the nonlinear model: the transition is RK4 of
    :func:`~kambara_env.vehicle.dynamics.rk4_kernel` over the interval, and each sensor's own
    ``h(state, thrust)`` (the definition that generates its data) with angle residuals
    wrapped.

All three append a bias state for every drifting sensor output (``_bias_layout``).

Process noise: white acceleration noise of spectral density ``q`` on each degree of
freedom (discretised exactly for a double integrator, Q = q [[h^3/3, h^2/2], [h^2/2, h]]),
by default 4e-4, the margin for what the model lacks (:mod:`kambara_env.fusion.settings`).
The ``DERIVED`` tuning takes only what the models say the fault-free plant has
(:mod:`kambara_env.fusion.process_noise`): a floor of white noise, the plant
integrator's truncation error and for the ``kf`` its linear model's error at the estimate
(:mod:`kambara_env.fusion.model_error`), and for the ``kf`` the linearised error of its
thrust turned with the estimated attitude; ``q_adapt_max`` adds
white noise up to that ceiling when the filter's own innovations say its model is wrong
(:mod:`kambara_env.fusion.adaptive_noise`). Every sample is fused at its own time stamp
(predict to it, then update).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from estimators import ExtendedKalmanFilter, KalmanFilter, UnscentedKalmanFilter
from estimators._common import gate_threshold
from estimators.angles import wrap_angle
from estimators.extended import wrap_angles
from estimators.unscented import circular_mean
from kambara_env.fusion.adaptive_noise import adapt_note, adaptive_noise, aq_size, config_array
from kambara_env.fusion.filter_model import FilterModel
from kambara_env.fusion.kf_update import kf_update
from kambara_env.fusion.linear_kf import LinearKFModel, measurement_matrix
from kambara_env.fusion.model_error import model_error_noise
from kambara_env.fusion.process_noise import kf_process_noise, midpoint_angles, thrusting_noise
from kambara_env.fusion.protocol import UpdateResult
from kambara_env.fusion.settings import EstimatorSettings  # noqa: F401  (re-exported)
from kambara_env.vehicle.dynamics import (
    N_STATE,
    N_THRUST,
    PSI,
    rotation_matrix,
)
from kambara_env.vehicle.params import VehicleParams

ESTIMATORS = ("kf", "ekf", "ukf")


def _no_default_measurement(x, u):
    # Every update names its sensor's own h; this default is never used.
    raise RuntimeError("StateEstimator updates always pass the sensor's measurement model")


class StateEstimator(FilterModel):
    """Fuses :class:`~kambara_env.sensors.SensorSuite` samples into a state estimate;
    implements the estimator protocol (:mod:`kambara_env.fusion.protocol`: ``reset``,
    ``predict``, ``update`` by sensor name, ``x``, ``P``). This class is the readable
    reference; the env's default path is compiled: the ``kf`` is fused inside the one
    step kernel (:mod:`kambara_env.envs.step_kernel` ->
    :func:`~kambara_env.fusion.kernels.fuse_kernel`, whose update is
    :func:`kambara_env.fusion.update_kernels.update`), and
    :meth:`fuse_compiled` runs a whole control step compiled for the ``kf``
    (:mod:`~kambara_env.fusion.compiled`) and the ``ekf``/``ukf``
    (:mod:`~kambara_env.fusion.nonlinear`) where the step kernel is not used.

    Parameters
    ----------
    kind
        ``"kf"``, ``"ekf"`` or ``"ukf"`` (module docstring).
    suite
        The sensors; each sensor's ``R`` is what the filter believes (its
        ``filter_model`` section sets mismatched beliefs).
    params
        The vehicle the filter believes in (may differ from the plant: mismatch).
    settings
        Tuning, :class:`EstimatorSettings`.
    """

    def __init__(self, kind: str, suite, params: VehicleParams,
                 settings: EstimatorSettings | None = None):
        if kind not in ESTIMATORS:
            raise ValueError(f"estimator = {kind!r}; expected one of {list(ESTIMATORS)}")
        self.kind = kind
        self.suite = suite
        self.params = params
        self.settings = settings or EstimatorSettings()
        self._c = params.kernel_constants()
        self.P0 = np.diag(np.square(self.settings.initial_std))
        self._model = LinearKFModel(params, self.settings.q_linear, self.settings.q_angular)
        self._aqc = config_array(self.settings)  # the adaptive process noise's rule
        self._h = 0.0  # the interval of the predict under way (EKF/UKF transition)
        self._bias_layout()
        scale2 = self.settings.noise_scale ** 2
        self._R = [np.ascontiguousarray(s.R * scale2) for s in suite.sensors]
        self._types = [s.TYPE for s in suite.sensors]
        self._quantum = [self._sensor_quantum(s, scale2) for s in suite.sensors]
        self._index = {s.name: i for i, s in enumerate(suite.sensors)}
        self._thrust = np.zeros(N_THRUST)
        self._work = np.empty((5, N_STATE))
        self._delay = [self._model.backward(s.latency_s) for s in suite.sensors]
        self._kf_H = [measurement_matrix(self._model.a, t, s.dim) for t, s in
                      zip(self._types, suite.sensors, strict=True)]
        self._kf_H = [H if d is None else H @ d for H, d in
                      zip(self._kf_H, self._delay, strict=True)]
        self._residuals = [wrap_angles(s.angle_components) if s.angle_components else None
                           for s in suite.sensors]
        self._means = [circular_mean(s.angle_components) if s.angle_components else None
                       for s in suite.sensors]
        self.filter = None
        self.reset(np.zeros(N_STATE))

    def reset(self, x0, P0=None) -> None:
        """Start from ``x0`` with covariance ``P0`` (default ``diag(initial_std^2)``)."""
        x0 = np.asarray(x0, dtype=np.float64)
        P0 = self.P0 if P0 is None else np.asarray(P0, dtype=np.float64)
        gate = self.settings.gate_probability
        # Drift starts at zero with the plant, so the bias states start (nearly) known.
        n = self.n
        xa = np.zeros(n)
        xa[:N_STATE] = x0
        Pa, Pr = np.eye(n) * 1e-12, np.eye(n) * 1e-12
        Pa[:N_STATE, :N_STATE], Pr[:N_STATE, :N_STATE] = P0, self.P0
        # placeholders: predict() sets F, B and Q for each interval
        Fa, _, Qa = self._augmented_interval(0.05)
        if self.kind == "kf":
            self.filter = KalmanFilter(Fa, np.zeros((n, N_THRUST)), np.zeros((1, n)),
                                       Qa, np.eye(1), xa, Pa, gate_probability=gate,
                                       P0_reset=Pr)
        elif self.kind == "ekf":
            self.filter = ExtendedKalmanFilter(
                self._transition, _no_default_measurement, Qa, np.eye(1), xa, Pa,
                F_jac=self._transition_jacobian, gate_probability=gate, P0_reset=Pr)
        else:
            self.filter = UnscentedKalmanFilter(
                self._transition, _no_default_measurement, Qa, np.eye(1), xa, Pa,
                alpha=0.3, residual_x=wrap_angles([PSI]), mean_x=circular_mean([PSI]),
                gate_probability=gate, P0_reset=Pr)
        self.filter.adapt = np.zeros(aq_size(len(self.suite.sensors)))  # adaptive_noise
        self.nis_sum = 0.0
        self.nis_dof = 0
        self.n_updates = 0

    # ---- filtering -----------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The 12-state estimate (a view; bias states, if any, follow it in the filter)."""
        return self.filter.x[:N_STATE]

    @property
    def P(self) -> np.ndarray:
        return self.filter.P[:N_STATE, :N_STATE]

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.filter.P)[:N_STATE], 0.0))

    @property
    def n_gated(self) -> int:
        return self.filter.n_gated

    @property
    def n_resets(self) -> int:
        return self.filter.n_resets

    def predict(self, thrust: np.ndarray, h: float) -> None:
        """Advance the estimate by ``h`` seconds with the thrust the filter believes
        (protocol: ``h = 0`` only sets the thrust the following updates model)."""
        self._thrust = thrust
        if h == 0.0:
            return
        f = self.filter
        Qm = model_error_noise(self, h, thrust)  # at the prior estimate
        if self.kind == "kf":
            F, gamma, Q = self._augmented_interval(h)
            Q = thrusting_noise(self, adaptive_noise(self, Q, h), h, thrust)
            Q = Q if Qm is None else Q + Qm
            x = f.x
            f.F = F
            f.GQGt = kf_process_noise(self, F, gamma, Q, thrust, h)
            angles = ((x[6], x[8], x[10]) if self.settings.thrust_direction == "off"
                      else midpoint_angles(x, h))
            np.copyto(f.B, gamma @ self._model.rotate_input(rotation_matrix(*angles)))
        else:
            F, _, Q = self._augmented_interval(h)
            Q = thrusting_noise(self, adaptive_noise(self, Q, h), h, thrust)
            Q = Q if Qm is None else Q + Qm
            self._h = h
            self._bias_decay = np.diag(F)[N_STATE:]
            f.Q = Q
        f.predict(thrust)
        f.x[PSI] = wrap_angle(f.x[PSI])

    def update(self, sensor, z: np.ndarray, t):
        """Protocol update: fuse sample ``z`` of the sensor named ``sensor`` (delivered at
        ``t``, where the last :meth:`predict` brought the estimate) with the thrust of
        that predict; returns an :class:`UpdateResult` whose ``innovation``/``S`` are the
        filter's (for ``kf`` in the attitude-compensated frame of :meth:`_kf_update`).

        The index form ``update(index, z, thrust) -> bool`` (an int sensor index and the
        thrust) is :meth:`update_index`, kept for callers of the pre-protocol API."""
        if not isinstance(sensor, str):
            return self.update_index(int(sensor), z, t)
        index = self._index.get(sensor)
        if index is None:
            raise ValueError(f"update: sensor {sensor!r} unknown; the suite has "
                             f"{list(self._index)}")
        ok = self.update_index(index, z, self._thrust)
        f = self.filter
        return UpdateResult(ok, np.array(f.y), np.array(f.S), float(f.nis))

    def probe(self, sensor: str, z: np.ndarray, t) -> UpdateResult:
        """:meth:`update` without its effect: the innovation statistics of the sample at
        the current estimate (an isolated sensor, :mod:`kambara_env.fusion.health`),
        with the filter, its counters and the NIS sums restored afterwards (arrays in
        place, so views of them stay valid)."""
        f = self.filter
        saved = dict(f.__dict__)
        values = {k: v.copy() if isinstance(v, np.ndarray) else copy.copy(v)
                  for k, v in saved.items()}
        sums = (self.nis_sum, self.nis_dof, self.n_updates)
        try:
            res = self.update(sensor, z, t)
        finally:
            for k in list(f.__dict__):
                if k not in saved:
                    del f.__dict__[k]
            for k, ref in saved.items():
                if isinstance(ref, np.ndarray):
                    np.copyto(ref, values[k])
                    f.__dict__[k] = ref
                else:
                    f.__dict__[k] = values[k]
            self.nis_sum, self.nis_dof, self.n_updates = sums
        self._note(self._index[sensor], res.nis, len(z))  # a tested-only sample counts too
        return res

    def update_index(self, index: int, z: np.ndarray, thrust: np.ndarray) -> bool:
        """Fuse one sample ``z`` of sensor ``index``; False if it was gated."""
        R = self._R[index]
        sensor = self.suite.sensors[index]
        if self.kind == "kf":
            ok = self._kf_update(index, sensor, z, R, thrust)
        else:
            ok = self.filter.update(
                z, thrust, h=lambda x, u: self._measurement(x, u, sensor, index),
                **({"H_jac": lambda x, u: self._measurement_jacobian(x, u, sensor, index)}
                   if self.kind == "ekf" else {}),
                R=R, quantum=self._quantum[index],
                **({"residual": self._residuals[index]} if self.kind == "ekf"
                   else {"residual_z": self._residuals[index], "mean_z": self._means[index]}))
            self.filter.x[PSI] = wrap_angle(self.filter.x[PSI])
        nis = self.filter.nis
        self._note(index, nis, len(z))
        if math.isfinite(nis) and ok:
            self.nis_sum += nis
            self.nis_dof += len(z)
            self.n_updates += 1
        return ok

    def _note(self, index: int, nis: float, dim: int) -> None:
        """A sample of sensor ``index``, accepted or not: its NIS into the adaptive process
        noise's window."""
        if self._aqc[0]:
            p = self.filter.gate_probability
            gate = math.inf if p is None else gate_threshold(dim, p)
            adapt_note(self.filter.adapt, index, nis, dim, gate)

    def _kf_update(self, index, sensor, z, R, thrust) -> bool:
        """The ``kf``'s attitude-compensated update
        (:func:`~kambara_env.fusion.kf_update.kf_update`)."""
        return kf_update(self, index, sensor, z, R, thrust)

    use_compiled = True
    """Let :meth:`fuse_compiled` run (set False to force the Python path)."""

    def fuse_compiled(self, t: float, dt: float, thrust: np.ndarray, n: int, sensor_idx,
                      times, values, valid, held=None, health=None) -> bool:
        """One control step [t, t + dt) of :meth:`predict`/:meth:`update` calls in one
        compiled kernel (:mod:`kambara_env.fusion.compiled`): every valid sample of the rows
        ``[:n]`` (sorted by time) fused at its own time, then a predict to ``t + dt``;
        ``held`` (optional) receives each valid sample at its sensor's offset in the
        concatenated outputs. Same estimate, covariance, gating, NIS sums and
        divergence resets as the Python calls. Returns False, having changed nothing,
        where it does not apply (not ``kf``, ``ekf`` or ``ukf``, no common time grid of the
        sensor clocks, a step off that grid, ``on_divergence='raise'``): then make the Python calls.
        ``health`` (optional, :class:`~kambara_env.fusion.health.HealthMonitor`): its
        isolated sensors are only tested, and it takes the step's samples at the end."""
        if not self.use_compiled or self.filter.on_divergence != "reset":
            return False
        cached = self.__dict__.get("_fusion")
        if cached is None or cached[0] != dt:
            if self.kind == "kf":
                from kambara_env.fusion.compiled import CompiledFusion as Fusion
            else:  # ekf, ukf
                from kambara_env.fusion.nonlinear import NonlinearFusion as Fusion

            cached = self._fusion = (dt, Fusion.build(self, dt))
        fusion = cached[1]
        if fusion is None:
            return False
        return fusion.fuse(self, t, thrust, n, sensor_idx, times, values, valid, held,
                           health)

    def step_nis(self) -> tuple[float, int]:
        """(sum of NIS, sum of degrees of freedom) since the last call; resets both."""
        out = (self.nis_sum, self.nis_dof)
        self.nis_sum, self.nis_dof = 0.0, 0
        return out
