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

Covariance (the stated approximation that makes NEES meaningful): every channel carries
the exact 2x2 covariance of its own linear fixed-gain error recursion, channels
uncorrelated. Predict: P <- F P F' + q [[h^3/3, h^2/2], [h^2/2, h]] with F = [[1, h],
[0, 1]] (white acceleration noise ``q_linear`` / ``q_angular``);
a gyro channel's rate error is the gyro's noise. Update with gain K and measurement row
H of the channel: P <- (I - K H) P (I - K H)' + K r K' (Joseph form, exact for any K),
with r the sample's noise mapped into the channel (from the sensor's R). With constant
samples and q = 0 this converges to the alpha-beta filter's steady-state error variance,
``r (2 alpha^2 + 2 beta - 3 alpha beta) / (alpha (4 - 2 alpha - beta))`` (Kalata 1984),
and for beta = 0 to ``r alpha / (2 - alpha)``. Not modelled: the model's error while
manoeuvring beyond q, the coupling of the channels (a tilt error leaks into the
accelerometer's specific force), drift of the sensor biases.

Gating: a sample whose NIS (y' S^-1 y, S = J P J' + R with the Jacobian of the
correction) passes the chi-square ``gate_probability`` quantile is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.fusion.protocol import UpdateResult
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, rk4_kernel

_PAIRS = ((0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11))
_X, _Y, _Z, _PHI, _THETA, _PSI = 0, 2, 4, 6, 8, 10
_ANGULAR = (_PHI, _THETA, _PSI)


@dataclass(frozen=True)
class ComplementarySettings:
    """Time constants [s] and process noise; every field can be set in
    ``estimator_config`` (``initial_std`` is the env's and is accepted and ignored)."""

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
    gate_probability: float | None = 0.9999

    @classmethod
    def from_config(cls, config: dict) -> ComplementarySettings:
        names = {f.name for f in fields(cls)}
        cfg = {k: v for k, v in config.items() if k != "initial_std"}
        bad = sorted(set(cfg) - names)
        if bad:
            raise ValueError(f"estimator 'complementary': estimator_config key(s) {bad} "
                             f"unknown; valid: {sorted(names)} (and initial_std)")
        out = cls(**cfg)
        for f in fields(cls):
            v = getattr(out, f.name)
            if f.name == "gate_probability":
                ok = v is None or (isinstance(v, float) and 0.0 < v < 1.0)
                expected = "a probability in (0, 1) or null"
            else:
                ok = isinstance(v, (int, float)) and math.isfinite(v) and v > 0
                expected = "a positive number"
            if not ok:
                raise ValueError(f"estimator 'complementary': estimator_config '{f.name}' = "
                                 f"{v!r}; expected {expected}")
        return out


def alpha_beta(period: float, tau: float) -> tuple[float, float]:
    """(alpha, beta) of a correction every ``period`` s with time constant ``tau``."""
    a = 1.0 - math.exp(-period / tau)
    return a, a * a / (2.0 - a)


def alpha_beta_variance(alpha: float, beta: float, r: float) -> tuple[float, float]:
    """Steady-state (value, rate*T) error variances of the alpha-beta filter on white
    measurement noise of variance ``r`` (no process noise; Kalata 1984). The rate's
    variance in (unit/s)^2 is the second entry over T^2."""
    d = alpha * (4.0 - 2.0 * alpha - beta)
    return (r * (2 * alpha**2 + 2 * beta - 3 * alpha * beta) / d, r * 2 * beta**2 / d)


class ComplementaryFilter:
    """The estimator of the module docstring; ``ComplementaryFilter(sensors, params,
    config)`` as the protocol constructs it."""

    def __init__(self, sensors, params, config: dict):
        self.settings = s = ComplementarySettings.from_config(dict(config))
        self.sensors = {d.name: d for d in sensors}
        self._c = params.kernel_constants()
        self._g = float(params.g)
        self._work = np.empty((5, N_STATE))
        self._u = np.zeros(N_THRUST)
        self._gyro = any(d.type == "motionpak" for d in sensors)
        self._q = np.array([s.q_linear] * 3 + [s.q_angular] * 3)
        self._chi2 = {}
        if s.gate_probability is not None:
            from scipy.stats import chi2

            self._chi2 = {m: float(chi2.ppf(s.gate_probability, m)) for m in range(1, 7)}
        self.x = np.zeros(N_STATE)
        self.C = np.tile(np.eye(2), (6, 1, 1))
        """The channels' 2x2 covariances (value, rate), in :data:`_PAIRS` order."""
        self._gyro_rates = None

    @property
    def P(self) -> np.ndarray:
        """The 12x12 covariance: the channel blocks on the diagonal, zero elsewhere."""
        P = np.zeros((N_STATE, N_STATE))
        for c in range(6):
            P[2 * c:2 * c + 2, 2 * c:2 * c + 2] = self.C[c]
        return P

    # ---- protocol ------------------------------------------------------------------
    def reset(self, x0, P0) -> None:
        self.x = np.array(x0, dtype=np.float64)[:N_STATE].copy()
        P0 = np.asarray(P0, dtype=np.float64)
        self.C = np.stack([P0[2 * c:2 * c + 2, 2 * c:2 * c + 2] for c in range(6)])
        self._gyro_rates = None

    def predict(self, thrust, dt: float) -> None:
        self._u = np.asarray(thrust, dtype=np.float64)
        if dt <= 0.0:
            return
        x = self.x
        if self._gyro_rates is not None:
            angles_before = x[6:12:2].copy()
        rk4_kernel(x, self._u, self._c, dt, self._work)
        if self._gyro_rates is not None:
            x[7:12:2] = self._gyro_rates
            x[6:12:2] = angles_before + self._gyro_rates * dt
        x[_PSI] = wrap_angle(x[_PSI])
        C = self.C
        q = self._q
        # F C F' + q Qb with F = [[1, dt], [0, 1]], elementwise
        c00, c01, c11 = C[:, 0, 0], C[:, 0, 1], C[:, 1, 1]
        n00 = c00 + 2 * dt * c01 + dt * dt * c11 + q * dt**3 / 3.0
        n01 = c01 + dt * c11 + q * dt**2 / 2.0
        n11 = c11 + q * dt
        C[:, 0, 0], C[:, 0, 1], C[:, 1, 0], C[:, 1, 1] = n00, n01, n01, n11

    def update(self, sensor: str, z, t: float) -> UpdateResult:
        d = self.sensors[sensor]
        x = self.x
        y = np.asarray(z, dtype=np.float64) - d.h(x, self._u)
        for j in d.angle_components:
            y[j] = wrap_angle(y[j])
        corrections = self._corrections(d, x)
        S = d.R.copy()
        for rows, cols, _kind, _, Jb in corrections:
            # J P J' of the correction's block: P is diagonal over these columns' channels
            var = np.array([self.C[col // 2, col % 2, col % 2] for col in cols])
            S[np.ix_(rows, rows)] += (Jb * var) @ Jb.T
        nis = float(y @ np.linalg.solve(S, y))
        if d.type == "motionpak":
            lo, hi = d.output_range[:3, 0], d.output_range[:3, 1]
            if np.any(np.asarray(z[:3]) <= lo) or np.any(np.asarray(z[:3]) >= hi):
                self._gyro_rates = None  # saturated: the model's rates until it recovers
                return UpdateResult(False, y, S, nis)
        elif nis > self._chi2.get(d.dim, math.inf):
            return UpdateResult(False, y, S, nis)
        for rows, cols, kind, tau, Jb in corrections:
            self._correct(d, y[rows], d.R[np.ix_(rows, rows)], cols, kind, tau, Jb)
        x[_PSI] = wrap_angle(x[_PSI])
        return UpdateResult(True, y, S, nis)

    # ---- corrections ---------------------------------------------------------------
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

    def _correct(self, d, y, R, cols, kind, tau, Jb) -> None:
        """Least-squares map of the innovation into the channels, then each channel's
        fixed-gain scalar update (mean and Joseph-form covariance)."""
        if Jb.shape[0] == Jb.shape[1]:
            delta = np.linalg.solve(Jb, y) if Jb is not _EYE3 else y
            M = np.linalg.inv(Jb)
        else:
            M = np.linalg.solve(Jb.T @ Jb, Jb.T)  # (J'J)^-1 J'
            delta = M @ y
        Rm = M @ R @ M.T
        period = 1.0 / d.rate_hz
        x, C = self.x, self.C
        for k, col in enumerate(cols):
            c = col // 2
            if kind == "value":
                alpha, beta = alpha_beta(period, tau)
                if self._gyro and col in _ANGULAR:
                    beta = 0.0
                k0, k1, h0 = alpha, beta / period, 1.0
            else:  # a rate: 'set' takes the sample (gain 1), 'rate' blends it
                k0, k1, h0 = 0.0, 1.0 if kind == "set" else 1.0 - math.exp(-period / tau), 0.0
            x[2 * c] += k0 * delta[k]
            x[2 * c + 1] += k1 * delta[k]
            # A = I - K H with H = [h0, 1 - h0]; C <- A C A' + K r K'
            A = np.array([[1.0 - k0 * h0, -k0 * (1.0 - h0)],
                          [-k1 * h0, 1.0 - k1 * (1.0 - h0)]])
            K = np.array([k0, k1])
            C[c] = A @ C[c] @ A.T + np.outer(K, K) * Rm[k, k]
        if kind == "set":
            self._gyro_rates = x[7:12:2].copy()


_EYE3 = np.eye(3)


def _euler_rate_map(x) -> np.ndarray:
    """E with (dphi, dtheta, dpsi) = E (p, q, r) (body rates to Euler rates, ZYX)."""
    sp, cp = math.sin(x[_PHI]), math.cos(x[_PHI])
    ct, tt = math.cos(x[_THETA]), math.tan(x[_THETA])
    return np.array([[1.0, sp * tt, cp * tt], [0.0, cp, -sp], [0.0, sp / ct, cp / ct]])
