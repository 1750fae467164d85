"""The filter inside the env against independent computations: its attitude-compensated
H against finite differences of each sensor's own ``h``, the growth of the unobservable
x, y sigma, the initial estimate as a draw from P0 (chi-square bounds worked out by
hand), and the randomisation of the plant against closed forms of its motion."""

import math

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.tasks import wrap_angle
from kambara_env.fusion.estimation import StateEstimator
from kambara_env.sensors._kernels import P_R
from kambara_env.vehicle.params import VehicleParams
from tests._hand import rotation_partials

P = VehicleParams.thesis()
ANGLE_COLS = [6, 8, 10]
TILTED = np.array([0.3, 0.2, -0.1, -0.1, 1.5, 0.05, 0.35, 0.1, -0.25, -0.05, 2.0, 0.15])

# Every vector sensor with a lever arm the KF compensates exactly (depth port, USBL
# transponder); the accelerometer, MotionPak and DVL at the centre (see the lever-arm
# tests below for the accelerometer off the centre); the USBL without its latency (see
# the latency test below).
COMPENSATED_SUITE = {"sensors": {
    "depth": {"type": "depth", "position_m": [0.1, 0.05, 0.2]},
    "accelerometer": {"type": "accelerometer", "position_m": [0.0, 0.0, 0.0]},
    "compass": {"type": "tcm2"},
    "motionpak": {"type": "motionpak"},
    "dvl": {"type": "dvl"},
    "usbl": {"type": "usbl", "position_m": [0.3, -0.1, 0.2], "latency_s": 0.0},
}}


class _Innovation:
    """The KF's innovation for a sample of sensor ``index`` taken at the true state ``s``,
    with the estimate held at ``x_hat``: nu(s) = z' - H' x_hat - D u, where (z', H', D)
    are what the estimator hands its Kalman filter (the sample brought into the model's
    frame with the estimated attitude). The filter itself is not updated."""

    def __init__(self, env: KambaraEnv, x_hat: np.ndarray):
        self.est = env.estimator
        self.est.reset(x_hat, np.eye(12))
        self.x_full = self.est.filter.x.copy()       # with the (zero) bias states
        self.sensors = env.suite.sensors
        self._seen = {}

        def capture(z, u, H=None, R=None, D=None, quantum=None):
            self._seen.update(z=np.array(z, float), H=np.array(H), D=D)
            return True

        self.est.filter.update = capture

    def __call__(self, index: int, s: np.ndarray, thrust: np.ndarray):
        """(nu, H' over the 12 vehicle states) for a sample of the true state ``s``."""
        self.est.update(index, self.sensors[index].h(s, thrust), thrust)
        seen = self._seen
        nu = seen["z"] - seen["H"] @ self.x_full
        if seen["D"] is not None:
            nu = nu - seen["D"] @ thrust
        return nu, seen["H"][:, :12]

    def fd_jacobian(self, index, s, thrust, eps=1e-6):
        cols = []
        for k in range(12):
            d = np.zeros(12)
            d[k] = eps
            cols.append((self(index, s + d, thrust)[0] - self(index, s - d, thrust)[0])
                        / (2 * eps))
        return np.stack(cols, axis=1)


def _compensated_env(estimator_config=None):
    env = KambaraEnv(task="DepthHeading", sensors=COMPENSATED_SUITE,
                     estimator_config=estimator_config)
    env.reset(seed=0)
    return env


def test_kf_attitude_compensated_H_equals_finite_differences_of_h_at_a_tilt():
    # What the KF assumes is nu = H' (x - x_hat) + noise. At a tilt of 20 deg roll,
    # -14 deg pitch and heading 115 deg, with velocity and rates, and zero thrust, the
    # innovation of a noise-free sample of the truth must change with the truth exactly
    # as H' says (central differences of the sensors' own h, the data's definition),
    # and be zero when the truth is the estimate.
    env = _compensated_env()
    nu_of = _Innovation(env, TILTED)
    thrust = np.zeros(5)
    for i, sensor in enumerate(env.suite.sensors):
        nu0, H = nu_of(i, TILTED, thrust)
        J = nu_of.fd_jacobian(i, TILTED, thrust)
        np.testing.assert_allclose(nu0, 0.0, atol=1e-9, err_msg=sensor.TYPE)
        np.testing.assert_allclose(J, H, atol=2e-6, err_msg=sensor.TYPE)
    # the compensation is what puts the attitude into H: the accelerometer's rows read
    # gravity's direction (entries of order g), where the rows of A have zeros
    i = [s.TYPE for s in env.suite.sensors].index("accelerometer")
    _, H = nu_of(i, TILTED, thrust)
    assert np.abs(H[:, ANGLE_COLS]).max() > 0.5 * P.g


@pytest.mark.parametrize("coupling", ["model", "measured"])
def test_kf_accelerometer_H_with_thrust_equals_finite_differences_of_h(coupling):
    # With thrust, the KF's A is the level-hover A: it does not know that the thrust
    # turns with the body. The specific force of a body-fixed thrust does not depend on
    # the attitude, so with the coupling taken at the measured f (``measured``, the
    # filter before issue 11 section 3) the truth differs from H' in the angle columns
    # by exactly dR/d(angle) [T1 + T2, 0, -(T3 + T4 + T5)] / M (the four entries in which
    # `linearize` differs from the linear model), and nowhere else; at the model's
    # specific force without the thrust's share (``model``, the default) not at all.
    env = _compensated_env({"accel_coupling": coupling})
    nu_of = _Innovation(env, TILTED)
    thrust = np.array([10.0, 6.0, 8.0, 8.0, -5.0])
    i = [s.TYPE for s in env.suite.sensors].index("accelerometer")
    J = nu_of.fd_jacobian(i, TILTED, thrust)
    _, H = nu_of(i, TILTED, thrust)
    phi, theta, psi = TILTED[ANGLE_COLS]
    body_force = np.array([16.0, 0.0, -11.0]) / P.mass
    expected = np.zeros((3, 12))
    if coupling == "measured":
        for col, dR in zip(ANGLE_COLS, rotation_partials(phi, theta, psi), strict=True):
            expected[:, col] = dR @ body_force
    np.testing.assert_allclose(J - H, expected, atol=2e-6)


def test_kf_accelerometer_H_includes_the_lever_arm_at_the_thesis_mount():
    env = KambaraEnv(task="DepthHeading", sensors="thesis")
    env.reset(seed=0)
    level = np.zeros(12)
    level[4] = 1.5
    nu_of = _Innovation(env, level)
    i = [s.TYPE for s in env.suite.sensors].index("accelerometer")
    _, H = nu_of(i, level, np.zeros(5))
    np.testing.assert_allclose(nu_of.fd_jacobian(i, level, np.zeros(5)), H, atol=1e-3)


def test_kf_accelerometer_H_has_the_lever_arm_terms_while_turning():
    # At the thesis mount, turning at TILTED's rates (0.1, -0.05, 0.15 rad/s) with a
    # small tilt (1 deg roll, 0.7 deg pitch, where the restoring moment is linear to
    # 1e-4), both lever-arm terms change the sample with the truth: alpha x r through
    # A's angular rows and w x (w x r) through the rates (|dc/dw| ~ |w| |r| = 0.03 m/s^2
    # per rad/s, 30 times the tolerance). H' must follow the sensor's own h, and the
    # innovation of a noise-free sample of the estimate itself is zero.
    turning = TILTED.copy()
    turning[[6, 8]] = [0.0175, 0.0125]
    env = KambaraEnv(task="DepthHeading", sensors="thesis")
    env.reset(seed=0)
    nu_of = _Innovation(env, turning)
    i = [s.TYPE for s in env.suite.sensors].index("accelerometer")
    nu0, H = nu_of(i, turning, np.zeros(5))
    np.testing.assert_allclose(nu0, 0.0, atol=1e-5)
    np.testing.assert_allclose(nu_of.fd_jacobian(i, turning, np.zeros(5)), H, atol=1e-3)


def test_a_delayed_fix_reads_the_state_latency_seconds_earlier_in_every_filter():
    # Level, coasting in surge and heave against linear friction (no thrust, no
    # rotation), v(s) = v(t) e^{k (t - s)} with k = mu / M, so the position L earlier is
    # p(t) - v(t) (e^{k L} - 1) / k. The USBL (0.5 s latency) delivers that position
    # plus the mount offset at t; each filter's model of the sample must give it.
    p = VehicleParams.thesis()
    env = KambaraEnv(task="Waypoint", sensors="positioning")
    env.reset(seed=0)
    i = [s.TYPE for s in env.suite.sensors].index("usbl")
    sensor = env.suite.sensors[i]
    L = sensor.latency_s
    assert L == 0.5
    s = np.zeros(12)
    s[[0, 1, 2, 4, 5]] = [2.0, 0.4, -1.0, 1.5, -0.1]
    k = np.array([p.mu_x, p.mu_y, p.mu_z]) / p.mass
    v = s[[1, 3, 5]]
    expected = s[[0, 2, 4]] - v * np.expm1(k * L) / k + sensor.sp[P_R:P_R + 3]
    for kind in ("kf", "ekf", "ukf"):
        est = StateEstimator(kind, env.suite, p)
        x = np.zeros(est.n)
        x[:12] = s
        if kind == "kf":  # the compensated sample z - R_hat r against H x
            z = est._kf_H[i] @ s + sensor.sp[P_R:P_R + 3]
        else:
            z = est._measurement(x, np.zeros(5), sensor, i)
        np.testing.assert_allclose(z, expected, atol=1e-12, err_msg=kind)


# ---- observability: the x, y sigma ---------------------------------------------------
def _std_history(sensors, steps=600):
    env = KambaraEnv(task="DepthHeading", sensors=sensors, observation="truth")
    s0 = np.zeros(12)
    s0[4] = 1.5
    _, info = env.reset(seed=3, options={"initial_state": s0, "target": [1.5, 0.0]})
    out = [info["estimate_std"]]
    for _ in range(steps):
        out.append(env.step(np.zeros(5))[4]["estimate_std"])
    return np.array(out)


def test_xy_sigma_grows_with_the_thesis_suite_and_not_with_positioning():
    # No thesis sensor reads x or y and nothing in the model depends on them, so
    # x(t) = x(0) + int v: its variance given the data is P0_xx + var(int v | data),
    # never below the initial 0.3 m, and growing with time as the velocity errors
    # integrate (0.3 m to 0.72 m in 30 s here). The USBL (0.1 m at 1 Hz) bounds it
    # instead (0.02 m after 30 s).
    thesis = _std_history("thesis")
    for col in (0, 2):                                   # x, y
        sigma = thesis[:, col]
        assert sigma[0] == 0.3
        assert np.all(sigma[1:] >= 0.3)
        assert sigma[100] < sigma[300] < sigma[600]       # 5 s, 15 s, 30 s
        assert sigma[600] > 0.3 + 1e-3
    positioning = _std_history("positioning")
    for col in (0, 2):
        sigma = positioning[:, col]
        assert sigma[600] < 0.1                           # one fix's noise or better
        assert sigma[600] <= sigma[300] <= sigma[100]      # not growing
        assert sigma[600] < thesis[600, col] / 3


# ---- the initial estimate is the truth plus a draw from P0 ---------------------------
def _chi2_quantile(p_z: float, k: int) -> float:
    """Wilson-Hilferty: chi2_k quantile ~ k (1 - 2/(9k) + z sqrt(2/(9k)))^3, z the
    standard normal quantile (here 3.29 for 99.9 % two-sided); good to < 0.1 % for
    k in the hundreds."""
    c = 2.0 / (9.0 * k)
    return k * (1.0 - c + p_z * math.sqrt(c)) ** 3


def test_initial_estimate_is_truth_plus_a_draw_from_P0():
    std = np.array([0.4, 0.06, 0.25, 0.04, 0.12, 0.03, 0.07, 0.01, 0.03, 0.015, 0.2, 0.025])
    env = KambaraEnv(task="StationKeeping", estimator_config={"initial_std": std.tolist()})
    n = 400
    z = np.empty((n, 12))
    for seed in range(n):
        _, info = env.reset(seed=seed)
        err = info["estimate"] - info["state"]
        err[10] = wrap_angle(err[10])
        z[seed] = err / std
        np.testing.assert_array_equal(info["estimate_std"], std)      # P0 = diag(std^2)
    z_999 = 3.2905                     # 99.9 % two-sided normal quantile
    lo, hi = _chi2_quantile(-z_999, n), _chi2_quantile(z_999, n)
    # by hand for k = 400: c = 1/1800, 400 (1 - c -+ 3.29 sqrt(c))^3 = 313.4 and 499.7
    assert 313.0 < lo < 313.8 and 499.3 < hi < 500.1
    for k in range(12):
        assert abs(z[:, k].mean()) < z_999 / math.sqrt(n), k       # mean 0
        assert lo < np.sum(z[:, k] ** 2) < hi, k                  # variance 1
    corr = np.corrcoef(z.T)[np.triu_indices(12, 1)]               # independent entries
    assert np.abs(corr).max() < 4.0 / math.sqrt(n)
    # and over every entry at once: sum z^2 ~ chi2(4800)
    k_all = 12 * n
    assert _chi2_quantile(-z_999, k_all) < np.sum(z**2) < _chi2_quantile(z_999, k_all)


# ---- the randomisation reaches the plant ---------------------------------------------
def _roll_rate_after_one_step(env, axis):
    s0 = np.zeros(12)
    s0[4], s0[axis] = 1.5, 0.2
    env.reset(seed=0, options={"initial_state": s0, "target": [1.5, 0.0]})
    return env.step(np.zeros(5))[4]["state"][axis + 1]


@pytest.mark.parametrize("axis, inertia_index, mu", [(6, 0, P.mu_phi), (8, 1, P.mu_theta)])
def test_inertia_scale_reaches_the_plant(axis, inertia_index, mu):
    # From rest at 0.2 rad, I q'' = -M g l6 sin q - mu q', so after dt the rate is
    # -(M g l6 sin q / I) dt (1 - mu dt / (2 I)) to second order in dt (the next term is
    # under 0.4 % here): doubling the inertia halves the angular acceleration.
    k = P.mass * P.g * P.l6
    dt = 0.05
    for scale in (1.0, 2.0):
        env = KambaraEnv(task="DepthHeading", observation="truth",
                         randomize={"inertia_scale": [scale, scale]})
        inertia = scale * P.inertia[inertia_index]
        expected = -(k * math.sin(0.2) / inertia) * dt * (1.0 - mu * dt / (2.0 * inertia))
        assert _roll_rate_after_one_step(env, axis) == pytest.approx(expected, rel=0.01)
        # the filter is not told
        assert env.estimator.params.inertia[inertia_index] == P.inertia[inertia_index]
    ranged = KambaraEnv(task="DepthHeading", observation="truth",
                        randomize={"inertia_scale": [1.5, 2.5]})
    drawn = set()
    for seed in range(5):
        ranged.reset(seed=seed)
        drawn.add(ranged.episode_scales["inertia_scale"])
        assert ranged.plant_params.inertia[2] == pytest.approx(
            ranged.episode_scales["inertia_scale"] * P.inertia[2])
    assert len(drawn) == 5 and all(1.5 <= d <= 2.5 for d in drawn)


def _start_offsets(randomize, n=300):
    env = KambaraEnv(task="StationKeeping", observation="truth", randomize=randomize)
    rows = []
    for seed in range(n):
        _, info = env.reset(seed=seed)
        ref = env.task.reference()
        s = info["state"]
        rows.append([*(s[[0, 2, 4]] - ref.position), wrap_angle(s[10] - ref.heading)])
    return np.array(rows)


def test_initial_position_and_heading_randomisation_reach_the_plant():
    # StationKeeping starts at target + U(-r, r) in x and y, U(-0.6 r, 0.6 r) in z, and
    # heading + U(-h, h): for U(-a, a), E|u| = a / 2 with std a / sqrt(12) per draw.
    n = 300
    default = _start_offsets({}, n)
    assert np.abs(default[:, :2]).max() <= 0.5 and np.abs(default[:, 3]).max() <= math.radians(30)
    wide = _start_offsets({"initial_position_m": 2.0, "initial_heading_deg": 90.0}, n)
    for col, a in ((0, 2.0), (1, 2.0), (2, 1.2), (3, math.pi / 2)):
        u = np.abs(wide[:, col])
        assert u.max() <= a and u.max() > 0.95 * a, col
        assert abs(u.mean() - a / 2) < 4 * (a / math.sqrt(12)) / math.sqrt(n), col
