"""What the single env's compiled step returns around its kernel (kambara_env.envs.step_info,
kambara_env.envs.bound_step): the info dict against the readable Python path, p-values
against scipy's chi-square, fresh dicts and arrays every step, and the command check
against numpy's cast and check_command's errors."""

import copy
import math

import numpy as np
import pytest
from scipy import stats

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv
from kambara_env.fusion.health import REASON_TEXT, reason_text
from kambara_env.vehicle.thrusters import check_command

FAULTY = {"include": "positioning", "sensors": {
    "accelerometer": {"dropout_prob": 0.1, "spike_prob": 0.05, "spike_magnitude": 2.0},
    "depth": {"dropout_prob": 0.05, "spike_prob": 0.05, "spike_magnitude": 0.5}}}
KW = dict(task="DepthHeading", sensors=FAULTY, observation="filtered",
          estimator_config={"health": {"settle_s": 0.5}})


def _same(a, b, path=""):
    """Same keys in the same order, same types; ints, bools, str equal, floats and
    arrays to the compiled fusion's tolerance against the Python path."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            _same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, tuple):  # a step's or a reset's outputs
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{k}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9, err_msg=path)
    elif isinstance(a, float):
        assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-7,
                                                                  abs_tol=1e-12), path
    else:
        assert a == b, path


def _episode(env, steps, seed=3):
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for _ in range(steps):
        out.append(env.step(rng.uniform(-1.2, 1.2, 5).astype(np.float32)))
        if out[-1][2]:
            break
    return out


def test_compiled_info_equals_the_python_path_incl_health():
    fast, ref = KambaraEnv(**KW), KambaraEnv(**KW)
    ref.estimator.use_compiled = False
    a, b = _episode(fast, 80), _episode(ref, 80)
    assert fast._compiled_why is None and len(a) == len(b) > 40
    flagged = 0
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        _same(x, y, f"step {k}")
        info = x[-1]
        flagged += info["health"]["fault"]
        for s in info["health"]["sensors"].values():  # scipy's chi-square upper tail
            want = stats.chi2.sf(s["nis_window"], s["window_dof"]) if s["window_dof"] else 1.0
            assert s["p_value"] == pytest.approx(want, rel=1e-12, abs=1e-300)
    assert flagged  # the faulty sensors made the monitor say something


def test_two_sided_p_values_against_scipy():
    env = KambaraEnv(task="StationKeeping", estimator_config={"health": {"lower_tail": True}})
    for _, *_, info in _episode(env, 30)[1:]:
        for s in info["health"]["sensors"].values():
            x, d = s["nis_window"], s["window_dof"]
            want = min(1.0, 2 * min(stats.chi2.cdf(x, d), stats.chi2.sf(x, d))) if d else 1.0
            assert s["p_value"] == pytest.approx(want, rel=1e-12, abs=1e-300)


def test_reason_texts_for_every_code():
    for code in range(len(REASON_TEXT)):
        assert REASON_TEXT[code] == reason_text(code)
    assert REASON_TEXT[0] == "" and REASON_TEXT[-1].count("; ") == 3


def _exact(a, b):
    assert type(a) is type(b)
    if isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _exact(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b or (a != a and b != b)  # NaN equals NaN here


def _arrays(d):
    for v in d.values():
        if isinstance(v, dict):
            yield from _arrays(v)
        elif isinstance(v, np.ndarray):
            yield v


@pytest.mark.parametrize("vector", [False, True])
def test_kept_infos_are_not_changed_by_later_steps(vector):
    env = (KambaraVectorEnv(num_envs=2, task="StationKeeping") if vector
           else KambaraEnv(task="StationKeeping"))
    env.reset(seed=1)
    zero = np.zeros((2, 5) if vector else 5)
    kept = [env.step(zero) for _ in range(3)]
    frozen = copy.deepcopy(kept)
    records = [env._rows.rec, env._rows.fstate, env._rows.hstate] if vector else [
        env._rows.rec, env._rows.fstate, env._rows.hstate, env.state]
    for out in kept:
        for arr in [out[0], *_arrays(out[4])]:
            assert not any(np.shares_memory(arr, r) for r in records)
    for _ in range(5):
        env.step(np.ones((2, 5) if vector else 5))
    for out, ref in zip(kept, frozen, strict=True):
        np.testing.assert_array_equal(out[0], ref[0])
        _exact(out[4], ref[4])


@pytest.mark.parametrize("action", [
    np.array([0.1, -0.2, 1.5, -3.0, 0.0], np.float32), np.array([1, 0, -1, 2, 0]),
    np.array([True, False, True, False, True]), [0.5, 0.25, 0, 1, -1], (1, 2, 3, 4, 5),
    np.array([1e308, 1e308, 0, 0, 0]), np.arange(10.0)[::2]])
def test_command_is_numpys_float64_cast(action):
    env = KambaraEnv(task="StationKeeping")
    env.reset(seed=0)
    env.step(np.zeros(5))
    env._views.set_command(action)
    np.testing.assert_array_equal(env._views.cmd[0], np.asarray(action).astype(np.float64))


@pytest.mark.parametrize("action", [
    np.array([0.0, np.nan, 0, 0, 0]), np.array([np.inf, 0, 0, 0, -np.inf], np.float32),
    np.zeros(4), np.zeros((1, 5)), np.zeros(5, complex), ["a"] * 5, [0, 0, 0, 0, None]])
def test_bad_commands_get_check_commands_error(action):
    with pytest.raises(ValueError) as want:
        check_command(action, "action")
    env = KambaraEnv(task="StationKeeping")
    env.reset(seed=0)
    before = env.state.copy()
    with pytest.raises(ValueError) as got:
        env.step(action)
    assert str(got.value) == str(want.value)
    np.testing.assert_array_equal(env.state, before)  # nothing stepped
