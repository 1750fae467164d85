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


def _matched_settings(q):
    """Small initial attitude sigmas (a tenth of the default): the matched-model runs
    test the filter and its scoring, not the first accelerometer update at a large
    attitude error (README, *Consistency*: the KF's heading transient)."""
    from kambara_env.fusion.estimation import EstimatorSettings

    std = list(EstimatorSettings().initial_std)
    for i in (6, 8, 10):
        std[i] *= 0.1
    return EstimatorSettings(q_linear=q, q_angular=q, initial_std=tuple(std))


def test_the_kf_on_a_plant_that_is_its_own_model_has_nees_chi_square_with_12_dof():
    # Issue 11 section 3 step (a): truth from the kf's own F and Q, samples from its own
    # h plus N(0, R) at their own time stamps, initial error from N(0, P0). The final-step
    # NEES of independent seeds sums to a chi-square with 12 x seeds dof (Bar-Shalom et
    # al. 2001, 5.4.2): its 99.9 % interval from scipy is the tolerance. A process noise
    # 100x the default makes P Q-dominated, so the test could fail both ways: with the
    # plant's noise switched off (the env's fault-free plant) the same filter is
    # pessimistic by about half, far below the interval.
    from scipy.stats import chi2

    from agents.consistency import matched_model_run

    settings = _matched_settings(4e-2)
    seeds = 8  # 1 s each: 0.4 s of CPU per run
    final = [matched_model_run("positioning", s, 1.0, 1.0, settings)[0][-1]
             for s in range(seeds)]
    dof = 12 * seeds
    lo, hi = chi2.ppf([0.0005, 0.9995], dof)
    assert lo <= sum(final) <= hi, (sum(final) / dof, lo / dof, hi / dof)  # 0.95
    quiet = [matched_model_run("positioning", s, 1.0, 0.0, settings)[0][-1]
             for s in range(6)]
    assert sum(quiet) < chi2.ppf(0.01, 12 * 6), sum(quiet) / 72  # 0.59 < 0.66


def _rest_rate_ratio(config, seeds):
    """Mean e_i^2 / P_ii of dz and the three rates over 300 steps at rest (zero thrust,
    StationKeeping, thesis suite: the plant does not move) and ``seeds`` seeds."""
    import gymnasium as gym

    out = []
    for seed in range(seeds):
        env = gym.make("Kambara-StationKeeping-v0", observation="filtered",
                       estimator_config=config)
        u = env.unwrapped
        env.reset(seed=seed)
        ratio = np.zeros(12)
        for _ in range(300):
            info = env.step(np.zeros(5))[4]
            ratio += info["estimation_error"] ** 2 / np.diag(u.estimator.P)
        out.append(ratio[[5, 7, 9, 11]] / 300)
    return float(np.mean(out))


def test_at_rest_the_kfs_pessimism_was_its_process_noise_the_plant_has_none():
    # Step (c) of the diagnosis: the fault-free thesis plant at rest has no process noise,
    # so the old default q (4e-4, LEGACY) only inflates P; dz and the rates read 0.2-0.3
    # of their variance (the matched model with its plant noise off gives the same
    # 0.26-0.37). With the derived tuning (DERIVED: q a 1e-50 floor, the accelerometer's
    # coupling at the model's specific force) the same filter on the same samples is consistent: a
    # chi-square(1) mean of 1.
    from kambara_env.fusion.settings import DERIVED, LEGACY

    legacy = _rest_rate_ratio(LEGACY, 6)
    assert legacy < 0.4, legacy
    quiet = _rest_rate_ratio(DERIVED, 10)
    assert 0.7 < quiet < 1.5, quiet


def _final_nees(config, seeds, steps=100):
    """Sum over ``seeds`` PID episodes (Waypoint, positioning suite, the kf on its own
    estimate) of the NEES e' P^-1 e over the 12 states at the last of ``steps`` steps."""
    import gymnasium as gym

    total = 0.0
    for seed in range(seeds):
        env = gym.make("Kambara-Waypoint-v0", sensors="positioning", observation="filtered",
                       estimator_config=config)
        ctrl = make_controller("pid", env)
        obs, info = env.reset(seed=seed)
        ctrl.reset(seed)
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
            assert not (terminated or truncated)
        e, P = info["estimation_error"], env.unwrapped.estimator.P
        total += float(e @ np.linalg.solve(P, e))
        env.close()
    return total


def test_a_pid_episode_has_a_chi_square_final_nees_with_the_derived_process_noise():
    # Independent seeds: the final-step NEES of a consistent filter is chi-square with 12
    # dof each (Bar-Shalom et al. 2001, 5.4.2), so their sum over 8 seeds lies in the
    # chi-square(96) 99 % interval (scipy). Driven by PID (5 s of thrust and turning).
    # The old tuning (LEGACY: white q 4e-4, coupling at the measured f) fails it on the
    # same episodes: 3.0 per dof, overconfident from the heading transient of the first
    # accelerometer samples.
    from scipy.stats import chi2

    from kambara_env.fusion.settings import DERIVED, LEGACY

    seeds = 8
    lo, hi = chi2.ppf([0.005, 0.995], 12 * seeds)
    derived = _final_nees(DERIVED, seeds)
    assert lo <= derived <= hi, (derived / 96, lo / 96, hi / 96)  # 0.82 in [0.67, 1.38]
    legacy = _final_nees(LEGACY, seeds)
    assert legacy > hi, legacy / (12 * seeds)
