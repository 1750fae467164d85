"""SensorSuite: multi-rate clock, interpolation, noise statistics, faults, determinism."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from kambara_env.sensors import SensorSuite
from kambara_env.sensors._kernels import hermite_kernel
from kambara_env.vehicle.dynamics import (
    PSI,
    Z,
    derivative_kernel,
    integrate_nodes_kernel,
    rk4_kernel,
)
from kambara_env.vehicle.params import VehicleParams

C = VehicleParams().kernel_constants()
DT = 0.05
ROOT = Path(__file__).resolve().parents[1]


def thrust_at(i):
    return np.array([1.0, 3.0, 1.0, 1.0, 1.0]) if i < 40 else np.array([4.0, 1.0, 0, 0, 0.5])


def trajectory(n, k=2, s0=None):
    """(t0, nodes, derivs, thrust) per control step from the compiled RK4 with k substeps."""
    s = np.zeros(12) if s0 is None else np.array(s0, float)
    s[Z] = max(s[Z], 1.0)
    work = np.empty((5, 12))
    for i in range(n):
        u = thrust_at(i)
        nodes, derivs = np.empty((k + 1, 12)), np.empty((k + 1, 12))
        integrate_nodes_kernel(s, u, C, DT / k, nodes, derivs, work)
        yield i * DT, nodes, derivs, u


def fine_state(t, h=1e-4):
    """Independent reference: RK4 with a small fixed step up to exactly t."""
    s = np.zeros(12)
    s[Z] = 1.0
    work = np.empty((5, 12))
    i = 0
    while i * DT < t - 1e-12:
        u = thrust_at(i)
        t_end = min((i + 1) * DT, t)
        n = max(1, round((t_end - i * DT) / h))
        for _ in range(n):
            rk4_kernel(s, u, C, (t_end - i * DT) / n, work)
        i += 1
    return s


def run(suite, n, seed=0, k=2):
    rng = np.random.default_rng(seed)
    out = []
    for t0, nodes, derivs, u in trajectory(n, k):
        out += suite.step(t0, DT, nodes, derivs, u, rng)
    return out


def test_hermite_interpolation_matches_fine_integration():
    gen = trajectory(60)
    s, d = np.empty(12), np.empty(12)
    worst_h, worst_lin = 0.0, 0.0
    for t0, nodes, derivs, _ in gen:
        if t0 < 1.8:
            continue
        for frac in (0.1, 0.3, 0.45, 0.77, 0.93):
            t = t0 + frac * DT
            hermite_kernel(t, t0, DT / 2, nodes, derivs, s, d)
            ref = fine_state(t)
            j = int(frac * 2)
            x = frac * 2 - j
            lin = (1 - x) * nodes[j] + x * nodes[j + 1]
            worst_h = max(worst_h, np.max(np.abs(s - ref)))
            worst_lin = max(worst_lin, np.max(np.abs(lin - ref)))
    assert worst_h < 1e-6
    assert worst_h < 0.01 * worst_lin


def test_ideal_samples_equal_truth_within_quantisation():
    suite = SensorSuite("ideal")
    out = run(suite, 50)
    assert len(out) == 50 * (10 + 5 + 1)
    for o in out[::7]:
        s = fine_state(o.t)
        d = np.empty(12)
        k = int(round(o.t / DT - 0.5)) if o.t % DT else int(round(o.t / DT))
        derivative_kernel(s, thrust_at(min(k, 49)), C, d)
        sen = suite[o.sensor]
        true, ok = sen.true_reading(s, d, thrust_at(min(k, 49)))
        assert o.valid and ok
        tol = sen.resolution / 2 + 1e-5
        assert np.all(np.abs(sen._diff(o.value, true)) <= tol), (o, true)


@pytest.mark.parametrize("accumulate", [False, True])
def test_sample_counts_per_step_have_no_drift_over_10000_steps(accumulate):
    suite = SensorSuite({"sensors": {
        "depth": {"type": "depth", "rate_hz": 200},
        "acc": {"type": "accelerometer", "rate_hz": 100},
        "tcm": {"type": "tcm2", "rate_hz": 30},
        "odd": {"type": "dvl", "rate_hz": 7.3},
    }}, source="counts")
    nodes, derivs = np.zeros((3, 12)), np.zeros((3, 12))
    nodes[:, Z] = 1.0
    rng = np.random.default_rng(0)
    idx = {n: i for i, n in enumerate(suite.names)}
    per_step = {n: [] for n in suite.names}
    t0 = 0.0
    n_steps = 10000
    for i in range(n_steps):
        t = t0 if accumulate else i * DT
        n = suite.step_arrays(t, DT, nodes, derivs, np.zeros(5), rng)
        sensors = suite.out_sensor[:n]
        for name in suite.names:
            per_step[name].append(int(np.sum(sensors == idx[name])))
        t0 += DT
    assert set(per_step["depth"]) == {10} and set(per_step["acc"]) == {5}
    assert set(per_step["tcm"]) == {1, 2} and sum(per_step["tcm"]) == 15000
    assert sum(per_step["odd"]) == math.ceil(n_steps * DT * 7.3)
    assert suite.counters["depth"]["samples"] == 200 * n_steps * DT


def test_sample_times_are_on_the_integer_tick_grid_inside_the_step():
    suite = SensorSuite("thesis")
    rng = np.random.default_rng(1)
    for t0, nodes, derivs, u in trajectory(30):
        n = suite.step_arrays(t0, DT, nodes, derivs, u, rng)
        t = suite.out_t[:n]
        assert np.all(t >= t0 - 1e-9) and np.all(t < t0 + DT - 1e-9)
        assert np.all(np.diff(t) >= 0)
        for i, sen in enumerate(suite.sensors):
            ticks = t[suite.out_sensor[:n] == i] * sen.rate_hz
            np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)


def noise_suite(noise_deg, extra=None, noise_scale=1.0):
    cfg = {"type": "dgs3", "noise_std_deg": noise_deg, "resolution_deg": 0.0,
           "bias_walk_deg": 0.0, "rate_hz": 20}
    cfg.update(extra or {})
    return SensorSuite({"noise_scale": noise_scale, "sensors": {"s": cfg}}, source="noise")


def collect(suite, n_steps, state=None, seed=0, thrust=None):
    nodes, derivs = np.zeros((3, 12)), np.zeros((3, 12))
    if state is not None:
        nodes[:] = state
    rng = np.random.default_rng(seed)
    u = np.zeros(5) if thrust is None else thrust
    vals, valid, times = [], [], []
    for i in range(n_steps):
        n = suite.step_arrays(i * DT, DT, nodes, derivs, u, rng)
        vals.append(suite.out_value[:n].copy())
        valid.append(suite.out_valid[:n].copy())
        times.append(suite.out_t[:n].copy())
    return np.concatenate(vals), np.concatenate(valid), np.concatenate(times)


@pytest.mark.parametrize("noise_scale", [1.0, 2.5])
def test_empirical_noise_variance_matches_config_chi_square(noise_scale):
    sigma = np.radians([0.15, 0.16, 0.27]) * noise_scale
    vals, _, _ = collect(noise_suite([0.15, 0.16, 0.27], noise_scale=noise_scale), 4000)
    n = len(vals)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1)
    for j in range(3):
        stat = (n - 1) * np.var(vals[:, j], ddof=1) / sigma[j] ** 2
        assert lo < stat < hi, (j, stat, lo, hi)


def test_depth_noise_variance_includes_quantisation():
    suite = SensorSuite({"sensors": {"d": {"type": "depth", "noise_std": 0.004,
                                           "bias_walk": 0.0}}}, source="q")
    state = np.zeros(12)
    state[Z] = 1.3
    vals, _, _ = collect(suite, 1000, state)
    var = np.var(vals[:, 0], ddof=1)
    expected = suite["d"].R[0, 0]
    n = len(vals)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1)
    assert lo * expected < var < hi * expected


def test_dropouts_occur_at_the_configured_rate():
    p = 0.1
    suite = noise_suite(0.0, {"dropout_prob": p})
    vals, valid, _ = collect(suite, 10000)
    n, k = len(valid), int(np.sum(~valid))
    lo, hi = stats.binom.ppf([0.0005, 0.9995], n, p)
    assert lo <= k <= hi
    assert suite.counters["s"]["dropouts"] == k
    assert np.all(np.isnan(vals[~valid, :3])) and not np.any(np.isnan(vals[valid, :3]))


def test_spikes_rate_and_magnitude():
    suite = noise_suite(0.0, {"spike_prob": 0.05, "spike_magnitude_deg": 3.0})
    vals, _, _ = collect(suite, 4000)
    spiked = np.any(np.abs(vals[:, :3]) > 1e-12, axis=1)
    n, k = len(vals), int(spiked.sum())
    lo, hi = stats.binom.ppf([0.0005, 0.9995], n, 0.05)
    assert lo <= k <= hi and suite.counters["s"]["spikes"] == k
    np.testing.assert_allclose(np.abs(vals[spiked, :3]), math.radians(3.0), atol=1e-12)


def test_stuck_and_bias_step_faults():
    state = np.zeros(12)
    state[PSI] = 0.3
    stuck_last = noise_suite(0.3, {"stuck_time_s": 1.0})
    vals, _, t = collect(stuck_last, 60, state)
    after = vals[t >= 1.0, :3]
    assert np.all(after == vals[t < 1.0, :3][-1]) and len(np.unique(vals[t < 1.0, 2])) > 5
    stuck_val = noise_suite(0.3, {"stuck_time_s": 1.0, "stuck_value_deg": [1.0, 2.0, 3.0]})
    vals, _, t = collect(stuck_val, 60, state)
    np.testing.assert_allclose(vals[t >= 1.0, :3], np.tile(np.radians([1, 2, 3]), (40, 1)))
    step = noise_suite(0.0, {"bias_step_time_s": 1.0, "bias_step_deg": 0.5})
    vals, _, t = collect(step, 60, state)
    np.testing.assert_allclose(vals[t < 1.0, 2], 0.3, atol=1e-12)
    np.testing.assert_allclose(vals[t >= 1.0, 2], 0.3 + math.radians(0.5), atol=1e-12)


def test_dgs3_drift_is_bounded_and_moves():
    suite = SensorSuite({"sensors": {"s": {"type": "dgs3", "noise_std_deg": 0.0,
                                           "resolution_deg": 0.0, "bias_walk_deg": 0.05}}},
                        source="drift")
    vals, _, _ = collect(suite, 20000)
    assert np.max(np.abs(vals[:, :3])) <= math.radians(0.8) + 1e-15
    assert np.max(np.abs(vals[:, :3])) > math.radians(0.3)


def test_latency_delivers_the_earlier_measurement():
    suite = SensorSuite({"sensors": {"u": {"type": "usbl", "noise_std": 0.0, "resolution": 0.0,
                                           "spike_prob": 0.0, "latency_s": 0.5}}}, "lat")
    state = np.zeros(12)
    rng = np.random.default_rng(0)
    got = []
    for i in range(100):
        nodes, derivs = np.zeros((3, 12)), np.zeros((3, 12))
        for j in range(3):
            t = i * DT + j * DT / 2
            nodes[j, 0], nodes[j, 1] = 0.2 * t, 0.2  # x = 0.2 t
            derivs[j, 0] = 0.2
        got += suite.step(i * DT, DT, nodes, derivs, np.zeros(5), rng)
    assert [o.t for o in got] == [0.5, 1.5, 2.5, 3.5, 4.5]
    for o in got:
        assert o.value[0] == pytest.approx(0.2 * (o.t - 0.5), abs=1e-12)
    del state


def test_seeded_determinism_bit_for_bit():
    def sample_bytes(seed):
        suite = SensorSuite("positioning")
        out = run(suite, 120, seed)
        return b"".join(np.float64(o.t).tobytes() + o.value.tobytes() + bytes([o.valid])
                        for o in out)

    a, b, c = sample_bytes(42), sample_bytes(42), sample_bytes(43)
    assert a == b
    assert a != c


def test_reset_clears_counters_and_restarts_the_clock():
    suite = SensorSuite("thesis")
    run(suite, 10)
    assert suite.counters["depth"]["samples"] == 100
    suite.reset()
    assert all(v == 0 for c in suite.counters.values() for v in c.values())
    out = run(suite, 1)
    assert out[0].t == 0.0


def test_named_configs_load_from_the_top_level_configs():
    # one source of truth: the names resolve to the checkout's configs/sensors (the wheel
    # carries the same files; tests/test_packaging.py checks the installed side)
    for name in ("thesis", "ideal", "motionpak", "positioning"):
        suite = SensorSuite(name)
        assert len(suite) >= 3
        repo = ROOT / "configs" / "sensors" / f"{name}.yaml"
        assert Path(suite.source).resolve() == repo.resolve()
        assert SensorSuite.from_yaml(repo).names == suite.names
    assert SensorSuite("positioning").names == ("depth", "accelerometer", "compass", "dvl",
                                                "usbl")
    assert "motionpak" in SensorSuite("motionpak").names
    assert SensorSuite("thesis").names == ("depth", "accelerometer", "compass")


def test_record_and_array_api_agree():
    a, b = SensorSuite("motionpak"), SensorSuite("motionpak")
    ra, rb = np.random.default_rng(4), np.random.default_rng(4)
    for t0, nodes, derivs, u in trajectory(20):
        recs = a.step(t0, DT, nodes, derivs, u, ra)
        n = b.step_arrays(t0, DT, nodes, derivs, u, rb)
        assert n == len(recs)
        for r, rec in enumerate(recs):
            assert rec.sensor == b.names[b.out_sensor[r]] and rec.t == b.out_t[r]
            np.testing.assert_array_equal(rec.value, b.out_value[r, : len(rec.value)])
