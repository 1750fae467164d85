"""Fault injection with onset and duration, the scenario files and `kambara faults`:
the sensor fault windows against hand-computed sample timelines, thruster failure windows
against the closed-form lag, the per-episode detection/recovery scores against
hand-made flag sequences, scenario validation, and a tiny run whose summary is checked
against the per-episode rows."""

from __future__ import annotations

import csv
import math

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401
from agents.cli import main
from agents.fault_scenarios import ScenarioError, load_scenario, scenario_names
from agents.faults import FAULT_METRICS, episode_fault_metrics
from kambara_env.sensors import SensorSuite
from kambara_env.vehicle.thrusters import Thrusters

DT = 0.05
PSI0 = 0.3


def _dgs3(extra):
    cfg = {"type": "dgs3", "noise_std_deg": 0.0, "resolution_deg": 0.0, "bias_walk_deg": 0.0,
           "rate_hz": 20, **extra}
    return SensorSuite({"sensors": {"s": cfg}}, source="windows")


def _collect(suite, n_steps):
    nodes, derivs = np.zeros((3, 12)), np.zeros((3, 12))
    nodes[:, 10] = PSI0
    rng = np.random.default_rng(0)
    vals, valid = [], []
    for i in range(n_steps):
        n = suite.step_arrays(i * DT, DT, nodes, derivs, np.zeros(5), rng)
        vals.append(suite.out_value[:n, :3].copy())
        valid.append(suite.out_valid[:n].copy())
    return np.concatenate(vals), np.concatenate(valid)


def test_sensor_fault_windows_match_the_hand_timeline():
    # 20 Hz: sample n at n / 20 s. Windows [start, end): spikes n = 5..9, bias step
    # 10..19, stuck 20..29, invalid 40..44, dropouts 50..54; 60 samples.
    suite = _dgs3({"spike_prob": 1.0, "spike_magnitude_deg": 2.0, "spike_start_s": 0.25,
                   "spike_end_s": 0.5, "bias_step_time_s": 0.5, "bias_step_end_s": 1.0,
                   "bias_step_deg": [0.0, 0.0, 1.0], "stuck_time_s": 1.0, "stuck_end_s": 1.5,
                   "stuck_value_deg": [4.0, 5.0, 6.0], "invalid_start_s": 2.0,
                   "invalid_end_s": 2.25, "dropout_prob": 1.0, "dropout_start_s": 2.5,
                   "dropout_end_s": 2.75})
    vals, valid = _collect(suite, 60)
    truth = np.array([0.0, 0.0, PSI0])
    n = np.arange(60)
    expect_valid = ~(((n >= 40) & (n < 45)) | ((n >= 50) & (n < 55)))
    np.testing.assert_array_equal(valid, expect_valid)
    assert np.all(np.isnan(vals[~expect_valid]))
    plain = expect_valid & ~((n >= 5) & (n < 30))
    np.testing.assert_allclose(vals[plain], np.tile(truth, (plain.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(np.abs(vals[5:10] - truth), math.radians(2.0), atol=1e-12)
    np.testing.assert_allclose(vals[10:20], np.tile(truth + [0, 0, math.radians(1.0)],
                                                    (10, 1)), atol=1e-12)
    np.testing.assert_allclose(vals[20:30], np.tile(np.radians([4.0, 5.0, 6.0]), (10, 1)),
                               atol=1e-12)
    c = suite.counters["s"]
    assert (c["spikes"], c["stuck"], c["invalid"], c["dropouts"]) == (5, 10, 5, 5)


def test_stuck_window_holds_the_last_good_value_then_lets_go():
    suite = _dgs3({"noise_std_deg": 0.3, "stuck_time_s": 1.0, "stuck_end_s": 2.0})
    vals, _ = _collect(suite, 60)
    np.testing.assert_array_equal(vals[20:40], np.tile(vals[19], (20, 1)))
    assert len(np.unique(vals[40:, 2])) == 20  # noisy again after the window


@pytest.mark.parametrize("extra, key", [
    ({"stuck_end_s": 2.0}, "stuck_end_s"),
    ({"bias_step_time_s": 2.0, "bias_step_end_s": 2.0}, "bias_step_end_s"),
    ({"spike_start_s": 1.0, "spike_end_s": 0.5}, "spike_end_s"),
    ({"invalid_end_s": 1.0}, "invalid_end_s"),
    ({"dropout_start_s": -1.0}, "dropout_start_s"),
])
def test_bad_fault_windows_name_the_key(extra, key):
    with pytest.raises(ValueError, match=f"key '{key}'"):
        _dgs3(extra)


def test_thruster_failure_window_against_the_hand_timeline():
    thr = Thrusters()
    thr.set_failure(0, "dead", onset_s=1.0, duration_s=0.5)
    full = thr.set_command(np.ones(5), t=0.9)[0]
    assert full == thr.forward_max[0]
    for t, want in ((1.0 - 1e-12, 0.0), (1.2, 0.0), (1.5 - 1e-6, 0.0), (1.5, full)):
        assert thr.set_command(np.ones(5), t=t)[0] == want, t
    with pytest.raises(ValueError, match="duration_s"):
        thr.set_failure(0, "dead", onset_s=1.0, duration_s=0.0)


@pytest.mark.parametrize("compiled", [True, False])
def test_thruster_stuck_window_in_the_env_follows_the_lag(compiled):
    # zero commands, T1 stuck at 5 N on the steps starting in [0.5, 1.0): the delivered
    # thrust is 0 before, 5 (1 - exp(-k dt / tau)) inside, then decays with exp(-dt / tau)
    env = gym.make("Kambara-DepthHeading-v0", thruster_failures=[
        {"thruster": 0, "mode": "stuck", "value": 5.0, "onset_s": 0.5, "duration_s": 0.5}])
    u = env.unwrapped
    u.estimator.use_compiled = compiled
    env.reset(seed=1)
    tau = float(u.plant_thrusters.time_constant[0])
    got = [env.step(np.zeros(5))[4]["thrust"][0] for _ in range(30)]
    k = np.arange(1, 31)  # step k ends at k dt
    inside = np.clip(k - 10, 0, 10)
    on = 5.0 * (1.0 - np.exp(-inside * DT / tau))
    expect = np.where(k <= 20, on, on * np.exp(-(k - 20) * DT / tau))
    np.testing.assert_allclose(got, expect, rtol=1e-12, atol=1e-12)
    env.close()


def test_episode_metrics_on_hand_made_flag_sequences():
    t = np.round(np.arange(1, 401) * DT, 12)  # 20 s of steps, onset 5 s, end 10 s, margin 2 s
    flag = np.zeros(400, bool)
    flag[(t >= 1.0) & (t < 1.5)] = True     # false alarm before the onset
    flag[(t >= 6.25) & (t < 9.0)] = True    # detection 1.25 s after the onset
    flag[(t >= 11.0) & (t < 11.5)] = True   # inside the margin: not a false alarm
    flag[(t >= 15.0) & (t < 15.2)] = True   # false alarm after the margin
    z = np.ones(400)
    z[(t >= 5.0) & (t < 12.0)] = 50.0       # > 10 sigma from 5 s; flagged from 6.25 s
    m = episode_fault_metrics(t, flag, z, 5.0, 10.0, 2.0, DT)
    assert m["detected"] == 1.0 and m["detect_delay_s"] == pytest.approx(1.25)
    # fault-free time 20 - (12 - 5) = 13 s, 2 false alarms
    assert m["false_alarms_10min"] == pytest.approx(2 / 13 * 600)
    assert m["recover_s"] == pytest.approx(2.0)   # back within 3 sigma at t = 12 s
    assert m["unflagged_10sigma"] == 0.0          # 5 .. 6.2 s unflagged: under 2 s
    z2 = z.copy()
    z2[(t >= 12.0) & (t < 14.5)] = 50.0           # 2.5 s > 10 sigma, no flag
    m2 = episode_fault_metrics(t, flag, z2, 5.0, 10.0, 2.0, DT)
    assert m2["unflagged_10sigma"] == 1.0 and m2["recover_s"] == pytest.approx(4.5)
    # not fault-free again until the recovery at 14.5 s: 20 - 9.5 s, the same 2 alarms
    assert m2["false_alarms_10min"] == pytest.approx(2 / 10.5 * 600)
    z3 = z.copy()
    z3[t >= 10.0] = 50.0                          # never recovers: only [0, 5) counts
    m3 = episode_fault_metrics(t, flag, z3, 5.0, 10.0, 2.0, DT)
    assert math.isnan(m3["recover_s"]) and m3["detected"] == 1.0
    assert m3["false_alarms_10min"] == pytest.approx(1 / 5.0 * 600)
    none = episode_fault_metrics(t, np.zeros(400, bool), z, 5.0, math.inf, 2.0, DT)
    assert none["detected"] == 0.0 and math.isnan(none["detect_delay_s"])
    assert math.isnan(none["recover_s"]) and none["false_alarms_10min"] == 0.0


def _write(tmp_path, text, name="sc.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


BASE = """env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
episode_s: 3
seeds: 2
fault: {type: bias_step, target: depth, onset_s: 1.0, duration_s: 1.0, magnitude: 0.3}
"""


@pytest.mark.parametrize("old, new, match", [
    ("type: bias_step", "type: melt", r"'fault.type' = 'melt'"),
    ("target: depth", "target: sonar", r"'fault.target' = 'sonar'.*\['depth'"),
    (", magnitude: 0.3", "", "missing key 'fault.magnitude'"),
    ("onset_s: 1.0", "onset_s: 3.0", r"'fault.onset_s' = 3.0"),
    ("seeds: 2", "seeds: 0", "'seeds' = 0"),
    ("controller: pid", "controller: pid\ncolour: red", "'colour'"),
    ("type: bias_step, target: depth", "type: thruster_stuck, target: T9",
     r"'fault.target' = 'T9'.*T1"),
    ("type: bias_step", "type: out_of_range", "no magnitude for type 'out_of_range'"),
    ("seeds: 2", "seeds: 2\ntarget_schedule: [{time_s: 1, depth: 2}]",
     r"'target_schedule' entry 0.*unknown key.*'depth'.*depth_m"),
    ("seeds: 2", "seeds: 2\ntarget_schedule: [{time_s: 2, depth_m: 2}, {time_s: 1, "
     "depth_m: 1}]", r"'target_schedule'.*strictly increasing"),
])
def test_scenario_validation_names_file_key_and_value(tmp_path, old, new, match):
    assert old in BASE
    path = _write(tmp_path, BASE.replace(old, new))
    with pytest.raises(ScenarioError, match=match) as exc:
        load_scenario(path)
    assert path in str(exc.value)


def test_shipped_scenarios_load():
    names = scenario_names()
    types = {load_scenario(n)["fault"]["type"] for n in names}
    assert types == {"stuck", "bias_step", "spikes", "dropout", "out_of_range",
                     "thruster_dead", "thruster_stuck"}
    assert {load_scenario(n)["sensors"] for n in names} == {"thesis", "positioning"}
    # the dead vertical thruster is loaded: a dive commanded at its onset
    sc = load_scenario("thruster_dead")
    dive = sc["env_kwargs"]["target_schedule"]
    assert [e["time_s"] for e in dive] == [0, sc["fault"]["onset_s"]]
    assert dive[1]["depth_m"] - dive[0]["depth_m"] >= 0.5


def _floats(row, key):
    return float(row[key]) if row[key] not in ("", "nan") else math.nan


def test_quick_run_writes_the_files_and_its_summary_matches_the_rows(tmp_path, capsys):
    sc = _write(tmp_path, BASE)
    out = tmp_path / "faults"
    assert main(["faults", "--quick", "--scenarios", sc, "--estimators", "kf",
                 "complementary", "--workers", "1", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"episodes.csv", "summary.csv", "summary.md", "sigma_sc.png",
                     "detection_delay.png"}
    episodes = list(csv.DictReader((out / "episodes.csv").open()))
    summary = list(csv.DictReader((out / "summary.csv").open()))
    assert len(episodes) == 4 and len(summary) == 2
    # paired: both estimators on seeds 0, 1; the truth-driven trajectory is shared
    for est in ("kf", "complementary"):
        assert sorted(int(r["seed"]) for r in episodes if r["estimator"] == est) == [0, 1]
    ret = {(r["estimator"], r["seed"]): r["return"] for r in episodes}
    assert ret[("kf", "0")] == ret[("complementary", "0")]
    for s in summary:
        mine = [r for r in episodes if r["estimator"] == s["estimator"]]
        assert int(s["n"]) == len(mine) == 2
        for m in FAULT_METRICS:
            vals = np.array([_floats(r, m) for r in mine])
            vals = vals[np.isfinite(vals)]
            mean = _floats(s, m)
            if vals.size == 0:
                assert math.isnan(mean)
                continue
            assert mean == pytest.approx(vals.mean(), rel=1e-12, abs=1e-15)
            assert vals.min() - 1e-12 <= _floats(s, f"{m}_lo") <= mean + 1e-12
            assert mean - 1e-12 <= _floats(s, f"{m}_hi") <= vals.max() + 1e-12
    # the 0.3 m bias step over 1 s of a 3 s episode: the kf's depth error
    kf_depth = [_floats(r, "est_depth_rmse_m") for r in episodes if r["estimator"] == "kf"]
    assert all(d < 0.3 for d in kf_depth)
    assert "| sc | kf | 2 |" in (out / "summary.md").read_text()
    # never overwritten: a second run goes to faults-2
    assert main(["faults", "--quick", "--scenarios", sc, "--workers", "1",
                 "--out", str(out)]) == 0
    assert (tmp_path / "faults-2" / "summary.csv").is_file()
    capsys.readouterr()
