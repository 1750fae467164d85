"""`kambara benchmark`: its statistics against hand computations, its bad-input errors,
its files, and a tiny end-to-end run with resume (the learning itself is not asserted).

Everything runs on fixed numbers except the end-to-end run, which trains five tiny runs
on 40-step episodes in this process (1-4 minutes on the 2-core machine): it runs with
``KAMBARA_BENCHMARK_E2E=1``."""

from __future__ import annotations

import itertools
import json
import math
import os

import numpy as np
import pytest

from agents import benchmark_stats as bs
from agents.benchmark import METHODS, check_grid
from agents.benchmark_report import episode_success, write_benchmark_report


def _hand_iqm(x) -> float:
    """rliable's IQM is scipy's trim_mean(0.25): drop floor(n/4) at each end, average."""
    s = np.sort(np.asarray(x, dtype=float))
    k = len(s) // 4
    return float(s[k:len(s) - k].mean())


def test_hand_iqm_convention_on_fixed_numbers():
    # 8 runs: the middle 4, which is also the fractional-weight middle 50 %
    x8 = [9.0, 1.0, 4.0, 100.0, 2.0, 3.0, -50.0, 5.0]
    assert _hand_iqm(x8) == pytest.approx((2 + 3 + 4 + 5) / 4)
    # 10 runs: floor(2.5) = 2 dropped at each end -> the middle 6 (not 5 with halves)
    x10 = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 90.0]
    assert _hand_iqm(x10) == pytest.approx((2 + 3 + 4 + 5 + 6 + 7) / 6)
    got = bs.iqm_ci({"a": x8, "b": x10}, seed=0, reps=50)
    assert got["a"][0] == pytest.approx(3.5, abs=1e-12)
    assert got["b"][0] == pytest.approx(4.5, abs=1e-12)
    # where the fractional-weight middle 50 % (halves of the 3rd and 8th) differs,
    # rliable follows the integer trim
    x10c = [0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0]
    frac_c = (0.5 * 2 + 4 + 8 + 16 + 32 + 0.5 * 64) / 5
    assert _hand_iqm(x10c) == pytest.approx((2 + 4 + 8 + 16 + 32 + 64) / 6)
    assert bs.iqm_ci({"d": x10c}, reps=50)["d"][0] == pytest.approx(_hand_iqm(x10c))
    assert abs(_hand_iqm(x10c) - frac_c) > 1.0


def test_iqm_ci_is_the_exact_bootstrap_distribution_quantile():
    """5 runs: all 5^5 equally likely resamples, the IQM (middle 3) of each; rliable's
    percentile CI must fall inside the exact distribution's [2.5 +- 1.2] % and
    [97.5 +- 1.2] % quantiles (1.2 % is about 3.4 sigma of 2000 Monte Carlo resamples)."""
    x = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    vals = np.sort([np.sort(x[list(idx)])[1:4].mean()
                    for idx in itertools.product(range(5), repeat=5)])
    n = len(vals)
    iqm, lo, hi = bs.iqm_ci({"x": x}, seed=3, reps=2000)["x"]
    assert iqm == pytest.approx(np.mean([2.0, 4.0, 7.0]))
    for bound, q in ((lo, 0.025), (hi, 0.975)):
        a = vals[int(math.floor((q - 0.012) * n))]
        b = vals[int(math.ceil((q + 0.012) * n)) - 1]
        assert a - 1e-12 <= bound <= b + 1e-12, (q, bound, a, b)
    # reproducible, and the global generator is left as it was
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    assert bs.iqm_ci({"x": x}, seed=3, reps=2000)["x"] == (iqm, lo, hi)
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002


def test_probability_of_improvement_is_mann_whitney_u_over_nm():
    x = [3.0, 5.0, 5.0, 8.0]
    y = [1.0, 5.0, 6.0]
    # pairs (x_i, y_j): count x > y as 1 and ties as 1/2, by hand
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y)
    assert wins == 1 + 1.5 + 1.5 + 3       # 3: 1 win; 5: 1 win + a tie, twice; 8: 3 wins
    p, lo, hi = bs.probability_of_improvement(x, y, seed=0, reps=500)
    assert p == pytest.approx(wins / 12)
    assert 0.0 <= lo <= p <= hi <= 1.0
    assert bs.probability_of_improvement(y, y, reps=50)[0] == 0.5
    assert bs.probability_of_improvement([10.0], [1.0, 2.0], reps=50)[0] == 1.0


def test_bad_scores_and_grid_names_are_refused():
    with pytest.raises(ValueError, match="expected one or more finite"):
        bs.iqm_ci({"a": [1.0, math.nan]})
    with pytest.raises(ValueError, match="method 'gru'.*valid"):
        check_grid(["gru"])
    with pytest.raises(ValueError, match="task 'Waypoint'.*valid"):
        check_grid(None, ["Waypoint"])
    with pytest.raises(ValueError, match="seeds = 0; expected an integer >= 1"):
        check_grid(seeds=0)
    with pytest.raises(ValueError, match="eval_seeds = -1"):
        check_grid(eval_seeds=-1)
    with pytest.raises(ValueError, match="curve_points = 0; expected an integer >= 1"):
        check_grid(curve_points=0)
    with pytest.raises(ValueError, match="episode_steps = 0"):
        check_grid(episode_steps=0)
    methods, tasks, notes = check_grid()
    assert "mlp_filtered" in [m.name for m in methods]
    assert len(methods) + len(notes) == len(METHODS)


def test_cli_bad_input_exits_2(capsys):
    from agents.cli import main

    for argv, text in ((["benchmark", "--seeds", "0"], "seeds = 0"),
                       (["benchmark", "--methods", "mlp", "--quick"], "method 'mlp'"),
                       (["benchmark", "--tasks", "Hover"], "task 'Hover'"),
                       (["benchmark", "--resume", "results/x"], "--resume")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert text in capsys.readouterr().err


def test_default_out_is_apart_from_the_recorded_benchmarks():
    """`kambara record --benchmark NAME` writes results/benchmark/NAME: the memory grid's
    default folder must be neither that folder nor inside it."""
    from pathlib import PurePath

    from agents.benchmark import out_folder
    from agents.cli import _parser

    args = _parser().parse_args(["benchmark"])
    out = PurePath(out_folder(args.out, args.resume))
    assert out == PurePath("results/memory")
    recorded = PurePath("results/benchmark")
    assert out != recorded and recorded not in out.parents
    # the partial and numbered siblings (results/memory.partial-<pid>, -2) stay apart too
    assert not str(out).startswith("results/benchmark")


def test_quick_plan_is_one_rollout_short_episodes_seed_by_seed(tmp_path):
    """The quick profile's runs: PPO's n_steps x n_envs = 512 x 4 = 2048 steps, i.e. one
    rollout, on 200-step episodes (training and evaluation); curve evaluations every
    2048 / 2 steps; the runs of seed 0 all come before those of seed 1."""
    from agents.benchmark import PROFILES, plan

    q = PROFILES["quick"]
    methods, tasks, _ = check_grid(["mlp_filtered", "lstm_sensors", "pid_filtered"])
    specs, jobs = plan(methods, tasks, q["seeds"], q["timesteps"], [5000, 5001],
                       q["curve_points"], tmp_path, q["episode_steps"])
    assert len(specs) == 2 * 2 * 2 and len(jobs) == 2
    for s in specs:
        assert s.config["n_timesteps"] == 512 * 4 == s.config["n_steps"] * s.config["n_envs"]
        assert s.config["eval_freq"] == 1024
        assert s.env_kwargs["max_episode_steps"] == 200
    assert all(j.env_kwargs["max_episode_steps"] == 200 for cell in jobs for j in cell)
    seeds = [s.seed for s in specs]
    assert seeds == sorted(seeds) and seeds[:4] == [0, 0, 0, 0]
    # 5000 steps on a 2048-step rollout: rounded up to 3 rollouts
    specs, _ = plan(methods[:1], tasks[:1], 1, 5000, [5000], 5, tmp_path)
    assert specs[0].config["n_timesteps"] == 3 * 2048 and specs[0].config["eval_freq"] == 1228
    assert "max_episode_steps" not in specs[0].env_kwargs


def test_resume_refuses_a_run_of_another_budget_or_other_episodes(tmp_path):
    """A run folder on disk is reused only if its budget and evaluation seeds are the
    ones asked for (the folder names hold neither)."""
    from agents.benchmark import RESULT_FILE, finished_run, plan

    methods, tasks, _ = check_grid(["mlp_filtered"], ["DepthHeading"])
    specs, _ = plan(methods, tasks, 1, 2048, [5000, 5001], 2, tmp_path)
    run = tmp_path / specs[0].name
    run.mkdir()
    assert finished_run(specs[0]) is None               # no benchmark.json: not complete
    rows = [{"seed": s, "observation": "filtered"} for s in (5000, 5001)]
    (run / RESULT_FILE).write_text(json.dumps({"timesteps": 2048, "rows": rows}))
    assert finished_run(specs[0])["timesteps"] == 2048
    longer, _ = plan(methods, tasks, 1, 4096, [5000, 5001], 2, tmp_path)
    with pytest.raises(ValueError, match="2048 env steps.*asks for 4096 steps"):
        finished_run(longer[0])
    other, _ = plan(methods, tasks, 1, 2048, [5000, 5001, 5002], 2, tmp_path)
    with pytest.raises(ValueError, match=r"seeds \[5000, 5001\]; .*seeds \[5000, 5001, 5002\]"):
        finished_run(other[0])


def _fake_results():
    """Two tasks; KF + MLP (3 runs), the oracle (4 runs, also on filtered), PID (one)."""
    def rows(task, method, seed, obs, ret, tol):
        return [{"task": task, "method": method, "train_seed": seed, "controller": method,
                 "observation": obs, "estimator": "kf", "seed": 100 + e, "return": ret + e,
                 "time_in_tol": tol, "pos_rmse_m": 0.1, "failed": 0.0, "steps": 40}
                for e in range(2)]

    out = []
    for task in ("DepthHeading", "StationKeeping"):
        for s, r in enumerate([10.0, 30.0, 20.0]):
            out.append({"task": task, "method": "mlp_filtered", "seed": s, "run": f"r{s}",
                        "observation": "filtered", "timesteps": 100, "wall_s": 2.0,
                        "steps_per_s": 50.0, "curve_steps": [50, 100],
                        "curve_returns": [r - 5, r],
                        "rows": rows(task, "mlp_filtered", s, "filtered", r, 0.6)})
        for s, r in enumerate([40.0, 5.0, 35.0, 50.0]):
            out.append({"task": task, "method": "mlp_truth", "seed": s, "run": f"t{s}",
                        "observation": "truth", "timesteps": 100, "wall_s": 4.0,
                        "steps_per_s": 25.0, "curve_steps": [50, 100],
                        "curve_returns": [r - 1, r],
                        "rows": rows(task, "mlp_truth", s, "truth", r, 0.4)
                        + rows(task, "mlp_truth", s, "filtered", r - 3.0, 0.4)})
        out.append({"task": task, "method": "pid_filtered", "seed": -1, "run": None,
                    "observation": "filtered", "timesteps": 0, "wall_s": 1.0,
                    "steps_per_s": None, "curve_steps": [], "curve_returns": [],
                    "rows": rows(task, "pid_filtered", -1, "filtered", 25.0, 0.9)})
    return out


def test_report_files_and_statistics(tmp_path):
    settings = {"quick": True, "seeds": 3, "timesteps": 100, "eval_seeds": [100, 101],
                "workers": 1, "wall_s": 1.0, "reused_runs": 0, "skipped": []}
    files = write_benchmark_report(tmp_path, _fake_results(), settings, seed=0, reps=50)
    for name in ("benchmark.md", "table.csv", "price.csv", "runs.csv", "episodes.csv",
                 "settings.json", "profiles_DepthHeading.png", "curves_StationKeeping.png"):
        assert (tmp_path / name).is_file(), name
    assert json.loads((tmp_path / "settings.json").read_text())["seeds"] == 3
    import csv

    table = list(csv.DictReader((tmp_path / "table.csv").open()))
    row = {(r["task"], r["method"]): r for r in table}
    # a run's score is its mean over the two episodes (ret, ret + 1)
    oracle = row[("DepthHeading", "mlp_truth")]
    assert float(oracle["return"]) == pytest.approx(_hand_iqm([40.5, 5.5, 35.5, 50.5]))
    assert float(oracle["success"]) == 0.0                 # time in tolerance 0.4 < 0.5
    assert float(row[("DepthHeading", "mlp_filtered")]["success"]) == 1.0
    # P(oracle > KF + MLP): 4 x 3 pairs, by hand
    wins = sum(a > b for a in [40, 5, 35, 50] for b in [10, 30, 20])
    assert float(oracle["p_improve"]) == pytest.approx(wins / 12)
    assert float(row[("DepthHeading", "pid_filtered")]["p_improve"]) == pytest.approx(2 / 3)
    assert row[("DepthHeading", "mlp_filtered")]["p_improve"] == "nan"
    assert float(oracle["steps_per_s"]) == 25.0
    price = list(csv.DictReader((tmp_path / "price.csv").open()))
    assert [(p["task"], p["method"], int(p["n"])) for p in price] == [
        ("DepthHeading", "mlp_truth", 8), ("StationKeeping", "mlp_truth", 8)]
    assert float(price[0]["return"]) == pytest.approx(-3.0)
    md = files["benchmark_md"].read_text()
    assert "KF + MLP" in md and "MLP on truth (oracle)" in md and "Price of estimation" in md


def test_episode_success_definition():
    assert episode_success({"failed": 0.0, "time_in_tol": 0.5}) == 1.0
    assert episode_success({"failed": 1.0, "time_in_tol": 0.9}) == 0.0
    assert episode_success({"failed": 0.0, "time_in_tol": 0.49}) == 0.0


@pytest.mark.skipif(not os.environ.get("KAMBARA_BENCHMARK_E2E"),
                    reason="trains 5 tiny runs (1-4 min); set KAMBARA_BENCHMARK_E2E=1")
def test_tiny_benchmark_end_to_end_and_resume(tmp_path):
    """Two learners and PID on DepthHeading, 2 seeds x 256 steps (one PPO rollout of
    2048 steps), 40-step episodes, in this process. A second benchmark resumes a partial
    folder holding one complete and one interrupted run: the complete one is reused as
    it is, the other retrained."""
    pytest.importorskip("stable_baselines3")
    from agents.benchmark import benchmark
    from kambara_env._io import partial_dir

    kw = dict(seeds=2, timesteps=256, eval_seeds=2, tasks=["DepthHeading"], workers=1,
              progress=False, curve_points=2, episode_steps=40, reps=50,
              log=lambda *a: None)
    out = benchmark(tmp_path / "bench", methods=["mlp_filtered", "mlp_truth", "pid_filtered"],
                    **kw)
    assert out == tmp_path / "bench"
    assert not list(tmp_path.glob("bench.partial-*"))
    runs = (out / "runs.csv").read_text().splitlines()
    assert len(runs) == 1 + 2 + 2 + 1
    for f in ("benchmark.md", "profiles_DepthHeading.png", "curves_DepthHeading.png"):
        assert (out / f).is_file()
    done = json.loads((out / "runs" / "DepthHeading__mlp_filtered__0" / "benchmark.json")
                      .read_text())
    assert done["timesteps"] == 2048 and done["steps_per_s"] > 0    # one full rollout
    assert {r["observation"] for r in done["rows"]} == {"filtered", "truth"}
    assert len(done["curve_returns"]) == 2

    # an interrupted benchmark: one complete run, one without its benchmark.json
    part = partial_dir(tmp_path / "again")
    import shutil

    shutil.copytree(out / "runs" / "DepthHeading__mlp_filtered__0",
                    part / "runs" / "DepthHeading__mlp_filtered__0")
    shutil.copytree(out / "runs" / "DepthHeading__mlp_filtered__1",
                    part / "runs" / "DepthHeading__mlp_filtered__1")
    (part / "runs" / "DepthHeading__mlp_filtered__1" / "benchmark.json").unlink()
    kept = (part / "runs" / "DepthHeading__mlp_filtered__0" / "benchmark.json").read_bytes()
    again = benchmark(tmp_path / "again", methods=["mlp_filtered"], resume=part, **kw)
    assert again == tmp_path / "again"
    assert (again / "runs" / "DepthHeading__mlp_filtered__0" / "benchmark.json"
            ).read_bytes() == kept
    assert not (again / "runs" / "DepthHeading__mlp_filtered__0-2").exists()
    assert (again / "runs" / "DepthHeading__mlp_filtered__1-2" / "benchmark.json").is_file()
    assert json.loads((again / "settings.json").read_text())["reused_runs"] == 1
    with pytest.raises(ValueError, match="--resume"):
        benchmark(tmp_path / "again", methods=["mlp_filtered"], resume=again, **kw)


@pytest.mark.skipif(not os.environ.get("KAMBARA_BENCHMARK_QUICK"),
                    reason="the whole --quick grid (<= 10 min on two idle cores); set "
                    "KAMBARA_BENCHMARK_QUICK=1")
def test_quick_benchmark_files_and_statistics(tmp_path):
    """`kambara benchmark --quick` end to end: every shipped method on both tasks, its
    files, and its table recomputed by hand from its own runs.csv and episodes.csv (a
    run's score is the mean of its episodes on its own observation; with 2 runs the IQM
    is their mean; the probability of improvement is a count of pairs)."""
    pytest.importorskip("stable_baselines3")
    import csv

    from agents.benchmark import BASELINE, benchmark, check_grid

    out = benchmark(tmp_path / "memory", quick=True, progress=False, log=lambda *a: None)
    methods, tasks, _ = check_grid()
    for t in tasks:
        for f in (f"profiles_{t.name}.png", f"curves_{t.name}.png"):
            assert (out / f).stat().st_size > 0, f
    settings = json.loads((out / "settings.json").read_text())
    assert settings["episode_steps"] == 200 and settings["reps"] == 500
    episodes = list(csv.DictReader((out / "episodes.csv").open()))
    assert episodes and all(int(e["steps"]) <= 200 for e in episodes)
    runs = list(csv.DictReader((out / "runs.csv").open()))
    table = {(r["task"], r["method"]): r for r in csv.DictReader((out / "table.csv").open())}
    assert set(table) == {(t.name, m.name) for t in tasks for m in methods}
    for r in runs:
        own = [float(e["return"]) for e in episodes
               if (e["task"], e["method"], e["observation"]) == (r["task"], r["method"],
                                                                 r["observation"])
               and int(e["train_seed"]) == int(r["seed"])]
        assert len(own) == 2 and float(r["return"]) == pytest.approx(np.mean(own))
    for (task, method), row in table.items():
        mine = [float(r["return"]) for r in runs if (r["task"], r["method"]) == (task, method)]
        base = [float(r["return"]) for r in runs if (r["task"], r["method"]) == (task, BASELINE)]
        assert int(row["runs"]) == len(mine) == (1 if method.startswith(("pid", "lqg")) else 2)
        assert float(row["return"]) == pytest.approx(_hand_iqm(mine))
        assert float(row["return_lo"]) <= float(row["return"]) <= float(row["return_hi"])
        if method != BASELINE:
            wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in mine for b in base)
            assert float(row["p_improve"]) == pytest.approx(wins / (len(mine) * len(base)))
    price = {(p["task"], p["method"]) for p in csv.DictReader((out / "price.csv").open())}
    assert {(t.name, m) for t in tasks for m in (BASELINE, "mlp_truth")} <= price
