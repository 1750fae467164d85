"""Evaluation: pairing of the noise, metrics vs an independent computation, bootstrap,
price of estimation, atomic and non-overwriting results."""

import csv
import math

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401
from agents.evaluate import Job, make_jobs, run_job, run_jobs, split
from agents.registry import make_controller
from agents.report import markdown_table, write_report
from agents.stats import bootstrap_ci, price_of_estimation, summarize
from agents.train import new_run_dir

ENV = "Kambara-DepthHeading-v0"
# A compass at 20 Hz (samples at the control-step starts) with 1 deg noise and a fine
# resolution, so value - truth is the noise itself (up to 1e-4 deg of quantisation).
NOISY_COMPASS = {"sensors": {
    "depth": {"type": "depth", "rate_hz": 200},
    "compass": {"type": "tcm2", "rate_hz": 20, "noise_std_deg": 1.0, "resolution_deg": 1e-4,
                "hard_iron_per_amp_ut": 0.0},
}}


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _compass_residuals(samples, initial_state):
    """value - true (phi, theta, psi) of every compass sample; the true state at a
    sample time t = step start is the previous step's final state."""
    out = []
    prev = initial_state
    for idx, _times, values, valid, state in samples:
        for i, ok, v in zip(idx, valid, values):
            if i == 1 and ok:
                out.append(_wrap(v[:3] - prev[[6, 8, 10]]))
        prev = state
    return np.array(out)


def test_evaluation_is_paired_same_noise_for_every_controller():
    seeds = [5, 6]
    res = {}
    for ctrl in ("pid", "zero"):
        job = Job(ctrl, "filtered", "kf", ENV, seeds, {"sensors": NOISY_COMPASS},
                  record_samples=True)
        res[ctrl] = run_job(job)["samples"]
    env = gym.make(ENV, sensors=NOISY_COMPASS)
    for seed in seeds:
        _, info = env.reset(seed=seed)
        x0 = info["state"]
        a, b = res["pid"][seed], res["zero"][seed]
        assert len(a) == len(b)
        for ra, rb in zip(a, b):                       # same schedule and validity
            np.testing.assert_array_equal(ra[0], rb[0])
            np.testing.assert_array_equal(ra[1], rb[1])
            np.testing.assert_array_equal(ra[3], rb[3])
        ea, eb = _compass_residuals(a, x0), _compass_residuals(b, x0)
        # the controllers steer differently, so the readings differ ...
        assert np.max(np.abs(a[-1][4][10] - b[-1][4][10])) > 0.1
        # ... but the noise in them is the same draw
        assert ea.shape == eb.shape and len(ea) >= 590
        assert np.std(ea[:, 2]) > math.radians(0.7)
        np.testing.assert_allclose(ea, eb, atol=math.radians(2e-4))


def _independent_metrics(controller, seed, observation="filtered"):
    env = gym.make(ENV, observation=observation)
    ctrl = make_controller(controller, env)
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    rew, dz, dpsi, tol, thrust, ez, epsi = [], [], [], [], [], [], []
    while True:
        obs, r, term, trunc, info = env.step(ctrl.act(obs, info))
        ref = env.unwrapped.task.reference()
        s, x = info["state"], info["estimate"]
        rew.append(r)
        dz.append(ref.position[2] - s[4])
        dpsi.append(_wrap(ref.heading - s[10]))
        tol.append(info["within_tolerance"])
        thrust.append(info["thrust"])
        ez.append(x[4] - s[4])
        epsi.append(_wrap(x[10] - s[10]))
        if term or trunc:
            break
    return {"return": float(np.sum(rew)), "pos_rmse_m": float(np.sqrt(np.mean(np.square(dz)))),
            "heading_rmse_deg": math.degrees(float(np.sqrt(np.mean(np.square(dpsi))))),
            "time_in_tol": float(np.mean(tol)),
            "thrust_energy": float(np.sum(np.square(thrust)) * 0.05),
            "failed": float(term),
            "est_depth_rmse_m": float(np.sqrt(np.mean(np.square(ez)))),
            "est_heading_rmse_deg": math.degrees(float(np.sqrt(np.mean(np.square(epsi)))))}


def test_csv_and_markdown_match_independent_metrics(tmp_path):
    seeds = [11, 12, 13]
    jobs = make_jobs(["pid", "lqg"], ["filtered"], ["kf"], seeds, ENV, {},
                     {"task": "DepthHeading"})
    results = run_jobs(jobs, workers=1, progress=False)
    files = write_report(tmp_path / "ev", results, "t", plots=True)
    with open(files["episodes"]) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    md = files["summary_md"].read_text()
    for ctrl in ("pid", "lqg"):
        mine = {s: _independent_metrics(ctrl, s) for s in seeds}
        for row in (r for r in rows if r["controller"] == ctrl):
            ref = mine[int(row["seed"])]
            for k, v in ref.items():
                assert float(row[k]) == pytest.approx(v, rel=1e-9, abs=1e-12), (ctrl, k)
        mean_ret = np.mean([m["return"] for m in mine.values()])
        mean_tol = np.mean([m["time_in_tol"] for m in mine.values()])
        line = next(ln for ln in md.splitlines() if f"| {ctrl} | filtered |" in ln)
        assert f"| {mean_ret:.1f} [" in line and f"| {mean_tol:.2f} [" in line
    with open(files["summary_csv"]) as fh:
        summ = list(csv.DictReader(fh))
    pid = next(r for r in summ if r["controller"] == "pid")
    assert float(pid["return_lo"]) <= float(pid["return"]) <= float(pid["return_hi"])
    assert {p.name for p in (tmp_path / "ev").iterdir()} >= {
        "episodes.csv", "summary.csv", "price.csv", "summary.md",
        "bars_DepthHeading.png", "trajectories_DepthHeading.png"}
    assert not [p for p in (tmp_path / "ev").iterdir() if p.name.startswith(".")]


def test_bootstrap_ci():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=400)
    mean, lo, hi = bootstrap_ci(x, np.random.default_rng(1))
    assert mean == pytest.approx(x.mean())
    half = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
    assert hi - lo == pytest.approx(2 * half, rel=0.15)
    assert bootstrap_ci([1.0, float("nan")], rng) == (1.0, 1.0, 1.0)
    assert all(math.isnan(v) for v in bootstrap_ci([], rng))
    # same Generator seed -> same interval
    assert bootstrap_ci(x, np.random.default_rng(7)) == bootstrap_ci(x, np.random.default_rng(7))


def test_price_of_estimation_is_paired():
    rows = []
    for seed in range(30):
        base = 10.0 * seed                     # large between-seed spread ...
        rows.append({"controller": "c", "observation": "truth", "seed": seed, "return": base})
        rows.append({"controller": "c", "observation": "filtered", "seed": seed,
                     "return": base - 1.0})    # ... but an exact paired cost of 1
    price = price_of_estimation(rows, metrics=("return",))
    assert len(price) == 1
    assert price[0]["return"] == pytest.approx(-1.0)
    assert price[0]["return_lo"] == pytest.approx(-1.0)
    assert price[0]["return_hi"] == pytest.approx(-1.0)
    summ = summarize(rows, metrics=("return",))
    assert len(summ) == 2 and summ[0]["return_hi"] - summ[0]["return_lo"] > 10
    assert "| c | truth | 30 |" in markdown_table(summ, ("return",))


def test_split_keeps_seeds_and_trace_count():
    jobs = make_jobs(["pid"], ["truth"], ["kf"], range(5), ENV, record_traces=1)
    parts = split(jobs, 2)
    assert [p.seeds for p in parts] == [[0, 1], [2, 3], [4]]
    assert [p.record_traces for p in parts] == [1, 0, 0]


def test_run_dir_never_overwritten(tmp_path):
    a = new_run_dir(tmp_path, "out")
    (a / "keep.txt").write_text("x")
    b = new_run_dir(tmp_path, "out")
    assert b.name == "out-2" and (a / "keep.txt").read_text() == "x"


def test_ray_backend_matches_local():
    ray = pytest.importorskip("ray")
    jobs = make_jobs(["pid", "zero"], ["filtered"], ["kf"], [1, 2], ENV, record_traces=0)
    local = run_jobs(jobs, workers=1, progress=False)
    try:
        remote = run_jobs(jobs, backend="ray", progress=False)   # a local Ray instance
    finally:
        ray.shutdown()
    assert [r["rows"] for r in local] == [r["rows"] for r in remote]


def test_every_sweep_factor_builds_a_working_env():
    from agents.sweep import FACTORS

    for name, (fn, levels, _) in FACTORS.items():
        for level in (levels[0], levels[-1]):
            env = gym.make(ENV, observation="filtered", **fn(float(level)))
            obs, info = env.reset(seed=0)
            for _ in range(5):
                obs, *_ = env.step(np.zeros(5))
            assert np.all(np.isfinite(obs)), (name, level)


def test_noise_factor_scales_the_plant_and_the_filter_alike():
    from agents.sweep import FACTORS

    fn = FACTORS["noise_scale"][0]
    nominal = gym.make(ENV, **fn(1.0)).unwrapped
    noisy = gym.make(ENV, **fn(4.0)).unwrapped
    noisy.reset(seed=0)
    assert noisy.suite.noise_scale == 4.0 * nominal.suite.noise_scale
    np.testing.assert_allclose(noisy.estimator._R[0], 16.0 * nominal.estimator._R[0])


def _fake_run(path, observation):
    import json

    path.mkdir(parents=True)
    (path / "run.json").write_text(json.dumps({"algo": "ppo", "observation": observation}))
    return f"ppo:{path}"


def test_two_runs_trained_on_the_same_source_are_not_pooled(tmp_path, monkeypatch):
    from agents.config import ConfigError
    from agents.controllers import ZeroController

    a = _fake_run(tmp_path / "A-name", "filtered")
    b = _fake_run(tmp_path / "B-name", "filtered")
    c = _fake_run(tmp_path / "other" / "A-name", "filtered")    # same folder name as a
    t = _fake_run(tmp_path / "T", "truth")
    jobs = make_jobs([a, b, t, "pid"], ["truth"], ["kf"], [0], ENV)
    assert [j.label for j in jobs] == ["ppo[filtered]#A-name", "ppo[filtered]#B-name",
                                       "ppo[truth]", "pid"]
    labels = [j.label for j in make_jobs([a, c], ["truth"], ["kf"], [0], ENV)]
    assert labels == [f"ppo[filtered]#{tmp_path.name}/A-name", "ppo[filtered]#other/A-name"]
    with pytest.raises(ConfigError, match="already given"):
        make_jobs([a, f"ppo:{tmp_path}/other/../A-name"], ["truth"], ["kf"], [0], ENV)
    # the rows carry the labels, so the summary has one row per run
    monkeypatch.setattr("agents.registry.make_controller",
                        lambda spec, env, config=None: ZeroController())
    rows = [r for res in run_jobs(make_jobs([a, b], ["truth"], ["kf"], [3], ENV),
                                  progress=False) for r in res["rows"]]
    summ = summarize(rows, metrics=("return",))
    assert sorted(r["controller"] for r in summ) == ["ppo[filtered]#A-name",
                                                     "ppo[filtered]#B-name"]
    assert [r["n"] for r in summ] == [1, 1]
