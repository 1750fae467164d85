"""kambara record / replay: what a recording holds (against the sensor clocks and the
env's own reports), replay reproducing the online estimate, scores against evaluate's
episode loop and a direct numpy computation, bad logs, and the benchmark's bytes."""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from agents.record import (
    COLUMNS,
    SCHEMA_VERSION,
    blas_core,
    data_digest,
    load_benchmark,
    record,
)
from agents.replay import LogError, build_estimator, load_log, replay, replay_episode
from kambara_env.vehicle.dynamics import STATE_NAMES

HERE = Path(__file__).resolve().parent
README = HERE.parent / "README.md"
STEPS = 40


def _record(tmp_path, name="log", estimator="kf", compiled=True, seeds=(3,), **kw):
    sc = dict(name=name, env=kw.pop("env", "Kambara-DepthHeading-v0"), seeds=list(seeds),
              controller="pid", estimator=estimator, max_steps=kw.pop("max_steps", STEPS),
              env_kwargs=kw.pop("env_kwargs", {"sensors": "thesis"}), **kw)
    folder, _ = record(tmp_path / name, [sc], compiled=compiled)
    return folder


@pytest.fixture(scope="module")
def kf_logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kf")
    return (_record(tmp, "python", compiled=False, seeds=(3, 4)),
            _record(tmp, "compiled", compiled=True, seeds=(3, 4)))


def test_recording_holds_the_sensor_clocks_and_the_settings(kf_logs):
    log = load_log(kf_logs[0])
    assert log.meta["schema_version"] == SCHEMA_VERSION
    assert log.meta["seeds"] == [3, 4] and log.meta["settings"]["estimator"] == "kf"
    assert list(log.episodes["steps"]) == [STEPS, STEPS]
    # thesis clocks: depth 200 Hz, accelerometer 100 Hz, compass 20 Hz; 0.05 s steps
    Z = log.samples
    for name, rate in (("depth", 200), ("accelerometer", 100), ("compass", 20)):
        sel = (Z["episode"] == 0) & (Z["sensor"] == name)
        n = int(round(rate * 0.05 * STEPS))
        assert sel.sum() == n
        np.testing.assert_allclose(Z["t"][sel], np.arange(n) / rate, atol=1e-12)
        assert np.all(Z["step"][sel] == np.floor(np.arange(n) / rate / 0.05 + 1e-9))
    # unused value columns are NaN: the depth sensor has one output, the compass three
    depth = Z["sensor"] == "depth"
    assert np.all(np.isfinite(Z["z0"][depth])) and np.all(np.isnan(Z["z1"][depth]))
    comp = Z["sensor"] == "compass"
    assert np.all(np.isfinite(Z["z2"][comp])) and np.all(np.isnan(Z["z3"][comp]))
    # time stamps of the steps: t_end = t_start + dt
    S = log.steps
    np.testing.assert_allclose(S["t_end"] - S["t_start"], 0.05, atol=1e-12)


def test_recorded_truth_and_estimate_are_the_envs(kf_logs):
    """The same seed stepped by hand with the same controller gives the recorded rows."""
    import gymnasium as gym

    from agents.registry import make_controller

    log = load_log(kf_logs[1])
    env = gym.make("Kambara-DepthHeading-v0", observation="truth", estimator="kf",
                   sensors="thesis", max_episode_steps=STEPS)
    ctrl = make_controller("pid", env)
    obs, info = env.reset(seed=3)
    ctrl.reset(3)
    x0 = np.array([log.episodes[f"x0_{s}"][0] for s in STATE_NAMES])
    np.testing.assert_array_equal(x0, env.unwrapped.initial_estimate)
    for _ in range(STEPS):
        obs, _, _, _, info = env.step(ctrl.act(obs, info))
    last = np.flatnonzero(log.steps["episode"] == 0)[-1]
    np.testing.assert_array_equal([log.steps[s][last] for s in STATE_NAMES], info["state"])
    np.testing.assert_array_equal([log.steps[f"est_{s}"][last] for s in STATE_NAMES],
                                  info["estimate"])


def test_replay_kf_bit_for_bit_python_path_and_1e12_compiled(kf_logs):
    python, compiled = kf_logs
    assert load_log(python).meta["fusion_path"] == "python"
    assert load_log(compiled).meta["fusion_path"] == "compiled"
    rows = replay(python, ["kf"])
    assert [r["max_dev_online"] for r in rows] == [0.0, 0.0]
    rows = replay(compiled, ["kf"])
    assert all(r["max_dev_online"] <= 1e-12 for r in rows)


@pytest.mark.parametrize("estimator", ["ekf", "complementary", "my_filter:MyFilter"])
def test_replay_reproduces_the_online_estimate_bit_for_bit(tmp_path, monkeypatch, estimator):
    monkeypatch.syspath_prepend(str(HERE / "user_estimators"))
    folder = _record(tmp_path, estimator=estimator, max_steps=25)
    (row,) = replay(folder, [estimator])
    assert row["max_dev_online"] == 0.0


def test_scores_match_evaluate_and_a_direct_computation(tmp_path):
    """replay's scores = evaluate.run_episode's on the same episode (ekf: both take the
    compiled fusion from the Python step), and the RMSEs = numpy over the replayed
    estimate and recorded truth."""
    import gymnasium as gym

    from agents.evaluate import run_episode
    from agents.registry import make_controller

    folder = _record(tmp_path, estimator="ekf", seeds=(5,), max_steps=30)
    env = gym.make("Kambara-DepthHeading-v0", observation="truth", estimator="ekf",
                   sensors="thesis", max_episode_steps=30)
    m, _, _ = run_episode(env, make_controller("pid", env), 5)
    (row,) = replay(folder, ["ekf"])
    for key in ("est_pos_rmse_m", "est_depth_rmse_m", "est_heading_rmse_deg", "nees", "nis"):
        assert row[key] == pytest.approx(m[key], rel=1e-12, abs=0), key
    log = load_log(folder)
    est, names, dims = build_estimator(log, "ekf")
    scores, x = replay_episode(log, 0, est, names, dims)
    truth = np.column_stack([log.steps[s] for s in STATE_NAMES])
    e = x - truth
    e[:, 10] = (e[:, 10] + math.pi) % (2 * math.pi) - math.pi
    assert scores["est_pos_rmse_m"] == pytest.approx(
        math.sqrt(np.mean(np.sum(e[:, [0, 2, 4]] ** 2, axis=1))), rel=1e-12)
    assert scores["est_depth_rmse_m"] == pytest.approx(math.sqrt(np.mean(e[:, 4] ** 2)),
                                                       rel=1e-12)
    assert scores["est_heading_rmse_deg"] == pytest.approx(
        math.degrees(math.sqrt(np.mean(e[:, 10] ** 2))), rel=1e-12)


def _rewrite(path: Path, table: pa.Table) -> None:
    pq.write_table(table, path)


def test_a_failing_estimator_names_the_recording_and_the_episode(kf_logs, monkeypatch):
    from kambara_env.fusion.hosted import EstimatorError

    monkeypatch.syspath_prepend(str(HERE / "user_estimators"))
    where = re.escape(f"{kf_logs[0]}, episode ") + r"\d+ \(seed 3\): "
    with pytest.raises(EstimatorError, match=where + r"estimator 'my_filter:Raises', env "
                       r"step \d+, .*raised ZeroDivisionError"):
        replay(kf_logs[0], ["my_filter:Raises"])


def test_bad_logs_are_named(kf_logs, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(kf_logs[0], bad)
    samples = bad / "samples.parquet"
    table = pq.read_table(samples)
    _rewrite(samples, table.drop(["z3"]))
    with pytest.raises(LogError, match=r"samples\.parquet.*'z3'.*missing"):
        replay(bad, ["kf"])
    meta = {**table.schema.metadata, b"kambara.schema_version": b"2"}
    _rewrite(samples, table.replace_schema_metadata(meta))
    with pytest.raises(LogError, match=r"samples\.parquet: schema version 2.*version 1"):
        replay(bad, ["kf"])
    (bad / "steps.parquet").unlink()
    with pytest.raises(LogError, match=r"steps\.parquet is missing"):
        load_log(bad)
    with pytest.raises(LogError, match="no such folder"):
        replay(tmp_path / "nowhere", ["kf"])
    with pytest.raises(ValueError, match=r"--estimator 'nosuch'.*expected one of"):
        replay(kf_logs[0], ["nosuch"])
    with pytest.raises(ValueError, match=r"'no_module_here:X'.*cannot be imported"):
        replay(kf_logs[0], ["no_module_here:X"])


def test_cli_record_with_faults_never_overwrites_and_replays(tmp_path, capsys):
    from agents.cli import main

    out = tmp_path / "rec"
    faults = json.dumps({"thruster_failures": [{"thruster": 1, "mode": "dead"}]})
    args = ["record", "--seeds", "1", "--max-steps", "10", "--env-kwargs", faults,
            "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 0
    assert (tmp_path / "rec-2" / "samples.parquet").is_file()
    assert not list(tmp_path.glob("*.partial-*"))
    meta = load_log(out).meta
    assert meta["faults"]["thruster_failures"] == [{"thruster": 1, "mode": "dead"}]
    capsys.readouterr()
    assert main(["replay", str(out), "--estimator", "kf", "complementary",
                 "--out", str(tmp_path / "scores")]) == 0
    text = capsys.readouterr().out
    assert "| rec | kf | 1 |" in text and "| rec | complementary | 1 |" in text
    lines = (tmp_path / "scores" / "replay.csv").read_text().splitlines()
    assert lines[0].startswith("scenario,estimator,episode,seed,est_pos_rmse_m")
    assert [ln.split(",")[1] for ln in lines[1:]] == ["kf", "complementary"]
    with pytest.raises(SystemExit):
        main(["replay", str(out), "--estimator", "nosuch"])
    assert "nosuch" in capsys.readouterr().err


def test_benchmark_records_the_same_bytes_twice(tmp_path):
    bench = load_benchmark("estimators_v1")
    a, digest_a = record(tmp_path / "a", bench["scenarios"])
    b, digest_b = record(tmp_path / "b", bench["scenarios"])
    files = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    assert len(files) == 3 * len(bench["scenarios"])
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert digest_a == digest_b == hashlib.sha256((a / "SHA256SUMS").read_bytes()).hexdigest()
    # the values hold on any machine; the files' checksum for the pyarrow version and the
    # OpenBLAS kernel the README names (the online estimate's last bits follow the kernel)
    text = README.read_text()
    m = re.search(r"data digest `([0-9a-f]{64})`", text)
    assert m, "README: the estimators_v1 data digest is missing"
    assert data_digest(a) == m.group(1)
    m = re.search(r"sha256 `([0-9a-f]{64})`\s+\(pyarrow ([0-9.]+), OpenBLAS kernel (\w+)",
                  text)
    assert m, "README: the estimators_v1 checksum line is missing"
    if (m.group(2), m.group(3)) == (pa.__version__, blas_core()):
        assert digest_a == m.group(1)


def test_data_digest_leaves_out_the_online_estimate_only(tmp_path):
    """Changing an est_ column's last bit keeps the data digest; changing a true state's,
    a sample's sensor name or a seed changes it (a digest of every other column)."""
    base = {"steps.parquet": {"x": [0.5, 1.0], "est_x": [0.5, 1.0]},
            "samples.parquet": {"sensor": ["depth", "tcm2"], "z0": [1.0, 2.0]},
            "episodes.parquet": {"seed": np.array([3, 4], dtype=np.int64)}}

    def digest(change=None):
        folder = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        for name, cols in base.items():
            cols = {k: (change[1] if change and change[0] == (name, k) else v)
                    for k, v in cols.items()}
            pq.write_table(pa.table(cols), folder / name)
        return data_digest(folder)

    ref = digest()
    assert digest((("steps.parquet", "est_x"), [0.5, np.nextafter(1.0, 2.0)])) == ref
    assert digest((("steps.parquet", "x"), [0.5, np.nextafter(1.0, 2.0)])) != ref
    assert digest((("samples.parquet", "sensor"), ["depth", "dgs3"])) != ref
    assert digest((("episodes.parquet", "seed"), np.array([3, 5], dtype=np.int64))) != ref


def test_schema_table_in_readme_lists_every_column():
    text = README.read_text()
    for table, cols in COLUMNS.items():
        for col in cols:
            if not re.match(r"(x0_|std0_|est_|thrust_|z\d)", col) and col not in STATE_NAMES:
                assert f"| `{col}` |" in text, (table, col)


def test_unknown_benchmark_lists_the_shipped_ones():
    with pytest.raises(ValueError, match=r"--benchmark 'nope'.*\['estimators_v1'\]"):
        load_benchmark("nope")
