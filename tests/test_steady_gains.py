"""The ``complementary``'s steady-state gains (``gains: steady_state``,
:mod:`kambara_env.fusion.steady_gains`) against independent computations: Kalata's closed
form against the discrete algebraic Riccati equation (scipy) and the first-order gain
against the scalar Riccati iterated; the limits q -> 0 and lambda -> infinity; a
fixed-gain channel with those gains reaching the Kalman filter's steady variance
(Monte Carlo); the filter's gain table against the closed form for the thesis suite;
clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from kambara_env.fusion.complementary import ComplementaryFilter, alpha_beta
from kambara_env.fusion.steady_gains import steady_alpha, steady_alpha_beta, tracking_index
from kambara_env.vehicle.params import VehicleParams


def _dare_gain(T: float, r: float, q: float) -> np.ndarray:
    """The steady-state Kalman gain (2,) of the constant-velocity channel with the held
    white acceleration sigma_w^2 = q / T (Q = sigma_w^2 G G', G = (T^2/2, T))."""
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[T * T / 2.0], [T]])
    H = np.array([[1.0, 0.0]])
    P = solve_discrete_are(F.T, H.T, (q / T) * G @ G.T, np.array([[r]]))  # the prior
    return (P @ H.T / (H @ P @ H.T + r)).ravel()


@pytest.mark.parametrize("lam", [1e-4, 1e-2, 0.3, 1.0, 5.0, 100.0])
def test_kalata_closed_form_is_the_riccati_gain(lam):
    T, r = 0.05, 7.6e-7
    q = (lam * math.sqrt(r) / T**2) ** 2 * T  # sigma_w T^2 / sigma_v = lam
    assert tracking_index(T, r, q) == pytest.approx(lam, rel=1e-12)
    K = _dare_gain(T, r, q)
    alpha, beta = steady_alpha_beta(T, r, q)
    assert alpha == pytest.approx(K[0], rel=1e-7)
    assert beta == pytest.approx(K[1] * T, rel=1e-7)
    assert lam**2 == pytest.approx(beta**2 / (1 - alpha), rel=1e-9)  # Kalata's relation


@pytest.mark.parametrize("q", [1e-11, 1e-9, 1e-4, 1.0, 1e4])
def test_first_order_gain_is_the_iterated_scalar_riccati(q):
    T, r = 0.2, 2.5e-5
    p = r  # the prior variance, iterated to its fixed point
    for _ in range(1000000):
        k = p / (p + r)
        p_new = (1 - k) * p + q * T
        if abs(p_new - p) <= 1e-15 * p:
            break
        p = p_new
    assert steady_alpha(T, r, q) == pytest.approx(p / (p + r), rel=1e-6)


def test_limits():
    T, r = 0.05, 1e-6
    assert steady_alpha_beta(T, r, 0.0) == (0.0, 0.0) and steady_alpha(T, r, 0.0) == 0.0
    # q -> 0: alpha ~ sqrt(2 lambda), beta ~ lambda, full precision where the closed
    # form's differences would cancel (lambda 1e-20)
    q = 1e-50
    lam = tracking_index(T, r, q)
    alpha, beta = steady_alpha_beta(T, r, q)
    assert alpha == pytest.approx(math.sqrt(2 * lam), rel=1e-9) and alpha > 0
    assert beta == pytest.approx(lam, rel=1e-9)
    assert steady_alpha(T, r, q) == pytest.approx(math.sqrt(q * T / r), rel=1e-9)
    # lambda -> infinity: the measurement as it is
    alpha, beta = steady_alpha_beta(T, r, 1e30)
    assert alpha == pytest.approx(1.0, abs=1e-6) and beta == pytest.approx(2.0, abs=1e-5)
    assert steady_alpha(T, r, 1e30) == pytest.approx(1.0, abs=1e-9)
    # monotone in q
    gains = [steady_alpha_beta(T, r, q)[0] for q in np.logspace(-20, 5, 30)]
    assert np.all(np.diff(gains) > 0)


def test_fixed_gain_channel_reaches_the_kalman_variance():
    """A simulated DWNA channel corrected with Kalata's fixed gains: the empirical
    variance of the posterior value error equals the Riccati posterior (5 %)."""
    T, r, lam = 0.1, 1e-2, 0.5
    q = (lam * math.sqrt(r) / T**2) ** 2 * T
    alpha, beta = steady_alpha_beta(T, r, q)
    rng = np.random.default_rng(1)
    n = 200000
    acc = math.sqrt(q / T) * rng.standard_normal(n)
    noise = math.sqrt(r) * rng.standard_normal(n)
    x, v, xh, vh, err = 0.0, 0.0, 0.0, 0.0, np.empty(n)
    for k in range(n):
        x, v = x + v * T + acc[k] * T * T / 2, v + acc[k] * T
        xh, vh = xh + vh * T, vh
        y = x + noise[k] - xh
        xh, vh = xh + alpha * y, vh + beta / T * y
        err[k] = xh - x
    K = _dare_gain(T, r, q)
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[T * T / 2.0], [T]])
    P = solve_discrete_are(F.T, np.array([[1.0], [0.0]]), (q / T) * G @ G.T, np.array([[r]]))
    posterior = (1 - K[0]) * P[0, 0]
    assert np.var(err[1000:]) == pytest.approx(posterior, rel=0.05)


def _filter(config, suite_name="thesis"):
    from kambara_env.fusion.protocol import describe_sensors
    from kambara_env.sensors import SensorSuite

    suite = SensorSuite(suite_name, params=VehicleParams.thesis())
    return ComplementaryFilter(describe_sensors(suite), VehicleParams.thesis(), config)


def test_gain_table_of_the_thesis_suite():
    """gains: steady_state: the compass's roll channel, the accelerometer's tilt and bias
    and the depth channel get the closed-form gains of their R, period and q; design_q
    enters per degree of freedom; far past the start the filter's gain is that one."""
    dq = (1e-9, 2e-9, 3e-9, 4e-9, 5e-9, 6e-9)
    f = _filter({"gains": "steady_state", "design_q": dq, "q_linear": 1e-50,
                 "q_angular": 1e-50, "gate_probability": None})
    d = f.sensors["compass"]
    assert f._steady["compass", 6] == pytest.approx(
        steady_alpha_beta(0.05, d.R[0, 0], 1e-50 + 4e-9), rel=1e-12)
    assert f._steady["compass", 10] == pytest.approx(
        steady_alpha_beta(0.05, d.R[2, 2], 1e-50 + 6e-9), rel=1e-12)
    a = f.sensors["accelerometer"]
    g = float(VehicleParams.thesis().g)
    assert f._steady["accelerometer", 8] == pytest.approx(  # pitch from the x axis: R / g^2
        steady_alpha_beta(0.01, a.R[0, 0] / g**2, 1e-50 + 5e-9), rel=1e-9)
    dep = f.sensors["depth"]
    jz = dep.jacobian(np.zeros(12), np.zeros(5))[0, 4]
    assert f._steady["depth", 4] == pytest.approx(
        steady_alpha_beta(0.005, dep.R[0, 0] / jz**2, 1e-50 + 3e-9), rel=1e-9)
    ch, _, bias_gain = f._bias["accelerometer"]
    walk = np.asarray(a.bias_walk)[ch]
    assert bias_gain == pytest.approx([steady_alpha(0.01, a.R[c, c], w**2)
                                       for c, w in zip(ch, walk)], rel=1e-12)
    K = f._gain(d, np.zeros(12), 10**9)  # the start-up gain 4/k far below
    assert K[6, 0] == pytest.approx(f._steady["compass", 6][0], rel=1e-12)
    assert K[7, 0] == pytest.approx(f._steady["compass", 6][1] / 0.05, rel=1e-12)


def test_with_a_gyro_the_angles_are_random_walks_of_its_noise():
    """With the MotionPak the compass corrects the angles first order (no rate): its gain
    is the random walk's, density the gyro's rate variance over its rate (sigma^2 / f)."""
    f = _filter({"gains": "steady_state", "gate_probability": None}, "motionpak")
    g, c = f.sensors["motionpak"], f.sensors["compass"]
    for k, col in enumerate((6, 8, 10)):
        arw = g.R[k, k] / g.rate_hz
        assert f._steady["compass", col] == pytest.approx(
            (steady_alpha(0.05, c.R[k, k], arw), 0.0), rel=1e-12)
    K = f._gain(c, np.zeros(12), 10**9)
    assert K[6, 0] == pytest.approx(f._steady["compass", 6][0]) and K[7, 0] == 0.0


def test_fixed_gains_are_the_default():
    f, g = _filter({}), _filter({"gains": "fixed", "design_q": 1.0})
    assert f._steady == {} and g._steady == {}
    d = f.sensors["compass"]
    K = f._gain(d, np.zeros(12), 10**9)
    assert K[6, 0] == alpha_beta(0.05, 0.5)[0]
    assert np.array_equal(K, g._gain(d, np.zeros(12), 10**9))


@pytest.mark.parametrize("config, match", [
    ({"gains": "kalman"}, r"'gains' = 'kalman'; expected one of \['fixed', 'steady_state'\]"),
    ({"design_q": (1.0, 2.0)}, r"'design_q' = \(1.0, 2.0\); expected a number >= 0"),
    ({"design_q": -1.0}, r"'design_q' = -1.0; expected a number >= 0"),
])
def test_bad_settings_name_the_field(config, match):
    with pytest.raises(ValueError, match=match):
        _filter(config)


@pytest.mark.parametrize("args, match", [
    ((0.0, 1.0, 1.0), r"period = 0.0; expected a finite number > 0"),
    ((0.1, -1.0, 1.0), r"r = -1.0; expected a finite number > 0"),
    ((0.1, 1.0, math.nan), r"q = nan; expected a finite number >= 0"),
])
def test_bad_channel_names_the_argument(args, match):
    with pytest.raises(ValueError, match=match):
        steady_alpha_beta(*args)
