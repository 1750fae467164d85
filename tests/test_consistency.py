"""Filter consistency on short seeded episodes of the cases issue 11 section 3 fixed
(``scripts/consistency.py`` prints the full table with bootstrap CIs).

NEES per state, e_i^2 / P_ii averaged over the steps, is 1 in expectation for a
consistent filter whatever the correlations between the states."""

import numpy as np

import kambara_env  # noqa: F401  (registers the ids)
from agents.registry import make_controller
from kambara_env.fusion.linear_kf import measurement_matrix


def _per_state_nees(task, sensors, steps, seed, undelayed=False):
    import gymnasium as gym

    env = gym.make(f"Kambara-{task}-v0", sensors=sensors, observation="filtered")
    u = env.unwrapped
    if undelayed:  # the model before the latency term: the USBL read as of delivery
        est = u.estimator
        i = [s.TYPE for s in u.suite.sensors].index("usbl")
        est._kf_H[i] = measurement_matrix(est._model.a, "usbl", 3)
    ctrl = make_controller("pid", env)
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    ratio, nees = np.zeros(12), 0.0
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
        e, P = info["estimation_error"], u.estimator.P
        ratio += e**2 / np.diag(P)
        nees += e @ np.linalg.solve(P, e) / 12
        assert not (terminated or truncated)
    return ratio / steps, nees / steps


def test_the_delayed_usbl_fix_no_longer_makes_the_kf_overconfident_in_y():
    # Waypoint, positioning suite, PID on the estimate, seed 0, 15 s: the vehicle sails
    # at up to 0.5 m/s, so a 0.5 s old USBL fix read as current is off by ~0.25 m against
    # its 0.1 m noise. Read as h(e^{-A L} x) the y error is within its sigma (ratio 0.70
    # here); read as of delivery it was 10.2 (NEES/dof 1.50, 26 with seed 1).
    ratio, nees = _per_state_nees("Waypoint", "positioning", 300, seed=0)
    assert ratio[[0, 2]].max() < 2.0, ratio
    assert nees < 1.0, nees
    ratio_old, nees_old = _per_state_nees("Waypoint", "positioning", 300, seed=0,
                                          undelayed=True)
    assert ratio_old[2] > 5.0 and nees_old > 1.25, (ratio_old, nees_old)
