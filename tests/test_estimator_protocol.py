"""The estimator protocol: a user's estimator from a file of its own (tests/user_estimators)
runs through gym.make, check_env, the vector env and ``kambara evaluate``; what the env
hands it is checked against the suite's own samples; bad estimators get clear errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import kambara_env  # noqa: F401
from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv
from kambara_env.fusion.estimation import StateEstimator
from kambara_env.fusion.hosted import EstimatorError, HostedEstimator
from kambara_env.fusion.protocol import Estimator, UpdateResult

HERE = Path(__file__).resolve().parent
USER_DIR = HERE / "user_estimators"
ROOT = HERE.parent


@pytest.fixture(autouse=True)
def _user_path(monkeypatch):
    monkeypatch.syspath_prepend(str(USER_DIR))


def _run(env, steps, seed=3):
    obs, info = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.full(5, 0.2))
        out.append((obs, r, info))
    return out


def test_user_estimator_through_gym_make_and_check_env():
    env = gym.make("Kambara-DepthHeading-v0", estimator="my_filter:MyFilter")
    est = env.unwrapped.estimator
    assert isinstance(est, HostedEstimator) and est.kind == "my_filter:MyFilter"
    steps = _run(env, 50)
    info = steps[-1][2]
    for key in ("estimate", "estimate_std", "estimation_error"):
        assert info[key].shape == (12,) and np.all(np.isfinite(info[key]))
    # depth and compass are fused (their NIS counted); the accelerometer is reported
    # not accepted, so every accelerometer sample is a gated update (5 per step)
    assert info["nis_dof"] > 0 and np.isfinite(info["nis"])
    assert info["counters"]["gated_updates"] == 50 * 5
    # the filter follows depth: its estimate is within 4 sigma of the truth
    assert abs(info["estimation_error"][4]) < 4 * info["estimate_std"][4]
    check_env(gym.make("Kambara-DepthHeading-v0", estimator="my_filter:MyFilter").unwrapped,
              skip_render_check=True)


def test_class_and_factory_and_yaml_specs(tmp_path):
    import my_filter

    a = _run(KambaraEnv(estimator=my_filter.MyFilter), 5)
    b = _run(KambaraEnv(estimator=my_filter.make_filter), 5)
    cfg = tmp_path / "env.yaml"
    cfg.write_text("estimator: my_filter:MyFilter\ntask: DepthHeading\n")
    c = _run(KambaraEnv(config=str(cfg)), 5)
    for x, y in ((a, b), (a, c)):
        np.testing.assert_array_equal(x[-1][2]["estimate"], y[-1][2]["estimate"])


def test_the_env_hands_every_valid_sample_at_its_own_time():
    """What the estimator is given, against the suite's own record of the step."""
    env = KambaraEnv(estimator="my_filter:MyFilter", sensors="positioning",
                     estimator_config={"record": True, "initial_std": [0.2] * 12},
                     estimator_mismatch={"mass_scale": 1.3, "noise_scale": 2.0})
    impl = env.estimator.impl
    env.reset(seed=5)
    kind, x0, P0 = impl.calls[0]
    assert kind == "reset"
    np.testing.assert_allclose(P0, np.diag(np.full(12, 0.04)))
    assert impl.params.mass == pytest.approx(1.3 * env.params.mass)
    for d, sensor in zip(impl.sensors.values(), env.suite.sensors, strict=True):
        np.testing.assert_allclose(d.R, 4.0 * sensor.R)  # noise_scale 2 on the std
    for _ in range(30):
        impl.calls.clear()
        env.step(np.full(5, 0.3))
        idx, times, values, valid = env.last_samples()
        updates = [c for c in impl.calls if c[0] == "update"]
        expect = [(env.suite.sensors[i].name, t) for i, t, ok in zip(idx, times, valid,
                                                                     strict=True) if ok]
        assert [(c[1], c[3]) for c in updates] == expect
        for c, r in zip(updates, np.flatnonzero(valid), strict=True):
            np.testing.assert_array_equal(c[2], values[r, :len(c[2])])
        predicts = [c for c in impl.calls if c[0] == "predict"]
        assert predicts[0][2] == 0.0  # the step's thrust announced first
        assert sum(c[2] for c in predicts) == pytest.approx(env.dt, abs=1e-12)
        np.testing.assert_array_equal(predicts[0][1], env._filter_thrust[0])
        # each update comes right after the predict that brought the filter to its time
        t, start = 0.0, env.t - env.dt
        for c in impl.calls:
            if c[0] == "predict":
                t += c[2]
            else:
                assert c[3] == pytest.approx(start + t, abs=1e-9)


def test_sensors_observation_holds_the_last_valid_sample_with_a_user_estimator():
    env = KambaraEnv(estimator="my_filter:MyFilter", observation="sensors")
    env.reset(seed=4)
    obs, *_ = env.step(np.zeros(5))
    idx, _, values, valid = env.last_samples()
    start = 0
    for i, sensor in enumerate(env.suite.sensors):
        rows = np.flatnonzero(valid & (idx == i))
        expect = values[rows[-1], :sensor.dim] if rows.size else np.zeros(sensor.dim)
        lo, hi = sensor.output_range[:, 0], sensor.output_range[:, 1]
        np.testing.assert_allclose(obs[start:start + sensor.dim],
                                   np.clip(expect, lo, hi).astype(np.float32))
        start += sensor.dim


def test_builtins_implement_the_protocol():
    env = KambaraEnv(estimator="ekf")
    assert isinstance(env.estimator, StateEstimator)
    assert isinstance(env.estimator, Estimator)
    env.reset(seed=1)
    est = env.estimator
    est.predict(np.zeros(5), 0.01)
    depth = env.suite.sensors[0]
    res = est.update(depth.name, depth.h(est.x, np.zeros(5)) + 0.003, 0.01)
    assert isinstance(res, UpdateResult) and res.accepted
    # the NIS from the returned innovation and S
    assert res.nis == pytest.approx(float(res.innovation @ np.linalg.solve(res.S,
                                                                           res.innovation)))
    assert res.innovation[0] == pytest.approx(0.003, abs=1e-9)


def test_vector_env_runs_a_user_estimator_in_the_python_loop():
    vec = KambaraVectorEnv(num_envs=2, estimator="my_filter:MyFilter")
    assert not vec.compiled and "my_filter:MyFilter" in vec.fallback_reason
    vec.reset(seed=7)
    for _ in range(20):
        _, _, _, _, info = vec.step(np.full((2, 5), 0.2))
    single = KambaraEnv(estimator="my_filter:MyFilter")
    ref = _run(single, 20, seed=8)  # vehicle 1 is seeded 7 + 1
    np.testing.assert_array_equal(info["estimate"][1], ref[-1][2]["estimate"])


@pytest.mark.parametrize("spec, message", [
    ("no_such_module:Filter", r"'no_such_module:Filter'.*cannot be imported"),
    ("my_filter:Nope", r"'my_filter:Nope': module 'my_filter' has no attribute 'Nope'"),
    ("my_filter:MyFilter.nope", r"'my_filter:MyFilter' has no attribute 'nope'$"),
    ("my_filter:FUSED", r"'FUSED' is of type tuple, expected a class or factory"),
    ("my_filter:NoUpdate", r"'my_filter:NoUpdate' lacks protocol member\(s\) \['update\(\)'\]"),
    ("pf", r"'estimator' = 'pf'; expected one of \['kf', 'ekf', 'ukf', 'complementary'\]"),
])
def test_bad_estimator_specs(spec, message):
    with pytest.raises(ValueError, match=message):
        KambaraEnv(estimator=spec)


@pytest.mark.parametrize("spec, message", [
    ("my_filter:GoesNaN", r"x became non-finite \(NaN/inf in state\(s\) \[4\]\)$"),
    ("my_filter:PGoesNaN", r"x became non-finite .*; P is non-finite too, in state\(s\) "
                           r"\[.*\b4\b.*\] \(P is checked only at the end of each env step"),
    ("my_filter:NotPSD", r"P is not positive semi-definite"),
    ("my_filter:Raises", r"raised ZeroDivisionError: my filter's own bug"),
    ("my_filter:WrongResult", r"returned bool, expected an UpdateResult"),
])
def test_estimators_that_fail_mid_episode(spec, message):
    env = KambaraEnv(estimator=spec)
    env.reset(seed=0)
    with pytest.raises(EstimatorError, match=rf"estimator '{spec}', env step \d+, .*{message}"):
        for _ in range(10):
            env.step(np.zeros(5))


def test_vector_env_names_the_vehicle_whose_estimator_failed():
    vec = KambaraVectorEnv(num_envs=3, estimator="my_filter:Raises")
    vec.reset(seed=0)
    vec.envs[0].estimator.impl.after = vec.envs[2].estimator.impl.after = 10**9
    vec.envs[1].estimator.impl.after = 0  # only vehicle 1's filter breaks
    with pytest.raises(EstimatorError, match=r"^vehicle 1: estimator 'my_filter:Raises', "
                       r"env step 1, .*ZeroDivisionError"):
        vec.step(np.zeros((3, 5)))


def test_compiled_vector_env_names_the_vehicle_of_a_bad_action():
    vec = KambaraVectorEnv(num_envs=3)
    assert vec.compiled
    vec.reset(seed=0)
    actions = np.zeros((3, 5))
    actions[2, 3] = np.nan
    with pytest.raises(ValueError, match=r"^vehicle 2: action has non-finite entries"):
        vec.step(actions)


def test_a_failing_job_names_its_episode():
    from agents.evaluate import Job, run_job

    job = Job("zero", "filtered", "my_filter:Raises", "Kambara-DepthHeading-v0", [5, 6],
              {"sensors": "thesis"}, {"task": "DepthHeading", "factor": "noise_scale"})
    with pytest.raises(EstimatorError, match=r"^Kambara-DepthHeading-v0 seed 5 \(controller "
                       r"zero, observation filtered, factor noise_scale\): estimator "
                       r"'my_filter:Raises', env step \d+"):
        run_job(job)


def test_sweep_jobs_run_a_user_estimator():
    from agents.evaluate import run_job
    from agents.sweep import sweep_jobs

    jobs = sweep_jobs(["noise_scale"], ["zero"], ["my_filter:MyFilter"], [0],
                      "Kambara-DepthHeading-v0", levels=[2.0], estimator_config={"q": 2e-3})
    job = next(j for j in jobs if j.observation == "filtered")
    assert job.env_kwargs["estimator_config"] == {"q": 2e-3}
    row = run_job(job)["rows"][0]
    assert row["estimator"] == "my_filter:MyFilter" and row["level"] == 2.0
    assert row["steps"] == 600 and np.isfinite(row["nees"]) and np.isfinite(row["nis"])
    assert row["est_depth_rmse_m"] < 0.05  # depth is fused


def _cli(*args, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(USER_DIR), str(ROOT)]),
           "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "agents.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_kambara_evaluate_with_a_user_estimator(tmp_path):
    out = tmp_path / "eval"
    res = _cli("evaluate", "--controller", "zero", "--observation", "filtered",
               "--estimator", "my_filter:MyFilter", "--seeds", "2", "--workers", "1",
               "--no-plots", "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 3 and all("my_filter:MyFilter" in r for r in rows[1:])
    bad = _cli("evaluate", "--controller", "zero", "--observation", "filtered",
               "--estimator", "my_filter:Raises", "--seeds", "2", "--workers", "1",
               "--no-plots", "--out", str(tmp_path / "broken"), cwd=tmp_path)
    assert bad.returncode == 2
    assert "estimator 'my_filter:Raises'" in bad.stderr and "ZeroDivisionError" in bad.stderr
    # the estimator's failure is no command-line mistake: no usage text; the episode named
    assert "usage:" not in bad.stderr and "seed 0 (controller zero" in bad.stderr
    assert not (tmp_path / "broken").exists()  # nothing half-written
    unknown = _cli("evaluate", "--estimator", "nowhere:X", "--seeds", "1", cwd=tmp_path)
    assert unknown.returncode == 2 and "'nowhere:X'" in unknown.stderr
    # --estimator-config reaches the user's factory: Raises never breaks with this one
    ok = _cli("evaluate", "--controller", "zero", "--observation", "filtered",
              "--estimator", "my_filter:Raises", "--estimator-config", "{after: 100000000}",
              "--seeds", "1", "--workers", "1", "--no-plots", "--out", str(tmp_path / "cfg"),
              cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr


def test_cli_finds_an_estimator_in_the_current_folder():
    """The ``kambara`` console script, unlike ``python -m``, has no current folder on
    sys.path; the CLI adds it (last) so that ``--estimator my_module:Class`` is found."""
    code = ("import sys; sys.path.remove(''); from agents.cli import main; "
            "raise SystemExit(main(['evaluate', '--estimator', 'my_filter:NoUpdate']))")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", code], cwd=USER_DIR, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 2
    assert "'my_filter:NoUpdate' lacks protocol member(s) ['update()']" in res.stderr
