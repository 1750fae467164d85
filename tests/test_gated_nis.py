"""The mean NIS a chi-square gate leaves (:func:`agents.stats.gated_nis_mean`), the
reason ``scripts/consistency.py`` reports the NIS over all samples besides the accepted
ones (README *Consistency*): against a Monte Carlo of chi-square draws, and on an
episode, where the accepted samples' NIS sum is the all-samples sum less the gated
ones'."""

import math

import numpy as np
import pytest

from agents.stats import gated_nis_mean


@pytest.mark.parametrize("dof", [1, 3])
@pytest.mark.parametrize("probability", [0.9, 0.99])
def test_gated_nis_mean_is_the_monte_carlo_mean_of_the_accepted_draws(dof, probability):
    # 2e6 chi-square(dof) draws, gated at their own empirical quantile's closed form:
    # the accepted draws' mean per dof within 4 Monte Carlo standard errors, and (so the
    # test could fail) visibly below 1: 0.62-0.96 here, many standard errors away.
    from scipy.stats import chi2

    x = np.random.default_rng(11).chisquare(dof, size=2_000_000)
    kept = x[x < chi2.ppf(probability, dof)] / dof
    se = kept.std() / math.sqrt(kept.size)
    expected = gated_nis_mean(dof, probability)
    assert abs(kept.mean() - expected) < 4 * se, (kept.mean(), expected, se)
    assert 1.0 - expected > 20 * se


def test_gated_nis_mean_at_the_default_gate():
    # The values README *Consistency* quotes for gate_probability 0.9999.
    assert gated_nis_mean(1, 0.9999) == pytest.approx(0.99840, abs=1e-5)
    assert gated_nis_mean(3, 0.9999) == pytest.approx(0.99933, abs=1e-5)


@pytest.mark.parametrize("dof, probability", [(0, 0.9), (1, 1.0), (2, 0.0)])
def test_gated_nis_mean_rejects_bad_input(dof, probability):
    with pytest.raises(ValueError, match="gated_nis_mean"):
        gated_nis_mean(dof, probability)


def test_the_accepted_nis_leaves_out_exactly_the_gated_samples():
    # A kf episode with a tight gate (0.9: a tenth of the samples rejected): per step,
    # info["nis_all"] sums every sample, info["nis"] the accepted ones, so the step's
    # all-samples sum is at least the accepted one, dof likewise, and over the episode
    # the accepted mean per dof is below the all-samples one by the closed form's
    # shortfall, 1 - gated_nis_mean: 0.38 for the depth's dof 1, 0.20 for the
    # accelerometer's and compass's 3 (asserted: more than half the smaller), what
    # consistency.py's two NIS columns differ by.
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from kambara_env.fusion.settings import DERIVED

    env = gym.make("Kambara-DepthHeading-v0", sensors="thesis", estimator="kf",
                   observation="filtered",
                   estimator_config={**DERIVED, "gate_probability": 0.9})
    env.reset(seed=0)
    acc = [0.0, 0]
    full = [0.0, 0]
    for _ in range(200):
        *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert info["nis_all_dof"] >= info["nis_dof"]
        if info["nis_dof"]:
            assert info["nis_all"] >= info["nis"] - 1e-9
            acc[0] += info["nis"]
            acc[1] += info["nis_dof"]
        full[0] += info["nis_all"]
        full[1] += info["nis_all_dof"]
    env.close()
    assert acc[1] < full[1]  # some samples were gated
    assert acc[0] / acc[1] < full[0] / full[1] - 0.5 * (1.0 - gated_nis_mean(3, 0.9))
