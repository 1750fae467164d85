"""--plant and --current in kambara evaluate, sweep and compare; the sweep factors current
and plant; YAML env configs with a plant; the clear errors; and a known current's drift
of a passive vehicle in the env against the closed form of linear + quadratic damping."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import yaml

import kambara_env  # noqa: F401
from agents.cli import main
from kambara_env.vehicle.hydro_params import HydroParams
from kambara_env.vehicle.hydro_plant import DEFAULT_HYDRO
from kambara_env.vehicle.params import VehicleParams

TINY = ["--controller", "zero", "--seeds", "1", "--workers", "1"]


def _fails(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def _settings(folder):
    return [entry["settings"] for entry in json.loads((folder / "settings.json").read_text())]


def _csv_column(path, name):
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index(name)
    return [line.split(",")[col] for line in lines[1:]]


@pytest.fixture
def one_step_episodes(monkeypatch):
    """The jobs' envs are built and reset as in a run, but each episode is one control
    step (the drift test below steps the hydrodynamic env for real)."""
    from agents import evaluate

    real = evaluate.run_episode

    def one_step(env, ctrl, seed, **kw):
        return real(gym.wrappers.TimeLimit(env.unwrapped, 1), ctrl, seed, **kw)

    monkeypatch.setattr(evaluate, "run_episode", one_step)


def test_evaluate_runs_the_env_on_the_plant_and_current_given(tmp_path, one_step_episodes,
                                                              capsys):
    out = tmp_path / "ev"
    assert main(["evaluate", *TINY, "--observation", "truth", "--no-plots", "--plant",
                 "hydrodynamic", "--current", "0.2", "--current-direction-deg", "90",
                 "--out", str(out)]) == 0
    (s,) = _settings(out)   # what the env resolved, not what the CLI meant
    assert s["plant"] == "hydrodynamic"
    assert s["current"] == {"model": "constant", "speed": 0.2, "direction_deg": 90.0}
    assert _csv_column(out / "episodes.csv", "plant") == ["hydrodynamic"]
    assert _csv_column(out / "episodes.csv", "current") == ["0.2 m/s @ 90 deg"]
    capsys.readouterr()


def test_sweep_factors_current_and_plant_reach_the_env(tmp_path, one_step_episodes, capsys):
    out = tmp_path / "cur"
    main(["sweep", "--factor", "current", "--levels", "0.3", "--current-direction-deg",
          "45", *TINY, "--out", str(out)])
    (s,) = _settings(out)   # recorded by the env of the run
    assert s["plant"] == "hydrodynamic"
    assert s["current"] == {"model": "constant", "speed": 0.3, "direction_deg": 45.0}
    assert set(_csv_column(out / "sweep.csv", "current")) == {"0.3 m/s @ 45 deg"}
    capsys.readouterr()


def _env_settings(jobs):
    """What the env of each job resolves (built, not run)."""
    out = []
    for job in jobs:
        env = gym.make(job.env_id, **job.env_kwargs)
        out.append((job.labels["level"], env.unwrapped.settings))
        env.close()
    return out


def test_sweep_grids_of_plant_current_and_others_on_the_hydrodynamic_plant():
    from agents.sweep import sweep_jobs

    env_id = "Kambara-DepthHeading-v0"
    got = _env_settings(sweep_jobs(["current"], ["zero"], ["kf"], [0], env_id))
    assert [(lv, s["plant"], s["current"].get("speed", 0.0)) for lv, s in got[::2]] == [
        (0.0, "hydrodynamic", 0.0), (0.1, "hydrodynamic", 0.1),
        (0.25, "hydrodynamic", 0.25), (0.5, "hydrodynamic", 0.5)]
    got = _env_settings(sweep_jobs(["plant"], ["zero"], ["kf"], [0], env_id))
    assert [(lv, s["plant"]) for lv, s in got[::2]] == [(0.0, "thesis"), (1.0, "hydrodynamic")]
    named = sweep_jobs(["plant"], ["zero"], ["kf"], [0], env_id, ["hydrodynamic", "thesis"])
    assert [j.env_kwargs["plant"] for j in named[::2]] == ["hydrodynamic", "thesis"]
    got = _env_settings(sweep_jobs(["noise_scale"], ["zero"], ["kf"], [0], env_id, [2.0],
                                   plant="hydrodynamic", current=0.1))
    for _, s in got:
        assert s["plant"] == "hydrodynamic" and s["current"]["speed"] == 0.1
        assert s["randomize"] == {"noise_scale": [2.0, 2.0]}


def test_compare_adds_the_hydrodynamic_plant_only_when_asked(tmp_path, monkeypatch, capsys):
    made = []

    class _Stop(Exception):
        pass

    def make_jobs(ctrls, obs, ests, seeds, env_id, env_kwargs, labels, *args, **kw):
        made[-1].append((env_id, env_kwargs, labels))
        return []

    def run_jobs(jobs, **_):
        raise _Stop

    monkeypatch.setattr("agents.compare._train_one", lambda args: str(tmp_path / args[1]))
    monkeypatch.setattr("agents.compare.make_jobs", make_jobs)
    monkeypatch.setattr("agents.compare.run_jobs", run_jobs)
    base = ["compare", "--quick", "--workers", "1", "--out", str(tmp_path / "c")]
    for extra in ([], ["--plants", "thesis", "hydrodynamic", "--current", "0.25"]):
        made.append([])
        with pytest.raises(_Stop):
            main(base + extra)
    default, both = made
    assert len(default) == 3 and {kw["plant"] for _, kw, _ in default} == {"thesis"}
    assert len(both) == 6
    hydro = [(kw, lab) for _, kw, lab in both if kw["plant"] == "hydrodynamic"]
    assert len(hydro) == 3
    assert all(kw["current"]["speed"] == 0.25 and lab["plant"] == "hydrodynamic"
               and lab["current"] == "0.25 m/s @ 0 deg" for kw, lab in hydro)
    assert all(kw["current"] == {} for _, kw, _ in both if kw["plant"] == "thesis")
    capsys.readouterr()


@pytest.mark.parametrize("argv, words", [
    (["evaluate", "--current", "0.2"], ["--current 0.2 m/s needs --plant hydrodynamic"]),
    (["evaluate", "--plant", "hydrodynamic", "--current", "-0.1"],
     ["--current = -0.1 m/s", "[0, 2.0] m/s"]),
    (["evaluate", "--plant", "hydrodynamic", "--current", "nan"], ["--current = nan m/s"]),
    (["evaluate", "--plant", "hydrodynamic", "--current", "3"], ["--current = 3.0 m/s"]),
    (["evaluate", "--plant", "hydrodynamic", "--current", "0.1", "--current-direction-deg",
      "inf"], ["--current-direction-deg = inf", "[-360, 360]"]),
    (["evaluate", "--plant", "fossen"], ["invalid choice: 'fossen'", "'hydrodynamic'"]),
    (["sweep", "--factor", "current", "--levels", "0.1", "5"],
     ["sweep factor 'current' level = 5.0 m/s", "[0, 2.0]"]),
    (["sweep", "--factor", "current", "--plant", "thesis"],
     ["factor 'current' runs the hydrodynamic plant", "drop --plant thesis"]),
    (["sweep", "--factor", "current", "--current", "0.1"], ["drop --current"]),
    (["sweep", "--factor", "plant", "--levels", "thesis", "navier"],
     ["--levels 'navier' for factor 'plant'; expected one of ['thesis', 'hydrodynamic']"]),
    (["sweep", "--factor", "plant", "--levels", "2"],
     ["factor 'plant' level 2.0; expected 0 (thesis) or 1 (hydrodynamic)"]),
    (["sweep", "--factor", "plant", "--plant", "hydrodynamic"], ["drop --plant and --current"]),
    (["sweep", "--factor", "noise_scale", "--levels", "two"],
     ["--levels 'two' for factor 'noise_scale'; expected numbers"]),
    (["compare", "--current", "0.2"], ["needs 'hydrodynamic' in --plants"]),
])
def test_bad_plant_and_current_options_are_refused(argv, words, capsys):
    err = _fails([*argv, "--seeds", "1"], capsys)
    for w in words:
        assert w in err


def test_the_hydro_file_as_a_vehicle_points_to_hydro_and_plant():
    with pytest.raises(ValueError) as exc:
        gym.make("Kambara-DepthHeading-v0", vehicle="kambara_hydro")
    msg = str(exc.value)
    assert "kambara_hydro.yaml" in msg and "'added_mass'" in msg
    assert "hydro=" in msg and "plant='hydrodynamic'" in msg


def test_a_yaml_env_config_selects_the_plant_and_current(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text(yaml.safe_dump({"task": "DepthHeading", "plant": "hydrodynamic",
                                    "current": {"model": "constant", "speed": 0.1}}))
    env = gym.make("Kambara-DepthHeading-v0", config=str(path))
    assert env.unwrapped.settings["plant"] == "hydrodynamic"
    assert env.unwrapped.hydro_plant is not None
    path.write_text(yaml.safe_dump({"plant": "Fossen"}))
    with pytest.raises(ValueError) as exc:
        gym.make("Kambara-DepthHeading-v0", config=str(path))
    assert str(path) in str(exc.value) and "'plant' = 'Fossen'" in str(exc.value)


def drift_closed_form(t, speed, mass, added, d_l, d_q):
    """Ground velocity and displacement along a constant current ``speed`` of a body
    starting at rest: with w = speed - u (the water's speed past the body),
    (m + a) w' = -(d_l w + d_q w^2), a Bernoulli equation with k = d_l / (m + a),
    c = d_q / (m + a): w = speed e^{-kt} / (1 + (c speed / k)(1 - e^{-kt})), and the
    displacement is speed t - (1/c) ln(1 + (c speed / k)(1 - e^{-kt}))."""
    k, c = d_l / (mass + added), d_q / (mass + added)
    g = 1.0 + c * speed / k * (1.0 - math.exp(-k * t))
    w = speed * math.exp(-k * t) / g
    return speed - w, speed * t - math.log(g) / c


@pytest.mark.parametrize("direction_deg, axis", [(0.0, 0), (90.0, 1)])
def test_a_known_current_drifts_a_passive_vehicle_as_the_closed_form(direction_deg, axis):
    """Level, heading 0, at rest, all thrusters off, current 0.2 m/s along x (surge
    coefficients) or y (sway coefficients): 40 control steps (2 s) of the env."""
    speed, steps = 0.2, 40
    env = gym.make("Kambara-DepthHeading-v0", plant="hydrodynamic", observation="truth",
                   current={"model": "constant", "speed": speed,
                            "direction_deg": direction_deg})
    state0 = np.zeros(12)
    state0[4] = 1.0
    env.reset(seed=0, options={"initial_state": state0})
    for _ in range(steps):
        _, _, terminated, _, info = env.step(np.zeros(5))
        assert not terminated
    s = info["state"]
    t = steps * env.unwrapped.dt
    hp, m = HydroParams.from_yaml(DEFAULT_HYDRO), VehicleParams.thesis().mass
    v, d = drift_closed_form(t, speed, m, hp.added_mass[axis, axis],
                             hp.linear_damping[axis], hp.quadratic_damping[axis])
    pos, vel = (0, 1) if axis == 0 else (2, 3)
    assert s[pos] == pytest.approx(d, rel=1e-7)
    assert s[vel] == pytest.approx(v, rel=1e-7)
    assert 0.3 * speed * t < d < speed * t        # the water has not yet carried it along
    other = [i for i in range(12) if i not in (pos, vel, 4)]
    np.testing.assert_allclose(s[other], 0.0, atol=1e-12)
    assert s[4] == pytest.approx(1.0, abs=1e-12)
