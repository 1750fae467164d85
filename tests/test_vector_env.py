"""The compiled KambaraVectorEnv path equals N single envs (and the Python loop) bit for bit."""

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv, quiet_omp_wait
from tests.vector_pairs import paired_steps


def _same_infos(ia, ib, k):
    assert ia.keys() == ib.keys()
    for key in ia:
        if isinstance(ia[key], dict):  # counters, health (and its levels): recursively
            _same_infos(ia[key], ib[key], f"{k} {key}")
        else:
            assert ia[key].dtype == ib[key].dtype, key
            np.testing.assert_array_equal(ia[key], ib[key], err_msg=f"{k} {key}")


@pytest.mark.parametrize("task, sensors, observation", [
    ("StationKeeping", "thesis", "filtered"), ("DepthHeading", "thesis", "filtered"),
    ("Waypoint", "thesis", "filtered"), ("StationKeeping", "ideal", "truth"),
    ("DepthHeading", "ideal", "filtered_uncertainty"), ("Waypoint", "ideal", "filtered"),
])
def test_compiled_equals_python_loop_with_autoresets(task, sensors, observation):
    kw = dict(task=task, sensors=sensors, observation=observation)
    vec = KambaraVectorEnv(num_envs=3, max_episode_steps=70, **kw)
    ref = KambaraVectorEnv(num_envs=3, max_episode_steps=70, compiled=False, **kw)
    assert vec.compiled and not ref.compiled
    oa, ia = vec.reset(seed=4)
    ob, ib = ref.reset(seed=4)
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(1)
    n_done = 0
    for k in range(400):
        a = rng.uniform(-1.2, 1.2, (3, 5)).astype(np.float32)
        ra, rb = vec.step(a), ref.step(a)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        _same_infos(ra[4], rb[4], k)
        n_done += int(np.sum(ra[2] | ra[3]))
        np.testing.assert_array_equal(vec.FX, np.stack([e.estimator.filter.x for e in ref.envs]))
        np.testing.assert_array_equal(vec.FP, np.stack([e.estimator.filter.P for e in ref.envs]))
    assert n_done >= 3  # autoresets happened


def test_compiled_equals_single_envs_seeded():
    n, steps = 4, 150
    vec = KambaraVectorEnv(num_envs=n, task="StationKeeping", sensors="ideal")
    assert vec.compiled
    vec.reset(seed=7)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 5)).astype(np.float32)
    rows = [vec.step(a) for a in actions]
    for i in range(n):
        env = KambaraEnv(task="StationKeeping", sensors="ideal")
        env.reset(seed=7 + i)
        for k, a in enumerate(actions):
            obs, r, te, _, info = env.step(a[i])
            np.testing.assert_array_equal(rows[k][0][i], obs)
            assert rows[k][1][i] == r and rows[k][2][i] == te
            np.testing.assert_array_equal(rows[k][4]["state"][i], info["state"])
            np.testing.assert_array_equal(rows[k][4]["estimate"][i], info["estimate"])
            if te:
                break


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_compiled_nonlinear_filters_equal_the_python_loop(kind):
    # the ekf/ukf run inside the one compiled step too (their records pick the filter)
    kw = dict(task="DepthHeading", sensors="thesis", estimator=kind)
    for k, ra, rb, vec, ref in paired_steps(2, 15, 20, 0.5, **kw):  # one autoreset
        _same_infos(ra[4], rb[4], k)
        np.testing.assert_array_equal(vec.FP, np.stack([e.estimator.filter.P for e in ref.envs]))


def test_fallback_where_the_compiled_path_does_not_apply():
    assert not KambaraVectorEnv(num_envs=2, estimator="complementary").compiled
    assert not KambaraVectorEnv(num_envs=2, observation="sensors").compiled
    with pytest.raises(ValueError, match="compiled vector path does not apply"):
        KambaraVectorEnv(num_envs=2, estimator="complementary", compiled=True)


def test_poisoned_covariance_resets_like_the_single_env():
    # the fusion's fast pass must hand a non-PSD covariance with positive diagonals to
    # the checked path (same reset, same step number)
    def poison(f):
        f.P[0, 1] = f.P[1, 0] = 10.0 * np.sqrt(f.P[0, 0] * f.P[1, 1])

    results = []
    for compiled in (True, False):
        env = KambaraEnv()
        env.estimator.use_compiled = compiled
        env.reset(seed=3)
        for k in range(40):
            if k == 20:
                poison(env.estimator.filter)
            env.step(np.zeros(5, np.float32))
        results.append((env.estimator.filter.x.copy(), list(env.estimator.filter.resets)))
    np.testing.assert_allclose(results[0][0], results[1][0], atol=1e-10)
    assert results[0][1] == results[1][1] and len(results[0][1]) == 1


def test_thread_count_does_not_change_the_results():
    kw = dict(num_envs=5, max_episode_steps=40, task="Waypoint", sensors="thesis")
    one = KambaraVectorEnv(num_threads=1, **kw)
    two = KambaraVectorEnv(num_threads=2, **kw)
    one.reset(seed=11)
    two.reset(seed=11)
    rng = np.random.default_rng(2)
    for k in range(90):  # two autoresets per vehicle
        a = rng.uniform(-1, 1, (5, 5)).astype(np.float32)
        ra, rb = one.step(a), two.step(a)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        _same_infos(ra[4], rb[4], k)
    np.testing.assert_array_equal(one.FP, two.FP)


def test_num_threads_is_checked():
    with pytest.raises(ValueError, match="num_threads = 0"):
        KambaraVectorEnv(num_envs=2, num_threads=0)


def test_the_passive_omp_wait_is_asked_only_before_the_pool_starts_and_if_unset():
    env = {}
    assert quiet_omp_wait(env, started=False) and env == {"OMP_WAIT_POLICY": "PASSIVE"}
    mine = {"OMP_WAIT_POLICY": "active"}  # the user's own choice stays
    assert not quiet_omp_wait(mine, started=False) and mine == {"OMP_WAIT_POLICY": "active"}
    late = {}  # libgomp has read its environment already: setting it would only mislead
    assert not quiet_omp_wait(late, started=True) and late == {}


def test_sync_brings_the_filter_objects_up_to_date():
    vec = KambaraVectorEnv(num_envs=2, task="StationKeeping", sensors="ideal")
    vec.reset(seed=5)
    actions = np.random.default_rng(3).uniform(-1, 1, (30, 2, 5)).astype(np.float32)
    for a in actions:
        vec.step(a)
    vec.sync()
    for i in range(2):
        env = KambaraEnv(task="StationKeeping", sensors="ideal")
        env.reset(seed=5 + i)
        for a in actions:
            env.step(a[i])
        fa, fb = vec.envs[i].estimator.filter, env.estimator.filter
        assert (fa.n_steps, fa.n_gated, fa.nis) == (fb.n_steps, fb.n_gated, fb.nis)
        assert fa.n_steps >= 30 * 16  # at least one filter step per sample (16 a step)
        assert vec.envs[i].estimator.n_updates == env.estimator.n_updates
        assert vec.envs[i].counters == env.counters and vec.envs[i].t == env.t
