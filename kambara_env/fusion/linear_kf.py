"""The pieces of the linear ``kf`` kind: the thesis' linear model per interval, thrust
along the estimated body axes, process noise, and each sensor type's constant H.

See :mod:`kambara_env.fusion.estimation` for how they are used.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.linalg

from kambara_env.vehicle.dynamics import ANGLES, DDX_ROWS, N_STATE, POSITION, RATES
from kambara_env.vehicle.linear import linear_model
from kambara_env.vehicle.params import VehicleParams


def process_noise(h: float, q_linear: float, q_angular: float) -> np.ndarray:
    """Discrete process noise of white acceleration on the six (position, rate) pairs."""
    q = np.zeros((N_STATE, N_STATE))
    block = np.array([[h**3 / 3.0, h**2 / 2.0], [h**2 / 2.0, h]])
    for pair in range(6):
        i = 2 * pair
        q[i:i + 2, i:i + 2] = block * (q_linear if pair < 3 else q_angular)
    return q


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class LinearKFModel:
    """The linear model pieces the ``kf`` kind needs; per-interval matrices are cached
    (the sensor clock is periodic, so only a handful of distinct intervals occur)."""

    def __init__(self, params: VehicleParams, q_linear: float, q_angular: float):
        a, b, _, _ = linear_model(params)
        self.a, self.b = a, b
        self.q_linear, self.q_angular = q_linear, q_angular
        self.inv_mass = 1.0 / params.mass
        self.gravity = np.array([0.0, 0.0, params.g])
        self.b_c = b.copy()
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def interval(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F = e^{A h}, Gamma = int_0^h e^{A s} ds, Q(h)) for an interval h [s]."""
        key = round(h, 12)
        hit = self._cache.get(key)
        if hit is None:
            aug = np.zeros((2 * N_STATE, 2 * N_STATE))
            aug[:N_STATE, :N_STATE] = self.a
            aug[:N_STATE, N_STATE:] = np.eye(N_STATE)
            e = scipy.linalg.expm(aug * key)
            q = process_noise(key, self.q_linear, self.q_angular)
            hit = (np.ascontiguousarray(e[:N_STATE, :N_STATE]),
                   np.ascontiguousarray(e[:N_STATE, N_STATE:]), q)
            if len(self._cache) < 4096:
                self._cache[key] = hit
        return hit

    def backward(self, latency: float) -> np.ndarray | None:
        """e^{-A L}: the state L seconds before, x(t - L) = e^{-A L} x(t) + O(L^2 B u)
        (None for L = 0). A sample delivered ``latency_s`` after it was measured reads
        h(x(t - L)); the filters fuse it at delivery as h(e^{-A L} x), which for a
        position fix is p - L v (plus friction terms of order L^2 mu / M). The
        thrust's share, -e^{-A L} Gamma(L) B u, about L^2 / 2 times the thrust's
        acceleration (22 mm for the USBL's 0.5 s at full surge, against its 0.1 m
        noise), is left out."""
        if latency == 0.0:
            return None
        return scipy.linalg.expm(-self.a * latency)

    def angular_acceleration(self, x: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """(phi'', theta'', psi'') of the linear model at the estimate."""
        rows = [r + 1 for r in (6, 8, 10)]
        return self.a[rows] @ x + self.b[rows] @ thrust

    def rotate_input(self, rot: np.ndarray) -> np.ndarray:
        """B(x_hat) (continuous): thrust along the estimated body axes."""
        for q, row in enumerate(DDX_ROWS):
            for j in range(self.b_c.shape[1]):
                self.b_c[row, j] = body_thrust_gain(rot[q, 0], rot[q, 2], j, self.inv_mass)
        return self.b_c


@numba.njit(cache=True)
def body_thrust_gain(r_q0, r_q2, j, inv_mass):
    """Ground-frame acceleration along axis q per newton of thruster ``j``: T1, T2 push
    along body x (``r_q0`` = R[q, 0]), T3..T5 along body -z (``r_q2`` = R[q, 2])."""
    return r_q0 * inv_mass if j < 2 else -r_q2 * inv_mass


@numba.njit(cache=True)
def add_lever_arm(rot, a_rot, r, x, H, z, row):
    """Model the accelerometer's lever-arm terms in the compensated update, in place.

    An accelerometer at the body point r reads (thesis section 2.2.4)
    f = R^T (a - g) + alpha x r + w x (w x r), w = (phi', theta', psi'), alpha = A_rot x + B_rot u
    the angular accelerations of the linear model (``a_rot`` = the 3 x 12 rows of A). The
    compensation subtracts both terms at the estimate x_hat and turns the result with
    R_hat, so the sample still depends on the true state through them; to first order
    R_hat (alpha(x) x r + c(w) - alpha(x_hat) x r - c(w_hat)) = L (x - x_hat), with

        L = R_hat ( -[r]x A_rot  +  dc/dw on the rate columns ),
        dc/dw = (w . r) I + w r^T - 2 r w^T      (c(w) = w (w . r) - r |w|^2),

    so H[row:row + 3, :12] += L and z[row:row + 3] += L x_hat (the innovation at
    x = x_hat is unchanged; only what it is attributed to). At the thesis mount
    (0.2, 0, -0.1) m, at rest, the restoring moment's alpha adds about 16 % to the
    roll/pitch columns. ``rot`` is R_hat (3 x 3), ``x`` the estimate (>= 12 entries).
    """
    w0, w1, w2 = x[7], x[9], x[11]
    r0, r1, r2 = r[0], r[1], r[2]
    wr = w0 * r0 + w1 * r1 + w2 * r2
    for j in range(a_rot.shape[1]):
        # body column: alpha_j x r
        b0 = a_rot[1, j] * r2 - a_rot[2, j] * r1
        b1 = a_rot[2, j] * r0 - a_rot[0, j] * r2
        b2 = a_rot[0, j] * r1 - a_rot[1, j] * r0
        if j == 7 or j == 9 or j == 11:  # d c / d w_q, q = (j - 7) / 2
            q = (j - 7) // 2
            wq, rq = x[j], r[q]
            b0 += w0 * rq - 2.0 * r0 * wq
            b1 += w1 * rq - 2.0 * r1 * wq
            b2 += w2 * rq - 2.0 * r2 * wq
            if q == 0:
                b0 += wr
            elif q == 1:
                b1 += wr
            else:
                b2 += wr
        for p in range(3):
            lp = rot[p, 0] * b0 + rot[p, 1] * b1 + rot[p, 2] * b2
            H[row + p, j] += lp
            z[row + p] += lp * x[j]


def measurement_matrix(a: np.ndarray, typ: str, dim: int) -> np.ndarray:
    """The constant H of a sensor type in the linear model's frame (rows of A for the
    accelerations, unit rows for measured states)."""
    rows = {
        "depth": [("state", 4)],
        "tcm2": [("state", i) for i in ANGLES],
        "dgs3": [("state", i) for i in ANGLES],
        "accelerometer": [("accel", i) for i in DDX_ROWS],
        "motionpak": [("state", i) for i in RATES] + [("accel", i) for i in DDX_ROWS],
        "dvl": [("state", i) for i in DDX_ROWS],
        "usbl": [("state", i) for i in POSITION],
    }[typ]
    H = np.zeros((dim, N_STATE))
    for r, (what, idx) in enumerate(rows):
        if what == "state":
            H[r, idx] = 1.0
        else:
            H[r] = a[idx]
    return H
