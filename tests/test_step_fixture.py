"""The compiled env step against its recorded results (``tests/data/step_episodes.npz``,
recorded with main's step kernel before the fusion-floor work of issue 10 section 2 by
``tests/data/make_step_fixture.py``): the same seeded episodes must give the same gate
decisions (each sample's health code, the counters) exactly, and the same estimate and
covariance to 1e-10 of each entry's own scale."""

from pathlib import Path

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.health import S_REJECTED
from kambara_env.fusion.settings import LEGACY  # the settings the episodes were recorded with
from tests.data.make_step_fixture import EPISODES, FULL_EVERY  # the recorded episodes

DATA = np.load(Path(__file__).parent / "data" / "step_episodes.npz")


@pytest.mark.parametrize("name", list(EPISODES))
def test_compiled_step_equals_the_recorded_step(name):
    d = {k.split("/", 1)[1]: DATA[k] for k in DATA.files if k.startswith(name + "/")}
    task, sensors, seed = EPISODES[name]
    env = KambaraEnv(task=task, sensors=sensors, estimator="kf", observation="filtered",
                     estimator_config=LEGACY)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    start = 0
    for k in range(len(d["n"])):
        obs, reward, _, _, info = env.step(rng.uniform(-0.6, 0.6, 5).astype(np.float32))
        fs = env._rows.fstate[env._row]
        n = int(env._views.n_out[0])
        assert n == d["n"][k], k
        # the gate decisions: each sample's code (fused, rejected), the counters
        np.testing.assert_array_equal(fs["scode"][:n], d["scode"][start:start + n], str(k))
        np.testing.assert_allclose(fs["snis"][:n], d["snis"][start:start + n], rtol=1e-9,
                                   atol=1e-12, err_msg=f"NIS, step {k}")
        start += n
        assert [info["counters"][c] for c in sorted(info["counters"])] == \
            d["counters"][k].tolist(), k
        sd = np.sqrt(d["pdiag"][k])
        np.testing.assert_allclose(fs["x"], d["x"][k], rtol=0,
                                   atol=1e-10 * (np.abs(d["x"][k]) + sd).max(),
                                   err_msg=f"x, step {k}")
        np.testing.assert_allclose(np.diag(fs["P"]), d["pdiag"][k], rtol=1e-10, atol=0)
        if (k + 1) % FULL_EVERY == 0:
            ref = d["pfull"][(k + 1) // FULL_EVERY - 1]
            assert np.all(np.abs(fs["P"] - ref) <= 1e-10 * np.outer(sd, sd)), k
        np.testing.assert_allclose(obs, d["obs"][k], rtol=1e-6, atol=1e-6)
        assert reward == pytest.approx(d["reward"][k], rel=1e-9, abs=1e-12)
        assert float(env._views.nis[0]) == pytest.approx(d["nis"][k], rel=1e-9, abs=1e-12,
                                                         nan_ok=True)
    assert len(d["n"]) == 200
    if name == "faulty":  # rejected samples occur, so the gate decisions are tested
        assert (d["scode"] == S_REJECTED).sum() > 0
