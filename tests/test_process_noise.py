"""The ``kf``'s derived process noise (the thrust turned with the estimated attitude) and
its accelerometer coupling at the model's specific force (issue 11 section 3), against
independent computations: finite differences of R(angles) T_b, a Monte Carlo of the
thrust-direction error, finite differences of the accelerometer's own h."""

import numpy as np
import pytest

from kambara_env.fusion.estimation import EstimatorSettings, StateEstimator
from kambara_env.fusion.process_noise import add_thrust_direction, thrust_direction_terms
from kambara_env.sensors.suite import SensorSuite
from kambara_env.vehicle.dynamics import rotation_matrix
from kambara_env.vehicle.linear import rotation_and_partials
from kambara_env.vehicle.params import VehicleParams

ANG = [6, 8, 10]
DDX = [1, 3, 5]
THRUST = np.array([40.0, 30.0, -20.0, 15.0, 10.0])  # [N]


def _rotations(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi) for arrays of angles, written out (N, 3, 3)."""
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.stack([
        np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], -1),
        np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], -1),
        np.stack([-st, ct * sf, ct * cf], -1)], -2)


def _thrust_accel(angles, u, mass):
    """Ground-frame acceleration of the thrust: T1, T2 push along body x, T3..T5 along
    body -z; ``angles`` (N, 3)."""
    tb = np.array([u[0] + u[1], 0.0, -(u[2] + u[3] + u[4])])
    return _rotations(angles[:, 0], angles[:, 1], angles[:, 2]) @ tb / mass


def _terms(F, gd, angles, u, P):
    n = P.shape[0]
    C, FE, paa = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3))
    rot = np.stack(rotation_and_partials(*angles))
    moving = thrust_direction_terms(F, gd, rot, u, 1.0 / VehicleParams().mass, P, C, FE, paa)
    return moving, C, FE, paa


def test_thrust_direction_jacobian_matches_finite_differences_of_R_T():
    angles = np.array([0.1, -0.15, 2.0])
    np.testing.assert_allclose(_rotations(*angles), rotation_matrix(*angles), atol=1e-15)
    mass = VehicleParams().mass
    gd = np.zeros((12, 3))
    gd[DDX, [0, 1, 2]] = 1.0  # C's DDX rows are J itself
    moving, C, _, _ = _terms(np.eye(12), gd, angles, THRUST, np.eye(12))
    assert moving
    d = 1e-6
    fd = np.stack([(_thrust_accel((angles + d * e)[None], THRUST, mass)[0]
                    - _thrust_accel((angles - d * e)[None], THRUST, mass)[0]) / (2 * d)
                   for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(C[DDX], fd, rtol=0, atol=1e-8)
    assert np.abs(fd).max() > 0.3  # m/s^2 per rad: the term is not trivially zero
    assert not _terms(np.eye(12), gd, angles, np.zeros(5), np.eye(12))[0]


def test_linearised_thrust_direction_covariance_matches_a_monte_carlo():
    # e' = F e + Gamma_DDX (a(theta_hat + e_theta) - a(theta_hat)) with the thrust held,
    # e ~ N(0, P) correlated (angles with velocities): the sample covariance of e' is
    # F P F' + the linearised terms (second-order error ~1e-3 at 0.05 rad), within the
    # Monte Carlo's sampling error; without the cross terms ('consider') or without any
    # term ('off') it is not.
    params = VehicleParams()
    est = StateEstimator("kf", SensorSuite("thesis", params=params), params)
    F, gamma, _ = est._model.interval(1.0)
    gd = np.ascontiguousarray(gamma[:, DDX])
    rng = np.random.default_rng(7)
    sd = np.array([0.05, 0.01, 0.05, 0.01, 0.05, 0.01, 0.05, 0.01, 0.05, 0.01, 0.05, 0.01])
    L = np.eye(12) + 0.6 * np.tril(rng.standard_normal((12, 12)), -1)
    corr = L @ L.T
    corr /= np.sqrt(np.outer(np.diag(corr), np.diag(corr)))
    P = corr * np.outer(sd, sd)
    angles = np.array([0.05, -0.08, 0.7])
    moving, C, FE, paa = _terms(F, gd, angles, THRUST, P)
    lin, consider = F @ P @ F.T, F @ P @ F.T
    add_thrust_direction(lin, C, FE, paa, True)
    add_thrust_direction(consider, C, FE, paa, False)
    np.testing.assert_allclose(lin, (F + C @ np.eye(12)[ANG]) @ P
                               @ (F + C @ np.eye(12)[ANG]).T, atol=1e-15)  # closed form
    N = 200_000
    e = rng.multivariate_normal(np.zeros(12), P, size=N)
    mass = params.mass
    da = _thrust_accel(angles + e[:, ANG], THRUST, mass) - _thrust_accel(angles[None],
                                                                         THRUST, mass)
    e1 = e @ F.T + da @ gd.T
    sample = np.cov(e1, rowvar=False)

    def gap(pred):  # largest entry of (sample - pred) / (sigma_i sigma_j)
        d = np.sqrt(np.diag(pred))
        return np.abs((sample - pred) / np.outer(d, d)).max()

    tol = 5.0 * np.sqrt(2.0 / N)  # 5 standard errors of a normalised sample covariance
    assert gap(lin) < tol, gap(lin)  # 0.007
    assert gap(consider) > 10 * tol, gap(consider)  # 0.96
    assert gap(F @ P @ F.T) > 10 * tol, gap(F @ P @ F.T)  # 10.8


@pytest.mark.parametrize("coupling", ["model", "measured"])
def test_accelerometer_attitude_coupling_matches_finite_differences_of_h(coupling):
    # The kf fuses y = R_hat (f - lever terms at the estimate) + g; to first order in the
    # true state its angle columns are d y / d angles = R_hat d h / d angles at the
    # estimate (h the accelerometer's own measurement model: the true dynamics, thrust
    # and gravity). The sample itself comes from a truth tilted 0.05 rad away: taken at
    # the measured f ('measured', the filter before issue 11) the coupling is off by
    # about g times that tilt error; at the model's specific force it is not.
    params = VehicleParams()
    suite = SensorSuite("thesis", params=params)
    est = StateEstimator("kf", suite, params, EstimatorSettings(accel_coupling=coupling))
    index = [s.TYPE for s in suite.sensors].index("accelerometer")
    sensor = suite.sensors[index]
    x_hat = np.array([0.0, 0.3, 0.0, -0.1, 1.5, 0.05, 0.04, 0.02, -0.03, -0.01, 1.0, 0.03])
    est.reset(x_hat)
    x_true = x_hat.copy()
    x_true[[6, 8]] += 0.05
    captured = {}

    def capture(z, u, H=None, R=None, D=None, quantum=None):
        captured["H"] = H
        return True

    est.filter.update = capture
    est.update_index(index, sensor.h(x_true, THRUST), THRUST)
    rot = rotation_matrix(*x_hat[ANG])
    d = 1e-6
    fd = np.stack([rot @ (sensor.h(x_hat + d * e, THRUST) - sensor.h(x_hat - d * e, THRUST))
                   / (2 * d) for e in np.eye(12)[ANG]], axis=1)
    gap = np.abs(captured["H"][:3, ANG] - fd).max()
    if coupling == "model":
        assert gap < 5e-3, (captured["H"][:3, ANG], fd)  # of entries up to g = 9.81
    else:
        assert gap > 0.3, gap
