"""The compiled fusion step (kambara_env.fusion.compiled) equals the Python predict/update path."""

import copy
import pickle

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.compiled import FLAG_JOSEPH, time_grid
from tests.data.suites import FAULTY_POSITIONING as FAULTY_ALL

FAULTY_ACCEL = {"include": "thesis", "sensors": {"accelerometer": {
    "dropout_prob": 0.2, "spike_prob": 0.1, "spike_magnitude": 3.0}}}
DGS3 = {"include": "thesis", "sensors": {"compass": {"enabled": False},
                                         "gyrocompass": {"type": "dgs3", "rate_hz": 20}}}


def rollout(sensors, compiled, steps, seed=0, poison=None, **kwargs):
    """Seeded random-action rollout (reset on done); per-step estimate and bookkeeping."""
    env = KambaraEnv(sensors=sensors, **kwargs)
    env.estimator.use_compiled = compiled
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    rows = []
    for k in range(steps):
        if poison is not None and k in poison:
            poison[k](env.estimator.filter)
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1.2, 1.2, 5).astype(np.float32))
        f = env.estimator.filter
        rows.append(dict(x=f.x.copy(), P=f.P.copy(), obs=obs, reward=reward, info=info,
                         n_steps=f.n_steps, n_gated=f.n_gated, n_resets=f.n_resets,
                         resets=list(f.resets), n_updates=env.estimator.n_updates,
                         nis_attr=f.nis))
        if terminated or truncated:
            env.reset()
    return env, rows


def assert_same(a, b):
    assert len(a) == len(b)
    for k, (ra, rb) in enumerate(zip(a, b)):
        np.testing.assert_allclose(ra["x"], rb["x"], rtol=0, atol=1e-10, err_msg=f"step {k}")
        np.testing.assert_allclose(ra["P"], rb["P"], rtol=0, atol=1e-10, err_msg=f"step {k}")
        for key in ("n_steps", "n_gated", "n_resets", "resets", "n_updates"):
            assert ra[key] == rb[key], (k, key)
        ia, ib = ra["info"], rb["info"]
        assert ia.keys() == ib.keys()
        assert ia["counters"] == ib["counters"], k
        assert ia["nis_dof"] == ib["nis_dof"], k
        if ia["nis_dof"]:
            assert ia["nis"] == pytest.approx(ib["nis"], rel=1e-9, abs=1e-10), k
        else:
            assert np.isnan(ia["nis"]) and np.isnan(ib["nis"])
        np.testing.assert_allclose(ra["nis_attr"], rb["nis_attr"], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(ia["estimate_std"], ib["estimate_std"], atol=1e-10)
        np.testing.assert_array_equal(ia["state"], ib["state"])
        np.testing.assert_allclose(ra["obs"], rb["obs"], atol=1e-5)
        assert ra["reward"] == rb["reward"]


@pytest.mark.parametrize("sensors, steps", [
    ("thesis", 1200), ("ideal", 800), ("motionpak", 800), ("positioning", 1200),
    (DGS3, 600),
])
def test_compiled_equals_python(sensors, steps):
    env_c, a = rollout(sensors, True, steps, seed=3)
    env_p, b = rollout(sensors, False, steps, seed=3)
    assert env_c.estimator._fusion[1] is not None  # the compiled path ran
    assert "_fusion" not in env_p.estimator.__dict__
    assert_same(a, b)
    assert sum(r["info"]["counters"]["sensor_samples"] for r in a) > 0


@pytest.mark.parametrize("sensors", [FAULTY_ACCEL, FAULTY_ALL])
def test_faults_gating_and_dropouts(sensors):
    env_c, a = rollout(sensors, True, 1000, seed=5)
    env_p, b = rollout(sensors, False, 1000, seed=5)
    assert_same(a, b)
    c = a[-1]["info"]["counters"]
    assert a[-1]["n_gated"] > 0 and c["dropouts"] > 0 and c["spikes"] > 0


def _nan_P(f):
    f.P[0, 0] = np.nan


def _nan_x(f):
    f.x[1] = np.nan


def _not_psd(f):
    f.P[2, 2] = -1.0


LATE = {"include": "thesis", "sensors": {name: {"latency_s": 0.0025} for name in
                                          ("depth", "accelerometer", "compass")}}


@pytest.mark.parametrize("sensors, kind", [("thesis", "update"), (LATE, "predict")])
def test_divergence_resets_match(sensors, kind):
    # thesis: a sample at the step's start, so the poisoned P fails in an update;
    # LATE: every sample after the start, so it fails in a predict
    poison = {100: _nan_P, 250: _nan_x, 400: _not_psd}
    env_c, a = rollout(sensors, True, 500, seed=7, poison=dict(poison))
    env_p, b = rollout(sensors, False, 500, seed=7, poison=dict(poison))
    assert_same(a, b)
    # each episode has a new filter: count the resets step by step
    events = [e for prev, row in zip([{"resets": []}] + a, a) if row["resets"] != prev["resets"]
              for e in row["resets"][len(prev["resets"]):]]
    assert len(events) >= 3 and {e.step for e in events} == {kind}
    assert sum(r["info"]["counters"]["divergence_resets"] > 0 for r in a) > 0


def test_sensors_observation_hold():
    _, a = rollout("positioning", True, 400, seed=2, observation="sensors")
    _, b = rollout("positioning", False, 400, seed=2, observation="sensors")
    assert_same(a, b)
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra["obs"], rb["obs"])


def test_commensurate_odd_rate_uses_a_fine_grid():
    cfg = {"include": "thesis", "sensors": {"compass": {"rate_hz": 7.3}}}
    env_c, a = rollout(cfg, True, 300, seed=1)
    _, b = rollout(cfg, False, 300, seed=1)
    fusion = env_c.estimator._fusion[1]
    # gcd(1/7.3, 1/200, 1/100, 1/20) = 1/14600
    assert fusion is not None and fusion.delta == pytest.approx(1 / 14600)
    assert_same(a, b)


def test_off_grid_rate_falls_back_to_python():
    cfg = {"include": "thesis", "sensors": {"compass": {"rate_hz": 17.77}}}
    env_c, a = rollout(cfg, True, 200, seed=1)
    _, b = rollout(cfg, False, 200, seed=1)
    assert env_c.estimator._fusion[1] is None
    assert_same(a, b)


def test_other_estimators_keep_the_python_path():
    """The complementary filter runs in Python; the ekf's step runs its own compiled
    fusion (kambara_env.fusion.nonlinear), not the kf's tables."""
    from kambara_env.fusion.nonlinear import NonlinearFusion

    env = KambaraEnv(estimator="complementary")
    env.reset(seed=0)
    env.step(np.zeros(5, np.float32))
    assert "_fusion" not in env.estimator.__dict__
    env = KambaraEnv(estimator="ekf")
    env.reset(seed=0)
    env.step(np.zeros(5, np.float32))
    assert isinstance(env.estimator.__dict__["_fusion"][1], NonlinearFusion)


def test_time_grid():
    assert time_grid([1 / 200, 1 / 100, 1 / 20], 0.05) == (pytest.approx(0.005), 10)
    delta, k = time_grid([1 / 200, 1 / 100, 1 / 20, 1 / 5, 1.0], 0.05, [0, 0, 0, 0, 0.5])
    assert delta == pytest.approx(0.005) and k == 10 + 100
    assert time_grid([1 / 200, 1 / np.pi], 0.05) is None
    assert time_grid([1 / 200], 0.0) is None


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))])
def test_copied_env_steps_like_the_original(clone):
    env = KambaraEnv()
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (60, 5)).astype(np.float32)
    for act in actions[:20]:
        env.step(act)
    twin = clone(env)
    for act in actions[20:]:
        o1, *_, i1 = env.step(act)
        o2, *_, i2 = twin.step(act)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(i1["estimate"], i2["estimate"])
        assert i1["counters"] == i2["counters"]
    assert twin.estimator._fusion[1] is not None


def test_regrown_buffers_keep_the_tables():
    env = KambaraEnv(sensors="positioning")
    env.reset(seed=9)
    env.step(np.zeros(5, np.float32))
    fusion = env.estimator._fusion[1]
    cap = fusion.cap
    fusion.grow(4 * cap)
    assert fusion.cap == 4 * cap
    assert fusion.state["flags"][0, FLAG_JOSEPH] == 1  # the filter's Joseph form is kept
    ref = KambaraEnv(sensors="positioning")
    ref.estimator.use_compiled = False
    ref.reset(seed=9)
    ref.step(np.zeros(5, np.float32))
    rng = np.random.default_rng(1)
    for _ in range(100):
        act = rng.uniform(-1, 1, 5).astype(np.float32)
        _, _, te1, _, i1 = env.step(act)
        _, _, te2, _, i2 = ref.step(act)
        np.testing.assert_allclose(i1["estimate"], i2["estimate"], atol=1e-10)
        np.testing.assert_allclose(i1["estimate_std"], i2["estimate_std"], atol=1e-10)
        assert i1["counters"] == i2["counters"] and te1 == te2
        if te1:
            break


def test_info_counters_read_from_the_raw_suite_counters():
    env = KambaraEnv(sensors=FAULTY_ALL)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
        c = env.suite.counters
        assert info["counters"]["dropouts"] == sum(v["dropouts"] for v in c.values())
        assert info["counters"]["spikes"] == sum(v["spikes"] for v in c.values())
        assert info["counters"]["invalid_compass"] == sum(
            v["invalid"] for name, v in c.items() if env.suite[name].TYPE == "tcm2")
        assert all(type(v) is int for v in info["counters"].values())
        if terminated or truncated:
            env.reset()
    assert info["counters"]["dropouts"] > 0
