"""The health monitor (kambara_env.fusion.health): the window test against a hand-computed
chi-square window on fixed NIS values, isolation on the compiled and the Python paths,
and the info contract."""

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv
from kambara_env.fusion.health import (
    S_FUSED,
    S_NONE,
    S_REJECTED,
    SENSOR_KEYS,
    HealthMonitor,
    HealthSettings,
)
from kambara_env.fusion.health_settings import design_dropout, silence_periods
from kambara_env.sensors._kernels import L_DROP_P, L_DROP_T0, L_DROP_T1, N_LVL

DT = 0.05


def _lvl(dropout: float, window=(0.0, math.inf)) -> np.ndarray:
    """A sensor's level row with only its dropout probability and window set."""
    lvl = np.zeros(N_LVL)
    lvl[L_DROP_P], (lvl[L_DROP_T0], lvl[L_DROP_T1]) = dropout, window
    return lvl


def _monitor(dropout_b: float = 0.0, **kw):
    suite = SimpleNamespace(sensors=[SimpleNamespace(name="a", dim=1, rate_hz=40.0),
                                     SimpleNamespace(name="b", dim=3, rate_hz=20.0,
                                                     lvl=_lvl(dropout_b))])
    settings = HealthSettings(**{"window_s": 0.2, "false_alarm": 0.01, "settle_s": 0.0,
                                 "max_frozen_s": None, **kw})
    return HealthMonitor(settings, suite, DT, 0.99)


def _feed(mon, samples, P=None):
    """One step: samples = [(sensor, nis, fused)], values all distinct."""
    n = len(samples)
    idx = np.array([s for s, _, _ in samples], np.int32)
    nis = np.array([v for _, v, _ in samples], float)
    code = np.array([S_FUSED if f else S_REJECTED for _, _, f in samples], np.int64)
    values = np.random.default_rng(len(samples)).standard_normal((max(n, 1), 6))
    mon.step(n, idx, values, nis, code, 0, np.eye(12) if P is None else P)
    return mon.info()


def test_window_test_matches_a_hand_computed_chi_square_window():
    mon = _monitor()
    rng = np.random.default_rng(7)
    gate1 = stats.chi2.ppf(0.99, 1)
    history = []  # per step: list of NIS of sensor a
    for k in range(12):
        scale = 12.0 if 5 <= k <= 6 else 1.0  # two inconsistent steps
        vals = (scale * rng.chisquare(1, size=2)).tolist()
        history.append(vals)
        info = _feed(mon, [(0, v, v <= gate1) for v in vals] + [(1, 3.0, True)])
        a = info["sensors"]["a"]
        window = [v for step in history[-4:] for v in step]  # K = 0.2 / 0.05 = 4 steps
        s, dof = sum(window), len(window)
        p = stats.chi2.sf(s, dof)
        assert a["nis_window"] == pytest.approx(s, rel=1e-12)
        assert a["window_dof"] == dof
        assert a["p_value"] == pytest.approx(p, rel=1e-9)
        # the flag's test leaves out the window's largest sample (one outlier is no fault)
        assert a["fault"] == (stats.chi2.sf(s - max(window), dof - 1) < 0.01)
        run = 0
        for v in [v for step in history for v in step]:
            run = run + 1 if v > gate1 else 0
        assert a["consecutive_rejections"] == run
        assert a["accepted"] + a["rejected"] == 2 * (k + 1)
        assert a["isolated"] == (run >= 25)
    assert info["sensors"]["b"]["window_dof"] == 12 and not info["sensors"]["b"]["fault"]


def test_flags_isolation_readmission_and_transitions():
    mon = _monitor(max_rejections=3)
    states = []
    for k in range(14):
        bad = 2 <= k <= 4
        info = _feed(mon, [(0, 400.0 if bad else 0.5, not bad), (1, 2.0, True)])
        a = info["sensors"]["a"]
        states.append((a["fault"], a["isolated"]))
    # bad samples in steps 2-4: the window (4 steps) without its largest sample fails
    # while it holds two bad ones (steps 3-6); the run of gate failures reaches 3 at step
    # 4 (isolated); the first good sample (step 5) ends the run, but the window (steps
    # 2-5: 400 + 400 + 0.5 without the largest, 3 dof) still fails, and so does steps
    # 3-6's (400.5 + 0.5): re-admitted at step 7 (0.5 * 3 on 3 dof passes), with the flag
    assert [f for f, _ in states] == [False, False, False, True, True, True, True, False,
                                      False, False, False, False, False, False]
    assert [i for _, i in states] == [False, False, False, False, True, True, True, False,
                                      False, False, False, False, False, False]
    assert info["sensors"]["a"]["transitions"] == 4  # fault and isolated, on and off
    assert np.array_equal(mon.isolated, [0, 0])


def test_readmission_needs_the_window_to_pass_not_one_sample():
    """A bias the isolated sensor keeps: the filter's P grows, its samples' NIS falls
    under the per-sample gate (5.0 < chi2.ppf(0.99, 1) = 6.63), but the window without
    its largest sample (3 x 5.0 = 15 on 3 dof) stays above chi2.isf(0.01, 3) = 11.34:
    it stays isolated (one passing sample used to re-admit it, and fused, the bias was
    absorbed). Samples at NIS 2.0 (the fault is over) re-admit it at the first step
    whose window passes: 5 + 5 + 2 (= 12) fails, 5 + 2 + 2 (= 9) passes."""
    gate, hi = stats.chi2.ppf(0.99, 1), stats.chi2.isf(0.01, 3)
    assert 5.0 < gate and 15.0 > hi and 12.0 > hi and 9.0 < hi
    mon = _monitor(max_rejections=3)
    nis = [400.0] * 4 + [5.0] * 6 + [2.0] * 4
    iso = []
    for v in nis:
        info = _feed(mon, [(0, v, v <= gate), (1, 3.0, True)])
        iso.append(info["sensors"]["a"]["isolated"])
    # run of 3 at step 2; NIS 5.0 from step 4 on, 2.0 from step 10: window 8-11 passes
    assert iso == [False, False] + [True] * 9 + [False] * 3
    assert info["sensors"]["a"]["consecutive_rejections"] == 0


def test_one_outlier_in_the_window_is_not_a_fault():
    mon = _monitor()
    flags = []
    for k in range(8):
        info = _feed(mon, [(0, 900.0 if k == 2 else 0.7, k != 2), (1, 2.5, True)])
        flags.append(info["sensors"]["a"]["fault"])
        assert info["sensors"]["a"]["p_value"] < 0.01 or not 2 <= k <= 5  # window shows it
    assert not any(flags)


def test_outliers_flag_but_do_not_isolate():
    """Samples the gate rejects now and then (spikes) flag the sensor; no run of them,
    so it keeps being fused."""
    mon = _monitor()
    for _ in range(6):
        info = _feed(mon, [(0, 900.0, False), (0, 0.7, True), (1, 2.5, True)])
    a = info["sensors"]["a"]
    assert a["fault"] and not a["isolated"]
    assert info["fault"] and not info["filter"]["diverged"]


def test_filter_level_reasons():
    mon = _monitor(max_rejections=1)
    info = _feed(mon, [(0, 900.0, False), (1, 900.0, False)])
    assert info["filter"]["diverged"]
    assert info["filter"]["reason"] == "every sensor is flagged"
    P = np.eye(12)
    P[4, 4] = np.nan
    mon = _monitor()
    info = _feed(mon, [(0, 0.5, True), (1, 2.0, True)], P)
    assert info["filter"]["reason"] == "covariance has a non-finite or negative diagonal"
    assert info["fault"] and not any(s["fault"] for s in info["sensors"].values())


def test_filter_window_without_its_largest_sample():
    # a: NIS 2.5 a step (dim 1), b: 7.0 a step (dim 3), window 4 steps. Each sensor's
    # window without its largest sample passes its 1 % test, the two summed (without the
    # largest sample of all) fail theirs: the filter-level reason, no sensor flagged.
    mon = _monitor()
    for _ in range(4):
        info = _feed(mon, [(0, 2.5, True), (1, 7.0, True)])
    assert stats.chi2.sf(3 * 2.5, 3) > 0.01 and stats.chi2.sf(3 * 7.0, 9) > 0.01
    assert stats.chi2.sf(4 * 2.5 + 3 * 7.0, 4 + 12 - 3) < 0.01
    assert not any(d["fault"] for d in info["sensors"].values())
    assert info["filter"]["reason"] == ("window NIS of the fused sensors above its "
                                        "chi-square quantile")


def test_frozen_output_flags_after_max_frozen_s():
    mon = _monitor(max_frozen_s=0.5)  # sensor a at 40 Hz: 20 equal samples
    idx = np.zeros(2, np.int32)
    values = np.zeros((2, 6))
    code = np.full(2, S_FUSED, np.int64)
    flags = []
    for _ in range(12):
        mon.step(2, idx, values, np.array([0.5, 0.5]), code, 0, np.eye(12))
        flags.append(mon.info()["sensors"]["a"]["fault"])
    # 2 samples a step: the 21st sample (step 11) is the 20th equal to its predecessor
    assert flags == [False] * 10 + [True, True]


@pytest.mark.parametrize("dropout, cap, steps", [
    (0.2, 3.0, 3),   # 0.2^3 = 0.008 <= 0.01 < 0.2^2: m = 3, 3.5 periods, capped at 3
    (0.0, 3.0, 2),   # never drops: m = 1, 1.5 periods (2 steps of one period each)
    (0.5, 10.0, 8),  # 0.5^7 = 0.0078 <= 0.01 < 0.5^6: m = 7, 7.5 periods -> 8 steps
])
def test_silence_limit_from_the_design_dropout_rate(dropout, cap, steps):
    """Sensor b at 20 Hz (one sample a step, dt 0.05 s) falls silent from step 2: it is
    flagged at the step where its silence reaches the limit (false_alarm 0.01)."""
    mon = _monitor(dropout_b=dropout, max_silent_periods=cap)
    assert silence_periods(mon.settings, dropout) == min(cap, {0.2: 3, 0.0: 1, 0.5: 7}[
        dropout] + 0.5)
    flags = []
    for k in range(12):
        info = _feed(mon, [(0, 0.5, True)] + ([] if k >= 2 else [(1, 3.0, True)]))
        flags.append(info["sensors"]["b"]["fault"])
    # after step k >= 2 the silence is k - 1 steps
    assert flags == [k - 1 >= steps for k in range(12)]


def test_design_dropout_ignores_a_windowed_dropout():
    """A dropout with a window (a burst: an injected fault) is not the sensor's null."""
    assert design_dropout(SimpleNamespace(lvl=_lvl(0.1))) == 0.1
    assert design_dropout(SimpleNamespace(lvl=_lvl(1.0, (15.0, 20.0)))) == 0.0
    assert design_dropout(SimpleNamespace(name="no levels")) == 0.0


def test_a_silent_sensor_is_flagged_after_max_silent_periods():
    # sensor b at 20 Hz with dt 0.05 s: one sample a step, so 3 periods = 3 steps of
    # silence (its design dropout 0.2 would allow 3.5 periods at false_alarm 0.01)
    mon = _monitor(dropout_b=0.2, max_silent_periods=3.0)
    flags = []
    for k in range(10):
        silent = 2 <= k <= 6  # steps 2..6 deliver nothing from b
        info = _feed(mon, [(0, 0.5, True)] + ([] if silent else [(1, 3.0, True)]))
        flags.append(info["sensors"]["b"]["fault"])
        assert not info["sensors"]["a"]["fault"]
    # silent from step 2: 1, 2, 3 steps after steps 2, 3, 4; back at step 7
    assert flags == [False] * 4 + [True] * 3 + [False] * 3
    assert info["sensors"]["b"]["transitions"] == 2 and not info["sensors"]["b"]["isolated"]


def test_settle_and_no_sample_rows():
    mon = _monitor(settle_s=0.1)  # two steps
    for k in range(3):
        info = _feed(mon, [(0, 900.0, False)])
        assert info["sensors"]["a"]["fault"] == (k >= 2)
    mon.reset()
    mon.step(1, np.zeros(1, np.int32), np.zeros((1, 6)), np.array([np.nan]),
             np.array([S_NONE]), 0, np.eye(12))
    assert mon.info()["sensors"]["a"]["accepted"] + mon.info()["sensors"]["a"]["rejected"] == 0


@pytest.mark.parametrize("bad, what", [
    ({"window_s": 0}, "window_s = 0"), ({"false_alarm": 1.5}, "false_alarm = 1.5"),
    ({"max_rejections": 0.5}, "max_rejections = 0.5"), ({"isolate": "yes"}, "isolate"),
    ({"windows": 1}, "unknown key"), ({"max_frozen_s": -1}, "max_frozen_s = -1"),
    ({"max_silent_periods": -2}, "max_silent_periods = -2"),
])
def test_bad_health_settings_name_the_field(bad, what):
    with pytest.raises(ValueError, match=what):
        KambaraEnv(task="DepthHeading", estimator_config={"health": bad})


def _bias_env(estimator="kf", onset=1.0, observation="filtered", **kw):
    kw.setdefault("estimator_config", {"health": {"settle_s": 2.0}})
    sensors = {"sensors": {"depth": {"type": "depth", "rate_hz": 200, "noise_std": 0.002,
                                     "bias_step_time_s": onset, "bias_step": 0.8},
                           "compass": {"type": "tcm2", "rate_hz": 20}}}
    return KambaraEnv(task="DepthHeading", observation=observation, sensors=sensors,
                      estimator=estimator, **kw)


def _run(env, steps, seed=3):
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        info = env.step(np.zeros(5))[4]
        out.append(info)
    return out


def test_compiled_and_python_paths_isolate_alike():
    """A 0.8 m depth bias step from t = 1 s (settle 2 s: flagged at the first settled step):
    both kf paths isolate depth at the same steps, re-admit none, and fuse the same
    samples (the monitor's accepted count is the filter's own update count)."""
    a, b = _bias_env(), _bias_env()
    b.estimator.use_compiled = False
    c = _bias_env(observation="sensors")  # the kf's compiled fusion without the step kernel
    ia, ib, ic = _run(a, 60), _run(b, 60), _run(c, 60)
    assert a._compiled_why is None and c._compiled_why is not None
    for x, z in zip(ia, ic, strict=True):
        assert x["health"] == z["health"]
        np.testing.assert_array_equal(x["estimate"], z["estimate"])
    for k, (x, y) in enumerate(zip(ia, ib, strict=True)):
        assert x["health"] == y["health"] or _close_health(x["health"], y["health"]), k
        np.testing.assert_allclose(x["estimate"], y["estimate"], rtol=1e-9, atol=1e-9)
    d = ia[-1]["health"]["sensors"]["depth"]
    assert d["fault"] and d["isolated"] and d["transitions"] == 2
    assert ia[40]["health"]["sensors"]["depth"]["isolated"]  # settled after 40 steps
    assert not ia[39]["health"]["sensors"]["depth"]["isolated"]
    for env, info in ((a, ia[-1]), (b, ib[-1])):
        fused = sum(s["accepted"] for s in info["health"]["sensors"].values())
        assert fused == env.estimator.n_updates
    # isolated depth samples are not fused: the depth std grows while isolated
    stds = [i["estimate_std"][4] for i in ia[41:]]
    assert all(s2 >= s1 for s1, s2 in zip(stds, stds[1:]))


def _close_health(x, y):
    for name, s in x["sensors"].items():
        t = y["sensors"][name]
        for key in SENSOR_KEYS:
            if isinstance(s[key], float):
                if not (math.isclose(s[key], t[key], rel_tol=1e-7) or
                        (math.isnan(s[key]) and math.isnan(t[key]))):
                    return False
            elif s[key] != t[key]:
                return False
    return x["filter"] == y["filter"] and x["fault"] == y["fault"]


def test_no_false_isolation_fault_free_and_estimate_unchanged():
    """Thesis suite, defaults, 30 s: no sensor isolated, and the estimate is bit for bit
    that of the monitor with isolation off (so, as on main, the monitor only watches)."""
    kw = dict(task="DepthHeading", observation="filtered")
    a = KambaraEnv(**kw)
    b = KambaraEnv(estimator_config={"health": {"isolate": False}}, **kw)
    ia, ib = _run(a, 600, seed=11), _run(b, 600, seed=11)
    for x, y in zip(ia, ib, strict=True):
        assert not any(s["isolated"] for s in x["health"]["sensors"].values())
        np.testing.assert_array_equal(x["estimate"], y["estimate"])
    last = ia[-1]
    assert last["nis_all_dof"] >= last["nis_dof"] > 0
    assert set(last["health"]) == {"sensors", "filter", "fault"}
    for s in last["health"]["sensors"].values():
        assert set(s) == set(SENSOR_KEYS)


@pytest.mark.parametrize("estimator", ["ekf", "complementary", "my_filter:MyFilter"])
def test_python_estimators_flag_and_isolate(estimator):
    """ekf and complementary gate the biased depth samples: the run of rejections
    isolates depth, and its samples are tested but not fused. MyFilter has no gate: it
    follows the bias within a few samples, so there is no run to isolate on, but the
    window NIS flags the fault."""
    sys.path.insert(0, str(Path(__file__).parent / "user_estimators"))
    env = _bias_env(estimator)
    info = _run(env, 45)[-1]
    d = info["health"]["sensors"]["depth"]
    assert d["fault"] and info["health"]["fault"], d
    if estimator.startswith("my_filter"):
        assert d["p_value"] < 1e-5 and not d["isolated"]
        return
    assert d["isolated"], d
    before = d["accepted"]
    info = env.step(np.zeros(5))[4]
    assert info["health"]["sensors"]["depth"]["accepted"] == before  # not fused
    assert info["health"]["sensors"]["depth"]["rejected"] == d["rejected"] + 10


def test_vector_env_health_layout():
    vec = KambaraVectorEnv(num_envs=2, task="DepthHeading")
    vec.reset(seed=0)
    info = vec.step(np.zeros((2, 5)))[4]
    h = info["health"]
    assert info["_health"].tolist() == [True, True]
    assert h["sensors"]["depth"]["fault"].dtype == np.bool_
    assert h["sensors"]["depth"]["accepted"].shape == (2,)
    assert h["filter"]["reason"].dtype == object and h["fault"].shape == (2,)
    single = KambaraEnv(task="DepthHeading")
    single.reset(seed=1)
    one = single.step(np.zeros(5))[4]["health"]
    for key in SENSOR_KEYS:
        got = h["sensors"]["compass"][key][1]
        want = one["sensors"]["compass"][key]
        assert got == want or (isinstance(want, float) and math.isclose(got, want)), key
