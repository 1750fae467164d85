"""The compiled EKF and UKF (:mod:`kambara_env.fusion.nonlinear`) against the Python
reference path, and the analytic Jacobians they linearise with against finite
differences.

The episode test steps two envs with the same seed and actions, one with the compiled
fusion and one with ``use_compiled = False`` (the estimators library's
ExtendedKalmanFilter / UnscentedKalmanFilter on the estimator's callables), and
requires the same gate decisions and resets at every step and the estimate and
covariance equal to 1e-10 relative (to each entry's standard deviation scale). It runs
``KAMBARA_NONLINEAR_STEPS`` control steps (default 40, about 8 s for the four cases;
``KAMBARA_NONLINEAR_STEPS=1200`` runs a full 60 s episode, several minutes).
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401
from kambara_env.vehicle.dynamics import derivative_kernel, jacobian_kernel, rk4_kernel
from kambara_env.vehicle.params import VehicleParams

STEPS = int(os.environ.get("KAMBARA_NONLINEAR_STEPS", "40"))
# Outliers on every sensor a suite fuses often, so the gate decides within a short run.
SUITES = {
    "thesis": {"include": "thesis",
               "sensors": {"depth": {"spike_prob": 0.05, "spike_magnitude": 0.3}}},
    "positioning": {"include": "positioning",
                    "sensors": {"depth": {"spike_prob": 0.05, "spike_magnitude": 0.3},
                                "dvl": {"spike_prob": 0.3, "spike_magnitude": 0.5}}},
}


def _central_differences(f, x, eps=1e-6):
    cols = []
    for j in range(x.shape[0]):
        e = eps * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += e
        xm[j] -= e
        cols.append((f(xp) - f(xm)) / (2 * e))
    return np.stack(cols, axis=1)


def _state(rng):
    s = rng.normal(0.0, 0.4, 12)
    s[[6, 8]] = rng.uniform(-0.6, 0.6, 2)
    return s


def test_transition_jacobian_matches_finite_differences():
    c = VehicleParams.thesis().kernel_constants()
    rng = np.random.default_rng(5)

    def deriv(s, u):
        out = np.empty(12)
        derivative_kernel(s, u, c, out)
        return out

    for _ in range(5):
        s, u = _state(rng), rng.uniform(-15, 20, 5)
        A, B = np.empty((12, 12)), np.empty((12, 5))
        jacobian_kernel(s, u, c, np.empty((4, 3, 3)), A, B)
        np.testing.assert_allclose(A, _central_differences(lambda x, u=u: deriv(x, u), s),
                                   atol=1e-7)
        np.testing.assert_allclose(B, _central_differences(lambda v, s=s: deriv(s, v), u),
                                   atol=1e-7)
        # the EKF's F = I + A h + (A h)^2 / 2 is the Jacobian of one RK4 step to O(h^3)
        h = 0.01

        def rk4(x, u=u, h=h):
            y = x.copy()
            rk4_kernel(y, u, c, h, np.empty((5, 12)))
            return y

        F = np.eye(12) + A * h + 0.5 * (A * h) @ (A * h)
        err = np.max(np.abs(F - _central_differences(rk4, s)))
        assert err < 50 * (h * np.max(np.abs(A))) ** 3, err


def _make(kind, sensors, compiled):
    env = gym.make("Kambara-DepthHeading-v0", estimator=kind, sensors=sensors).unwrapped
    env.estimator.use_compiled = compiled
    env.reset(seed=7)
    return env


@pytest.mark.parametrize("suite", list(SUITES))
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_compiled_nonlinear_fusion_equals_the_python_path(kind, suite):
    fast, ref = _make(kind, SUITES[suite], True), _make(kind, SUITES[suite], False)
    rng = np.random.default_rng(1)
    gated, worst = 0, 0.0
    for k in range(STEPS):
        action = rng.uniform(-0.5, 0.5, 5).astype(np.float32)
        _, _, term_a, _, info_a = fast.step(action)
        _, _, term_b, _, info_b = ref.step(action)
        fa, fb = fast.estimator.filter, ref.estimator.filter
        assert info_a["counters"] == info_b["counters"], k
        assert (fa.n_gated, fa.n_resets, fa.n_steps) == (fb.n_gated, fb.n_resets, fb.n_steps)
        assert info_a["nis_dof"] == info_b["nis_dof"]
        sd = np.sqrt(np.diag(fb.P))
        err_x = np.max(np.abs(fa.x - fb.x) / (np.abs(fb.x) + sd))
        err_p = np.max(np.abs(fa.P - fb.P) / (np.abs(fb.P) + np.outer(sd, sd)))
        worst = max(worst, err_x, err_p)
        assert err_x < 1e-10 and err_p < 1e-10, (k, err_x, err_p)
        gated = fb.n_gated
        if term_a or term_b:
            assert term_a == term_b
            break
    assert fast.estimator._fusion[1] is not None  # the compiled path ran
    assert gated > 0, worst  # and the gate decided some samples

