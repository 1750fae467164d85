"""The innovation-driven process noise (kambara_env.fusion.adaptive_noise) against closed
forms: the Wilson-Hilferty quantile against scipy's chi-square, and the rule on a scalar
random walk, where the steady filter's mean NIS for any assumed q is known in closed form."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy import optimize, stats

from kambara_env.fusion.adaptive_noise import (
    AQ_BETA,
    adapt_note,
    adapt_predict,
    aq_size,
    chi2_ratio_quantile,
    config_array,
)
from kambara_env.fusion.settings import ADAPTIVE, EstimatorSettings

H, R = 0.05, 0.01  # sample interval [s], measurement variance of the scalar walk
DEAD_T3 = [{"thruster": 2, "mode": "dead", "onset_s": 0.5}]
"""A failure the filters do not model, so the factor rises (env tests)."""


def _cfg(**kw) -> np.ndarray:
    return config_array(EstimatorSettings(q_adapt_max=1.0, **kw))


@pytest.mark.parametrize("nu", [6, 20, 100, 1000])
@pytest.mark.parametrize("p", [1e-3, 1e-4])
def test_wilson_hilferty_quantile_is_scipys_chi_square(nu, p):
    exact = stats.chi2.isf(p, nu) / nu
    assert chi2_ratio_quantile(float(nu), stats.norm.isf(p)) == pytest.approx(exact, rel=0.03)


def steady_nis(q_hat: float, q_true: float) -> float:
    """Mean NIS of the steady scalar filter that assumes a walk of q_hat on a walk of
    q_true: its Riccati prior P, gain K, and the true prior error variance of that gain,
    Pe = (K^2 R + q_true H) / (1 - (1 - K)^2); NIS = (Pe + R) / (P + R)."""
    qh = q_hat * H
    P = (qh + math.sqrt(qh * qh + 4.0 * qh * R)) / 2.0
    K = P / (P + R)
    Pe = (K * K * R + q_true * H) / (1.0 - (1.0 - K) ** 2)
    return (Pe + R) / (P + R)


def walk(q_true, floor, q_max, n, seed, cfg):
    """A scalar Kalman filter on a random walk of spectral density ``q_true(k)``, its
    process noise ``floor + beta q_max`` from the rule; the q and NIS of every step."""
    rng = np.random.default_rng(seed)
    aq = np.zeros(aq_size(1))
    x = xh = 0.0
    P = R
    qs, nis = np.empty(n), np.empty(n)
    for k in range(n):
        beta = adapt_predict(aq, cfg, H)
        qs[k] = floor + beta * q_max
        x += rng.normal(0.0, math.sqrt(q_true(k) * H))
        P += qs[k] * H
        S = P + R
        v = x + rng.normal(0.0, math.sqrt(R)) - xh
        nis[k] = v * v / S
        adapt_note(aq, 0, nis[k], 1, math.inf)
        K = P / S
        xh += K * v
        P *= 1.0 - K
    return qs, nis


def test_steady_q_on_a_walk_is_the_covariance_matching_q():
    """With a constant unmodelled walk the factor settles near the q whose steady filter
    has NIS per dof 1 (the closed form's root, the true q), and the filter's mean NIS is 1."""
    q_true = 0.02
    root = optimize.brentq(lambda q: steady_nis(q, q_true) - 1.0, 1e-6, 1.0)
    assert root == pytest.approx(q_true, rel=1e-6)
    qs, nis = walk(lambda k: q_true, 1e-12, 4 * q_true, 24000, 5, _cfg())
    q_mean = qs[4000:].mean()
    assert q_mean == pytest.approx(root, rel=0.15)
    assert steady_nis(q_mean, q_true) == pytest.approx(1.0, abs=0.05)
    assert nis[4000:].mean() == pytest.approx(1.0, abs=0.05)


def test_stays_at_the_floor_on_the_matched_model():
    """A walk the filter models exactly: the factor rises only on a false alarm of the
    window test, at most a Poisson bound of (tests x false-alarm probability) times."""
    settings = EstimatorSettings()
    n = 20000
    qs, _ = walk(lambda k: 1e-3, 1e-3, 4e-3, n, 7, _cfg())
    raised = np.diff((qs > 1e-3).astype(int)) == 1
    assert raised.sum() <= stats.poisson.isf(1e-6, n * settings.q_adapt_false_alarm)
    assert np.mean(qs > 1e-3) < 0.02


def test_rises_after_a_model_jump_and_returns_to_the_floor():
    """The walk's q jumps from the floor's to 0.05 for 20 s: the factor leaves the floor
    within 3 s (the innovations grow as the unmodelled walk accumulates), and after the
    jump it falls back to exactly the floor (the extra noise makes the filter pessimistic,
    NIS per dof below 1), not before 5 s and within 60 s."""
    on, off, floor = 400, 800, 1e-9  # steps: 20 s and 40 s
    qs, _ = walk(lambda k: 0.05 if on <= k < off else floor, floor, 0.1, 2400, 3, _cfg())
    assert qs[:on].max() == floor
    assert qs[on:on + 60].max() > floor + 0.001
    assert qs[off - 100:off].min() > floor + 0.005
    back = np.flatnonzero(qs[off:] == floor)
    assert 100 < back[0] < 1200
    assert qs[off + back[0]:].max() == floor


def test_an_outlier_moves_the_window_by_at_most_the_gate():
    aq = np.zeros(aq_size(2))
    adapt_note(aq, 1, 1e6, 3, 21.1)
    adapt_note(aq, 1, math.nan, 3, 21.1)
    assert aq.tolist() == [0.0, 0.0, 0.0, 0.0, 21.1, 3.0, 3.0]


def test_off_changes_nothing():
    aq = np.zeros(aq_size(1))
    adapt_note(aq, 0, 50.0, 1, math.inf)
    before = aq.copy()
    assert adapt_predict(aq, config_array(EstimatorSettings()), H) == 0.0
    assert np.array_equal(aq, before)


@pytest.mark.parametrize("key, value, expected", [
    ("q_adapt_max", -1e-4, "a number >= 0"),
    ("q_adapt_window_s", 0.0, "a positive number of seconds"),
    ("q_adapt_time_s", math.inf, "a positive number of seconds"),
    ("q_adapt_false_alarm", 0.7, "a probability in (0, 0.5)"),
])
def test_bad_settings_name_the_key_and_value(key, value, expected):
    with pytest.raises(ValueError, match=re.escape(f"'{key}' = {value!r}; expected {expected}")):
        EstimatorSettings(**{key: value})


def test_env_compiled_and_python_paths_adapt_alike():
    """The env's compiled step and the Python reference make the same factor decisions
    on a run where the factor rises (the kf with ADAPTIVE, random thrust, T3 dead from
    0.5 s)."""
    import gymnasium as gym

    import kambara_env  # noqa: F401

    def run(compiled):
        env = gym.make("Kambara-DepthHeading-v0", estimator="kf", estimator_config=ADAPTIVE,
                       observation="filtered", thruster_failures=DEAD_T3)
        env.reset(seed=3)
        est = env.unwrapped.estimator
        est.use_compiled = compiled
        rng = np.random.default_rng(0)
        beta = []
        for _ in range(60):
            env.step(rng.uniform(-1, 1, env.action_space.shape))
            beta.append(est.filter.adapt[AQ_BETA])
        return np.array(beta), est.filter.x.copy(), est.filter.P.copy()

    bc, xc, Pc = run(True)
    bp, xp, Pp = run(False)
    assert bc.max() > 0.0
    np.testing.assert_array_equal(bc > 0.0, bp > 0.0)  # same decisions, same steps
    np.testing.assert_allclose(bc, bp, rtol=1e-10)
    np.testing.assert_allclose(xc, xp, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Pc, Pp, rtol=1e-10, atol=1e-15)


def test_vector_env_adapts_bit_for_bit_as_single_envs():
    """Deterministic: the compiled vector step and the loop of single envs give the same
    bits, the adaptation's state included, on a run where the factor rises."""
    from tests.vector_pairs import paired_steps

    kw = dict(task="DepthHeading", sensors="thesis", estimator="ekf",
              estimator_config=ADAPTIVE, thruster_failures=DEAD_T3)
    raised = 0.0
    for _, _, _, vec, ref in paired_steps(2, 40, 45, 1.2, **kw):  # one autoreset
        np.testing.assert_array_equal(vec.FP, np.stack([e.estimator.filter.P for e in ref.envs]))
        adapt = np.stack([e.estimator.filter.adapt for e in ref.envs])
        np.testing.assert_array_equal(vec._rows.fstate["aq"], adapt)
        raised = max(raised, float(adapt[:, AQ_BETA].max()))
    assert raised > 0.0


def test_faults_estimator_config_takes_a_preset_or_a_mapping():
    from agents.cli import _estimator_config
    from agents.fault_scenarios import load_scenario
    from agents.faults import fault_jobs

    assert _estimator_config("adaptive") == ADAPTIVE
    assert _estimator_config("{q_adapt_max: 1.0e-5}") == {"q_adapt_max": 1e-5}
    assert _estimator_config(None) is None
    with pytest.raises(ValueError, match=r"--estimator-config '\[1, 2\]': expected a mapping"):
        _estimator_config("[1, 2]")
    jobs = fault_jobs([load_scenario("depth_bias_step")], ["kf"], 1, {"q_adapt_max": 1e-5})
    assert jobs[0].env_kwargs["estimator_config"]["q_adapt_max"] == 1e-5
