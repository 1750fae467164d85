"""Sensor physics and measurement models, checked against independent computations."""

import math

import numpy as np
import pytest

from kambara_env.sensors import SensorSuite
from kambara_env.vehicle.dynamics import (
    DPHI,
    DPSI,
    DTHETA,
    PHI,
    PSI,
    THETA,
    Z,
    derivative_kernel,
    rotation_matrix,
)
from kambara_env.vehicle.params import VehicleParams

G = 9.81
C = VehicleParams().kernel_constants()


def const_nodes(state, deriv=None, thrust=None, k=2):
    thrust = np.zeros(5) if thrust is None else thrust
    s = np.asarray(state, float)
    d = np.empty(12)
    if deriv is None:
        derivative_kernel(s, np.asarray(thrust, float), C, d)
    else:
        d[:] = deriv
    return np.tile(s, (k + 1, 1)), np.tile(d, (k + 1, 1))


def one_sensor(cfg):
    return SensorSuite({"sensors": {"s": cfg}}, source="test.yaml")


def first_sample(suite, state, deriv=None, thrust=None, name=None):
    thrust = np.zeros(5) if thrust is None else thrust
    nodes, derivs = const_nodes(state, deriv, thrust)
    suite.reset()
    out = suite.step(0.0, 0.05, nodes, derivs, thrust, np.random.default_rng(0))
    return next(o for o in out if name is None or o.sensor == name)


@pytest.mark.parametrize("psi", [-3.0, -1.2, 0.0, 0.7, 2.5, math.pi - 1e-3])
def test_accelerometer_at_rest_reads_one_g_vertical_at_any_yaw(psi):
    suite = SensorSuite("ideal")
    acc = suite["accelerometer"]
    state = np.zeros(12)
    state[PSI] = psi
    sample = first_sample(suite, state, name="accelerometer")
    q = acc.resolution
    assert np.all(np.abs(sample.value - [0.0, 0.0, -G]) <= q / 2 + 1e-12)
    assert abs(abs(sample.value[2]) - G) <= q[2] / 2 + 1e-12


def test_accelerometer_lever_arm_under_pure_rotation_matches_numpy():
    r = np.array([0.25, -0.12, 0.18])
    acc = one_sensor({"type": "accelerometer", "position_m": r.tolist(), "noise_std": 0.0,
                      "bias_walk": 0.0})["s"]
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = np.zeros(12)
        s[[PHI, THETA, PSI]] = rng.uniform(-0.5, 0.5, 3)
        w = rng.uniform(-1.5, 1.5, 3)
        alpha = rng.uniform(-2.0, 2.0, 3)
        s[[DPHI, DTHETA, DPSI]] = w
        d = np.zeros(12)
        d[[DPHI, DTHETA, DPSI]] = alpha
        got, ok = acc.true_reading(s, d, np.zeros(5))
        R = rotation_matrix(s[PHI], s[THETA], s[PSI])
        expected = R.T @ np.array([0.0, 0.0, -G]) + np.cross(alpha, r) + np.cross(
            w, np.cross(w, r))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        assert ok


def test_accelerometer_lever_terms_pass_through_the_suite():
    r = [0.3, 0.0, 0.0]
    suite = one_sensor({"type": "accelerometer", "position_m": r, "noise_std": 0.0,
                        "bias_walk": 0.0})
    s = np.zeros(12)
    s[DPSI] = 2.0       # yaw rate: centripetal -w^2 r along body x
    d = np.zeros(12)
    d[DPSI] = 1.0       # yaw acceleration: alpha x r along body y
    sample = first_sample(suite, s, d)
    q = suite["s"].resolution
    expected = np.array([-4.0 * 0.3, 1.0 * 0.3, -G])
    assert np.all(np.abs(sample.value - expected) <= q / 2 + 1e-12)


def test_saturation_and_quantisation_bound_the_output():
    suite = SensorSuite("ideal")
    acc, dep = suite["accelerometer"], suite["depth"]
    for z, az in ((10.0, 3 * G), (-1.0, -5 * G), (1.234567, 0.3)):
        s = np.zeros(12)
        s[Z] = z
        d = np.zeros(12)
        d[1] = az   # forward acceleration beyond +-1.5 g
        nodes, derivs = const_nodes(s, d)
        suite.reset()
        out = suite.step(0.0, 0.05, nodes, derivs, np.zeros(5), np.random.default_rng(0))
        for o in out:
            sen = suite[o.sensor]
            lo, hi = sen.output_range.T
            assert np.all(o.value >= lo) and np.all(o.value <= hi)
            q, q0 = sen.comp[9, : sen.dim], sen.comp[10, : sen.dim]
            steps = np.where(q > 0, (o.value - q0) / np.where(q > 0, q, 1.0), 0.0)
            np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        a = next(o for o in out if o.sensor == "accelerometer").value
        dv = next(o for o in out if o.sensor == "depth").value
        if az > 1.5 * G:
            assert a[0] == acc.output_range[0, 1] and a[0] <= 1.5 * G
        if az < -1.5 * G:
            assert a[0] == acc.output_range[0, 0] and a[0] >= -1.5 * G
        if z > dep.max_depth:
            assert dv[0] == dep.output_range[0, 1] <= dep.max_depth
        if z < 0:
            assert 0.0 <= dv[0] <= dep.resolution[0]


def test_accelerometer_range_is_1p5_g_from_the_voltage_swing():
    acc = SensorSuite("thesis")["accelerometer"]
    lo, hi = acc.output_range[0]
    assert abs(hi - 1.5 * G) <= acc.resolution[0] and abs(lo + 1.5 * G) <= acc.resolution[0]
    assert acc.volts_per_g == pytest.approx(1.5)


def test_depth_kernel_equals_explicit_electrical_chain():
    dep = SensorSuite("ideal")["depth"]
    assert dep.max_depth == pytest.approx(5 * 6894.757 / (1000 * 9.81), rel=1e-6)
    assert dep.volts_per_m / 100 == pytest.approx(0.0142, abs=2e-4)   # ~14 mV/cm
    for z in np.linspace(0.0, dep.max_depth - 0.01, 97):
        s = np.zeros(12)
        s[Z] = z
        got = first_sample(one_sensor({"type": "depth", "noise_std": 0, "bias_walk": 0}),
                           s).value[0]
        assert got == pytest.approx(dep.electrical_chain(z), abs=1e-12)
        assert abs(got - z) <= dep.resolution[0] / 2 + 1e-12


def _tcm2(per_amp_z):
    return one_sensor({"type": "tcm2", "noise_std_deg": 0.0, "hard_iron_per_amp_ut":
                       [0.0, 0.0, per_amp_z], "amps_per_newton": 1.0})


def test_tcm2_out_of_range_flag_exactly_at_80_ut():
    suite = _tcm2(-10.0)
    F, inc = 58.0, math.radians(-66.0)
    bz_earth = F * math.sin(inc)              # level, body z = ground z
    current_at_limit = (80.0 + bz_earth) / 10.0   # -bz_earth + 10 I = 80 -> |bz| = 80
    flags = []
    for cur in (0.0, 1.0, current_at_limit - 1e-6, current_at_limit + 1e-6, 5.0, 8.0):
        u = np.array([cur, 0.0, 0.0, 0.0, 0.0])
        nodes, derivs = np.zeros((3, 12)), np.zeros((3, 12))
        out = suite.step(0.05 * len(flags), 0.05, nodes, derivs, u, np.random.default_rng(0))
        field = suite["s"].field_body(np.zeros(12), u)
        expected_bz = bz_earth - 10.0 * cur
        assert field[2] == pytest.approx(expected_bz, abs=1e-9)
        assert out[0].valid == (abs(expected_bz) <= 80.0)
        flags.append(out[0].valid)
        if not out[0].valid:
            assert np.all(np.isnan(out[0].value))
    assert flags == [True, True, True, False, False, False]
    assert suite.counters["s"]["invalid"] == 3


def test_tcm2_heading_from_field_equals_yaw_without_hard_iron():
    sen = _tcm2(0.0)["s"]
    rng = np.random.default_rng(5)
    for _ in range(50):
        s = np.zeros(12)
        s[[PHI, THETA]] = rng.uniform(-0.6, 0.6, 2)
        s[PSI] = rng.uniform(-math.pi, math.pi)
        z, ok = sen.true_reading(s, np.zeros(12), np.zeros(5))
        assert ok
        np.testing.assert_allclose(z, [s[PHI], s[THETA], s[PSI]], atol=1e-9)


def test_tcm2_heading_wraps_to_minus_pi_pi():
    suite = one_sensor({"type": "tcm2", "noise_std_deg": 0.0, "hard_iron_per_amp_ut": 0.0})
    for psi in (math.pi - 1e-4, math.pi, -math.pi, 3 * math.pi + 0.3, -7.0):
        s = np.zeros(12)
        s[PSI] = psi
        v = first_sample(suite, s).value[2]
        assert -math.pi <= v < math.pi
        err = (v - psi + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) <= math.radians(0.1) + 1e-12


def _random_state(rng):
    s = rng.normal(0.0, 0.3, 12)
    s[Z] = 1.5
    return s


@pytest.mark.parametrize("cfg", [
    {"type": "depth", "position_m": [0.3, 0.1, -0.2]},
    {"type": "dgs3"},
    {"type": "tcm2", "hard_iron_per_amp_ut": 0.0},
    {"type": "accelerometer", "position_m": [0.2, -0.1, 0.15]},
    {"type": "motionpak", "position_m": [-0.3, 0.2, 0.1]},
    {"type": "dvl", "position_m": [0.4, 0.1, 0.3]},
    {"type": "usbl", "position_m": [0.1, -0.2, -0.3]},
])
def test_analytic_jacobian_matches_finite_differences(cfg):
    sen = one_sensor(cfg)["s"]
    rng = np.random.default_rng(11)
    for _ in range(5):
        s, u = _random_state(rng), rng.uniform(-2, 2, 5)
        H = sen.jacobian(s, u)
        assert sen._analytic(s, u) is not None
        H_fd, D_fd = sen.jacobian_fd(s, u)
        np.testing.assert_allclose(H, H_fd, atol=1e-7)
        np.testing.assert_allclose(sen.jacobian_thrust(s, u), D_fd, atol=1e-7)


@pytest.mark.parametrize("name", ["accelerometer", "compass", "motionpak", "dvl", "usbl"])
def test_linearize_predicts_h_to_second_order(name):
    cfgs = SensorSuite("motionpak").sensors + SensorSuite("positioning").sensors
    sen = next(s for s in cfgs if s.name == name)
    rng = np.random.default_rng(2)
    s0, u0 = _random_state(rng), rng.uniform(0.5, 2, 5)
    H, D, z0 = sen.linearize(s0, u0)
    ds, du = rng.normal(0, 1, 12), rng.normal(0, 1, 5)
    errs = []
    for eps in (1e-2, 5e-3):
        pred = z0 + H @ (eps * ds) + D @ (eps * du)
        errs.append(np.max(np.abs(sen._diff(sen.h(s0 + eps * ds, u0 + eps * du), pred))))
    assert errs[1] < 0.35 * errs[0] + 1e-10    # error is O(eps^2), not O(eps)


def test_R_includes_quantisation_and_filter_mismatch():
    sen = one_sensor({"type": "dgs3", "noise_std_deg": 0.2, "resolution_deg": 0.1,
                      "bias_deg": 0.5, "filter_model": {"noise_scale": 2.0,
                                                        "bias_deg": [0.0, 0.1, 0.0]}})["s"]
    deg = math.pi / 180
    expected = (2.0 * 0.2 * deg) ** 2 + (0.1 * deg) ** 2 / 12
    np.testing.assert_allclose(np.diag(sen.R), expected, rtol=1e-12)
    z = sen.h(np.zeros(12), np.zeros(5))
    np.testing.assert_allclose(z, [0.0, 0.1 * deg, 0.0], atol=1e-15)
    plain = one_sensor({"type": "dgs3", "bias_deg": 0.5})["s"]
    np.testing.assert_allclose(plain.h(np.zeros(12), np.zeros(5)), 0.5 * deg, atol=1e-15)


def test_h_uses_the_same_core_as_the_data():
    suite = SensorSuite("ideal")
    rng = np.random.default_rng(9)
    s, u = _random_state(rng), rng.uniform(0, 3, 5)
    s[[PHI, THETA]] = 0.1
    for sen in suite.sensors:
        out = first_sample(suite, s, thrust=u, name=sen.name)
        z = sen.h(s, u)
        assert np.all(np.abs(sen._diff(out.value, z)) <= sen.resolution / 2 + 1e-9)


def test_observes_and_angle_components():
    suite = SensorSuite("thesis")
    assert suite["depth"].observes_idx[0] == Z
    assert suite["compass"].observes == ("phi", "theta", "psi")
    assert suite["compass"].angle_components == (0, 1, 2)
    assert suite["accelerometer"].angle_components == ()


def test_motionpak_gyro_bandwidth_is_a_first_order_low_pass():
    # A rate step seen through the gyro's low-pass (60 Hz, sampled at 100 Hz): sample k
    # after the step reads w (1 - (1 - a)^k), a = 1 - exp(-2 pi f / rate), to within half
    # an LSB of the 12-bit A/D over +-50 deg/s.
    quiet = {"gyro_noise_std_deg_s": 0.0, "gyro_bias_walk_deg_s": 0.0,
             "accel_noise_std": 0.0, "accel_bias_walk": 0.0}
    suite = SensorSuite({"sensors": {"mp": {"type": "motionpak", "rate_hz": 100, **quiet}}},
                        source="test.yaml")
    rng = np.random.default_rng(0)
    suite.reset()
    rest = np.zeros(12)
    rest[Z] = 1.0
    suite.step(0.0, 0.05, *const_nodes(rest), np.zeros(5), rng)
    turning = rest.copy()
    omega = math.radians(20.0)
    turning[DPSI] = omega
    # a constant yaw rate with zero yaw acceleration: the derivative is given explicitly
    deriv = np.zeros(12)
    deriv[PSI] = omega
    out = suite.step(0.05, 0.05, *const_nodes(turning, deriv), np.zeros(5), rng)
    a = 1.0 - math.exp(-2.0 * math.pi * 60.0 / 100.0)
    lsb = math.radians(100.0) / 4096
    expected = [omega * (1.0 - (1.0 - a) ** k) for k in range(1, 6)]
    got = [o.value[2] for o in out]
    assert len(got) == 5
    np.testing.assert_allclose(got, expected, atol=lsb / 2 + 1e-12)
    assert omega - got[0] > 10 * lsb  # the filter really lags (by 2.3 % on the first sample)
