"""``complementary``: the cheap estimator a small AUV runs, written only against the
estimator protocol (:mod:`kambara_env.fusion.protocol`); not a Kalman filter.

The state is six channels of (value, rate): (x, dx), (y, dy), (z, dz), (phi, dphi),
(theta, dtheta), (psi, dpsi). Between samples the mean follows the believed vehicle model
(RK4 of :func:`~kambara_env.vehicle.dynamics.rk4_kernel` with the thrust: dead reckoning
of x and y where no sensor fixes them); with a gyro, the angles integrate the gyro's Euler
rates instead (the high-frequency half of the complementary pair). Each sample corrects
the channels it observes with fixed gains, from its innovation ``y = z - h(x, thrust)``:

========================  ==================================================================
depth                     z: alpha-beta, ``depth_tau_s``
tcm2, dgs3                phi, theta, psi: alpha-beta (first order when a gyro gives the
                          rates), ``attitude_tau_s``
accelerometer (and the    tilt: phi, theta through the gravity part of the specific force,
MotionPak's)              f_g = R' (0, 0, -g), first order, ``tilt_tau_s``
MotionPak gyro            the Euler rates from the body rates, taken as measured (gain 1;
                          never gated, but a saturated sample is rejected and the model's
                          rates are used until the gyro is back in range)
dvl                       dx, dy, dz: first order, ``velocity_tau_s``
usbl                      x, y: alpha-beta, ``position_tau_s``
========================  ==================================================================

Gains: a position-type correction of a sensor with period T uses
``alpha = 1 - exp(-T / tau)`` (a first-order complementary filter of time constant tau:
a step in the measurement decays as exp(-t / tau)) and, with a rate to estimate, the
Benedict-Bordner ``beta = alpha^2 / (2 - alpha)`` on the rate (``rate += beta / T * y``).
With ``gains: steady_state`` (:data:`~kambara_env.fusion.settings.COMPLEMENTARY_DERIVED`)
each correction's gains are instead those of the steady-state Kalman filter of its
channel (Higgins 1975: a complementary filter is that filter), from the sensor's R and
period and the channel's process noise (:mod:`kambara_env.fusion.steady_gains`,
:meth:`ComplementaryFilter._steady_gains`), and the accelerometers' bias gain from their
``bias_walk``.

Covariance: the exact covariance of this fixed-gain estimator's error, to first order.
Whatever the gains, the error e = x_hat - x of a linear(ised) estimator that predicts
with F and corrects with x_hat += K y obeys e- = F e + w and e+ = (I - K H) e- - K v,
so P- = F P F' + Q and P+ = (I - K H) P- (I - K H)' + K R K' hold for ANY gain K (the
Kalman gain is only the K that minimises P+). Here F = I + A h + (A h)^2 / 2 with A the
believed model's analytic Jacobian at the estimate
(:func:`~kambara_env.vehicle.dynamics.jacobian_kernel`, the EKF's F; with a gyro the
angle rows integrate the held gyro rates instead), Q the white acceleration noise
``q_linear`` / ``q_angular`` of every (value, rate) pair, H the sensor's full Jacobian
(so a tilt error's leak into the accelerometer's specific force, the lever arm and the
channels' coupling through the model are all in P), K the fixed gains below mapped
into the state, R the sample's noise. The innovation covariance is S = H P H' + R.

Sensor drift (every output with ``bias_walk > 0``, as the Kalman filters have it) gets
an extra state b, the sample reading h(x) + b: random walk (or Gauss-Markov with
``bias_tau_s``) in Q, starting at zero with the plant. The accelerometers' biases are
estimated with a fixed gain, ``b += (1 - exp(-T / accel_bias_tau_s)) y`` (the compass
ties the tilt and the depth sensor the heave, so the residual that remains is the
bias); the others (a depth sensor's drift: nothing else sees depth) are not estimated
(gain 0) but kept in P, so S grows with the drift the filter cannot remove.

Start-up: the ``k``-th accepted sample of a sensor corrects with the larger of the fixed
gain and the expanding-memory one of a least-squares fit of its first k samples
(:func:`startup_gains`), as alpha-beta trackers are commonly initialised. Fixed gains
alone take several time constants to remove the initial error (the depth rate's beta is
5e-5 at 200 Hz), and while that error is comparable to R the innovations of a fixed-gain
filter are correlated from sample to sample, which a window chi-square test (the health
monitor's, :mod:`kambara_env.fusion.health`) reads as a fault although P is right: an
episode's 2-sigma depth-rate error still left 4 s after the start gave depth innovations
of mean +0.7 sigma for a second, window NIS/dof 1.65 over 200 samples. With the
least-squares start the same episode's depth error is 0.1-0.2 mm (sigma 1.1 mm) from
0.3 s on, and the depth innovations average +0.02 sigma.

Gating: a sample whose NIS (y' S^-1 y, S = H P H' + R) passes the chi-square
``gate_probability`` quantile is rejected.

The consistent tuning (:data:`~kambara_env.fusion.settings.COMPLEMENTARY_DERIVED`,
issue 11 section 3) changes four pieces of the defaults, each from the noise models:
the white q becomes a 1e-50 floor plus the model error of its RK4 predict
(``plant_step_s``: the ``ekf``'s term of :mod:`kambara_env.fusion.model_error`, zero at
rest); quantised outputs are read as intervals (``quantisation: interval``,
:meth:`ComplementaryFilter._interval`: a level vehicle stays on one grid point of the
TCM2's 0.2 deg, the reading's error is then a fixed function of the attitude, not white
noise, and the white Delta^2/12 in R makes P too large or too small depending on the
position on the grid); and a sample with latency L reads h(e^{-A L} x)
(``latency: backward``), the state it was measured at, as the Kalman filters read it;
and the gains are the channels' steady-state Kalman gains (``gains: steady_state``), so
small at its model error that the least-squares start carries every vehicle channel
through an episode.
"""

from __future__ import annotations

import math

import numpy as np

from estimators.angles import wrap_angle
from estimators.quantised import apply_quantum
from kambara_env.fusion.complementary_settings import ComplementarySettings
from kambara_env.fusion.linear_kf import LinearKFModel
from kambara_env.fusion.model_error import coherence_factors, model_error_covariance
from kambara_env.fusion.protocol import UpdateResult
from kambara_env.fusion.steady_gains import steady_alpha, steady_alpha_beta
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, jacobian_kernel, rk4_kernel

_PAIRS = ((0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11))
_X, _Y, _Z, _PHI, _THETA, _PSI = 0, 2, 4, 6, 8, 10
_ANGULAR = (_PHI, _THETA, _PSI)


def alpha_beta(period: float, tau: float) -> tuple[float, float]:
    """(alpha, beta) of a correction every ``period`` s with time constant ``tau``."""
    a = 1.0 - math.exp(-period / tau)
    return a, a * a / (2.0 - a)


def startup_gains(k: int, second_order: bool) -> tuple[float, float]:
    """(alpha_k, beta_k) of the least-squares (expanding-memory) fit of the first ``k``
    samples: a line, ``2 (2k - 1) / (k (k + 1))`` and ``6 / (k (k + 1))`` (beta 0 at
    k = 1: one sample fixes no rate), or a constant, ``1 / k`` (the running mean)."""
    if not second_order:
        return 1.0 / k, 0.0
    return 2.0 * (2 * k - 1) / (k * (k + 1)), (6.0 / (k * (k + 1)) if k > 1 else 0.0)


class ComplementaryFilter:
    """The estimator of the module docstring; ``ComplementaryFilter(sensors, params,
    config)`` as the protocol constructs it. ``x`` (n,) and ``P`` (n, n): the 12 vehicle
    states, then the bias states (:meth:`_bias_layout`)."""

    def __init__(self, sensors, params, config: dict):
        self.settings = s = ComplementarySettings.from_config(dict(config))
        self.sensors = {d.name: d for d in sensors}
        self._c = params.kernel_constants()
        self._g = float(params.g)
        self._work = np.empty((5, N_STATE))
        self._rot = np.empty((4, 3, 3))
        self._A, self._B = np.empty((N_STATE, N_STATE)), np.empty((N_STATE, N_THRUST))
        self._u = np.zeros(N_THRUST)
        self._gyro = any(d.type == "motionpak" for d in sensors)
        self._chi2 = {}
        if s.gate_probability is not None:
            from scipy.stats import chi2

            self._chi2 = {m: float(chi2.ppf(s.gate_probability, m)) for m in range(1, 7)}
        self._bias_layout(sensors)
        self._steady = self._steady_gains(sensors) if s.gains == "steady_state" else {}
        self._model = model = LinearKFModel(params, s.q_linear, s.q_angular)
        self._fac = coherence_factors(model.a, s.plant_step_s, s.model_error_time_s)
        self._delay = {d.name: (model.backward(d.latency_s) if s.latency == "backward"
                                else None) for d in sensors}
        self._q_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.x = np.zeros(self.n)
        self.P = np.eye(self.n)
        self._gyro_rates = None
        self._count = dict.fromkeys(self.sensors, 0)  # accepted samples since reset

    def _bias_layout(self, sensors) -> None:
        """One bias state per drifting output (``bias_walk > 0``), in sensor order:
        ``self._bias[name] = (output channels, state indices, fixed gain per channel)``,
        the gain ``1 - exp(-T / accel_bias_tau_s)`` for accelerometer outputs, else 0."""
        n, walk, tau = N_STATE, [], []
        self._bias = {}
        steady = self.settings.gains == "steady_state"
        for d in sensors:
            ch = np.flatnonzero(np.asarray(d.bias_walk) > 0)
            accel = [c for c in ch if d.type == "accelerometer"
                     or (d.type == "motionpak" and c >= 3)]

            def gain(c, d=d):  # steady: the walk read through R (module docstring)
                if steady:
                    return steady_alpha(1.0 / d.rate_hz, float(d.R[c, c]),
                                        float(np.asarray(d.bias_walk)[c]) ** 2)
                return 1.0 - math.exp(-1.0 / (d.rate_hz * self.settings.accel_bias_tau_s))

            self._bias[d.name] = (ch, np.arange(n, n + len(ch)),
                                  np.array([gain(c) if c in accel else 0.0 for c in ch]))
            walk.extend(np.asarray(d.bias_walk)[ch])
            tau.extend([d.bias_tau_s or math.inf] * len(ch))
            n += len(ch)
        self.n = n
        self._walk, self._btau = np.array(walk, dtype=np.float64), np.array(tau)

    def _noise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Q, bias decay) of an interval ``dt``: white acceleration noise on every
        (value, rate) pair, the bias states' walk (or Gauss-Markov drift)."""
        key = round(dt, 12)
        hit = self._q_cache.get(key)
        if hit is None:
            s, Q = self.settings, np.zeros((self.n, self.n))
            for c, (i, j) in enumerate(_PAIRS):
                q = s.q_linear if c < 3 else s.q_angular
                Q[i, i], Q[i, j], Q[j, i], Q[j, j] = (q * dt**3 / 3, q * dt**2 / 2,
                                                      q * dt**2 / 2, q * dt)
            finite = np.isfinite(self._btau)
            tau = np.where(finite, self._btau, 1.0)
            decay = np.where(finite, np.exp(-dt / tau), 1.0)
            b = np.arange(N_STATE, self.n)
            Q[b, b] = np.where(finite, self._walk**2 * tau / 2 * (1 - decay**2),
                               self._walk**2 * dt)
            hit = (Q, decay)
            if len(self._q_cache) < 4096:
                self._q_cache[key] = hit
        return hit

    # ---- protocol ------------------------------------------------------------------
    def reset(self, x0, P0) -> None:
        self.x = np.zeros(self.n)
        self.x[:N_STATE] = np.asarray(x0, dtype=np.float64)[:N_STATE]
        self.P = np.eye(self.n) * 1e-12  # the drift starts at zero with the plant
        self.P[:N_STATE, :N_STATE] = np.asarray(P0, dtype=np.float64)[:N_STATE, :N_STATE]
        self._gyro_rates = None
        self._count = dict.fromkeys(self.sensors, 0)

    def predict(self, thrust, dt: float) -> None:
        self._u = np.asarray(thrust, dtype=np.float64)
        if dt <= 0.0:
            return
        v, n, s = self.x[:N_STATE], self.n, self.settings
        Qm = (model_error_covariance(v, self._u, self._c, self._model.a, self._model.b,
                                     s.plant_step_s, dt, True, False, self._fac, n)
              if s.plant_step_s > 0.0 else 0.0)  # at the prior estimate, as the ekf's
        jacobian_kernel(v, self._u, self._c, self._rot, self._A, self._B)
        F = np.eye(n)
        ah = self._A * dt
        F[:N_STATE, :N_STATE] += ah + 0.5 * ah @ ah
        if self._gyro_rates is not None:
            angles_before = v[6:12:2].copy()
        rk4_kernel(v, self._u, self._c, dt, self._work)
        if self._gyro_rates is not None:  # the angles integrate the held gyro rates
            v[7:12:2] = self._gyro_rates
            v[6:12:2] = angles_before + self._gyro_rates * dt
            for a in _ANGULAR:
                F[a:a + 2, :] = 0.0
                F[a, a], F[a, a + 1], F[a + 1, a + 1] = 1.0, dt, 1.0
        v[_PSI] = wrap_angle(v[_PSI])
        Q, decay = self._noise(dt)
        b = np.arange(N_STATE, n)
        F[b, b] = decay
        self.x[N_STATE:] *= decay
        P = F @ self.P @ F.T + Q + Qm
        self.P = 0.5 * (P + P.T)

    def update(self, sensor: str, z, t: float) -> UpdateResult:
        d = self.sensors[sensor]
        x, v = self.x, self.x[:N_STATE]
        ch, states, bias_gain = self._bias[sensor]
        delay = self._delay[sensor]
        seen = v if delay is None else delay @ v  # the state the sample was measured at
        zhat = d.h(seen, self._u)
        zhat[ch] += x[states]
        y = np.asarray(z, dtype=np.float64) - zhat
        for j in d.angle_components:
            y[j] = wrap_angle(y[j])
        H = np.zeros((d.dim, self.n))
        H[:, :N_STATE] = d.jacobian(seen, self._u)
        if delay is not None:
            H[:, :N_STATE] = H[:, :N_STATE] @ delay
        H[ch, states] = 1.0
        S = H @ self.P @ H.T + d.R
        y, S, R, keep, corr = self._interval(d, y, S)
        nis = float(y @ np.linalg.solve(S, y)) + corr
        if d.type == "motionpak":
            lo, hi = d.output_range[:3, 0], d.output_range[:3, 1]
            if np.any(np.asarray(z[:3]) <= lo) or np.any(np.asarray(z[:3]) >= hi):
                self._gyro_rates = None  # saturated: the model's rates until it recovers
                return UpdateResult(False, y, S, nis)
        elif nis > self._chi2.get(d.dim, math.inf):
            return UpdateResult(False, y, S, nis)
        self._count[sensor] += 1
        K = self._gain(d, v, self._count[sensor])
        K[states, ch] = bias_gain
        K *= keep  # the gain on the conditional mean innovation keep * y (_interval)
        x += K @ y
        x[_PSI] = wrap_angle(x[_PSI])
        A = np.eye(self.n) - K @ H
        P = A @ self.P @ A.T + K @ R @ K.T  # exact for any K (module docstring)
        self.P = 0.5 * (P + P.T)
        if d.type == "motionpak":
            self._gyro_rates = x[7:12:2].copy()
        return UpdateResult(True, y, S, nis)

    def _interval(self, d, y, S):
        """(y', S', R', keep, NIS correction): with ``quantisation: interval`` each
        quantised output read as the interval [z - Delta/2, z + Delta/2]
        (:func:`estimators.quantised.apply_quantum`: y' = m s / (s - v), S' = s^2 / (s - v),
        R' = R + S' - S, Curry's moment match), else y, S, d.R, 1, 0 unchanged.

        A fixed gain K acts on the interval's conditional mean innovation m = keep y'
        (keep = (s - v) / s per output, 1 where the interval model is not applied), so
        x+ = x + (K keep) y', and the Joseph form with the gain K keep and R' is this
        estimator's exact covariance under the model's Gaussian prior: with
        K_o = P H' / s, P+ = P - K_o (s - v) K_o' + (K - K_o)(s - v)(K - K_o)', which is
        (I - G H) P (I - G H)' + G R' G' for G = K keep (G = K_o keep: Curry's update)."""
        ones = np.ones(d.dim)
        if (self.settings.quantisation != "interval" or d.resolution is None
                or not np.any(d.resolution > 0)):
            return y, S, d.R, ones, 0.0
        y2, S2, R2, corr = apply_quantum((d.resolution, d.noise_var), y, S, d.R, d.dim)
        s = np.diag(S) - np.diag(d.R) + d.noise_var
        changed = np.diag(S2) != np.diag(S)
        keep = np.where(changed, s / np.diag(S2), 1.0)
        return y2, S2, R2, keep, corr

    # ---- the fixed gains -----------------------------------------------------------
    def _corrections(self, d, x):
        """(output rows, state columns, 'value'|'rate'|'set', tau, Jacobian block) of
        every correction a sample of ``d`` makes."""
        s, typ = self.settings, d.type
        if typ == "depth":
            return [([0], [_Z], "value", s.depth_tau_s, d.jacobian(x, self._u)[:, [_Z]])]
        if typ in ("tcm2", "dgs3"):
            return [([0, 1, 2], list(_ANGULAR), "value", s.attitude_tau_s, _EYE3)]
        if typ == "accelerometer":
            return [([0, 1, 2], [_PHI, _THETA], "value", s.tilt_tau_s, self._tilt_jac(x))]
        if typ == "motionpak":
            return [([0, 1, 2], [7, 9, 11], "set", 0.0, np.linalg.inv(_euler_rate_map(x))),
                    ([3, 4, 5], [_PHI, _THETA], "value", s.tilt_tau_s, self._tilt_jac(x))]
        if typ == "dvl":
            return [([0, 1, 2], [1, 3, 5], "rate", s.velocity_tau_s,
                     d.jacobian(x, self._u)[:, [1, 3, 5]])]
        if typ == "usbl":
            return [([0, 1], [_X, _Y], "value", s.position_tau_s, _EYE3[:2, :2])]
        return []

    def _tilt_jac(self, x) -> np.ndarray:
        """d f_g / d(phi, theta) of the gravity part f_g = g (sin th, -sin ph cos th,
        -cos ph cos th) of the specific force in body axes."""
        g, sp, cp = self._g, math.sin(x[_PHI]), math.cos(x[_PHI])
        st, ct = math.sin(x[_THETA]), math.cos(x[_THETA])
        return g * np.array([[0.0, ct], [-cp * ct, sp * st], [sp * ct, cp * st]])

    def _steady_gains(self, sensors) -> dict:
        """``{(sensor, column): (alpha, beta)}`` (a rate correction's gain as beta) of
        ``gains: steady_state``: each correction's steady-state Kalman gains
        (:mod:`kambara_env.fusion.steady_gains`) at the level vehicle at rest, its
        channel's r the diagonal of M R M' (M of :meth:`_gain`), its process noise
        ``q_linear`` / ``q_angular`` + ``design_q`` of the degree of freedom (for a rate
        corrected alone, the DVL's, that density is the rate's random walk); with a gyro
        an angle is a random walk of the gyro's rate noise integrated, sigma^2 / f_gyro
        [rad^2 / s] per axis."""
        s, x0, out = self.settings, np.zeros(N_STATE), {}
        dq = s.design_q if isinstance(s.design_q, tuple) else (s.design_q,) * 6
        gyro = [d for d in sensors if d.type == "motionpak"]
        for d in sensors:
            period = 1.0 / d.rate_hz
            for rows, cols, kind, _tau, Jb in self._corrections(d, x0):
                M = _least_squares_map(Jb)
                r = np.diag(M @ d.R[np.ix_(rows, rows)] @ M.T)
                for k, col in enumerate(cols):
                    dof = col // 2
                    q = (s.q_linear if dof < 3 else s.q_angular) + dq[dof]
                    if kind == "rate":
                        out[d.name, col] = (0.0, steady_alpha(period, r[k], q))
                    elif kind == "value" and gyro and col in _ANGULAR:
                        g = gyro[0]
                        arw = float(g.R[_ANGULAR.index(col), _ANGULAR.index(col)]) / g.rate_hz
                        out[d.name, col] = (steady_alpha(period, r[k], arw), 0.0)
                    elif kind == "value":
                        out[d.name, col] = steady_alpha_beta(period, r[k], q)
        return out

    def _gain(self, d, x, count: int) -> np.ndarray:
        """The gain K (n, dim) of the ``count``-th accepted sample of ``d``: each correction
        maps its innovation rows into its channels by least squares (M = (J'J)^-1 J'),
        then each channel takes alpha (value) and beta / T (rate) of the mapped
        innovation; a rate correction takes ``1 - exp(-T / tau)`` of it, a gyro ('set')
        all of it; each no less than the expanding-memory gain of :func:`startup_gains`."""
        K = np.zeros((self.n, d.dim))
        period = 1.0 / d.rate_hz
        for rows, cols, kind, tau, Jb in self._corrections(d, x):
            M = _least_squares_map(Jb)
            for k, col in enumerate(cols):
                c = col // 2
                steady = self._steady.get((d.name, col))
                if kind == "value":
                    alpha, beta = alpha_beta(period, tau) if steady is None else steady
                    second = not (self._gyro and col in _ANGULAR)  # with a rate to fit
                    a_k, b_k = startup_gains(count, second)
                    k0, k1 = max(alpha, a_k), (max(beta, b_k) if second else 0.0) / period
                else:
                    k0 = 0.0
                    k1 = 1.0 if kind == "set" else max(
                        (1.0 - math.exp(-period / tau)) if steady is None else steady[1],
                        startup_gains(count, False)[0])
                K[2 * c, rows] += k0 * M[k]
                K[2 * c + 1, rows] += k1 * M[k]
        return K


_EYE3 = np.eye(3)


def _least_squares_map(Jb: np.ndarray) -> np.ndarray:
    """M = (J'J)^-1 J' (k, m) of a correction's Jacobian block J (m, k): the channels'
    least-squares reading of an innovation; J^-1 when square, I for the identity block."""
    if Jb is _EYE3:
        return _EYE3
    if Jb.shape[0] == Jb.shape[1]:
        return np.linalg.inv(Jb)
    return np.linalg.solve(Jb.T @ Jb, Jb.T)


def _euler_rate_map(x) -> np.ndarray:
    """E with (dphi, dtheta, dpsi) = E (p, q, r) (body rates to Euler rates, ZYX)."""
    sp, cp = math.sin(x[_PHI]), math.cos(x[_PHI])
    ct, tt = math.cos(x[_THETA]), math.tan(x[_THETA])
    return np.array([[1.0, sp * tt, cp * tt], [0.0, cp, -sp], [0.0, sp / ct, cp / ct]])
