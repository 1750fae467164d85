"""The hydrodynamic parameters (file, sources, errors), the Gauss-Markov current (statistics
from a seeded Generator) and the env's plant selection."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from kambara_env.envs.env import KambaraEnv
from kambara_env.vehicle.hydro_params import CurrentParams, HydroParams
from kambara_env.vehicle.hydro_plant import DEFAULT_HYDRO, HydroPlant, gauss_markov_step
from kambara_env.vehicle.params import VehicleParams

BLUEROV2_MASS = 13.5
BLUEROV2_ADDED = [6.36, 7.12, 18.68, 0.189, 0.135, 0.222]
BLUEROV2_QUAD = [141, 217, 190, 1.19, 0.47, 1.5]


def test_file_values_are_the_stated_scaling_of_the_bluerov2_set():
    """Added mass x k^3 (k^5 for rotation), quadratic damping x k^2 (k^5), k from the mass
    ratio; linear damping, r_g, r_b and B/W are the thesis'."""
    hp = HydroParams.from_yaml(DEFAULT_HYDRO)
    p = VehicleParams.thesis()
    k = (p.mass / BLUEROV2_MASS) ** (1 / 3)
    powers_added = np.array([3, 3, 3, 5, 5, 5])
    powers_quad = np.array([2, 2, 2, 5, 5, 5])
    # the file gives 4-5 significant digits
    np.testing.assert_allclose(np.diag(hp.added_mass), BLUEROV2_ADDED * k**powers_added,
                               rtol=5e-4)
    np.testing.assert_allclose(hp.quadratic_damping, BLUEROV2_QUAD * k**powers_quad, rtol=5e-4)
    assert hp.linear_damping == (p.mu_x, p.mu_y, p.mu_z, p.mu_phi, p.mu_theta, p.mu_psi)
    assert hp.r_g == (0.0, 0.0, 0.0) and hp.r_b == (0.0, 0.0, -p.l6)
    assert hp.buoyancy_ratio == 1.0
    # the length scale agrees with the thesis' geometry: width across T1/T2 vs 0.575 m
    assert (2 * p.l2 + 2 * p.r_motor) / 0.575 == pytest.approx(k, rel=0.02)


def _file(tmp_path, **changes):
    data = yaml.safe_load(Path(DEFAULT_HYDRO).read_text())
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    path = tmp_path / "hydro.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("changes, message", [
    (dict(added_mass=[51.8, 58.0, -1.0, 6.2, 4.5, 7.3]), "'added_mass' is not positive definite"),
    (dict(added_mass=[[1.0 if i == j else 0.0 for j in range(6)] for i in range(5)]),
     "'added_mass'"),
    (dict(linear_damping=[10, -1, 10, 10, 10, 10]), "'linear_damping' is not positive"),
    (dict(linear_damping=[0] * 6, quadratic_damping=[1, 1, 0, 1, 1, 1]),
     "'linear_damping + quadratic_damping' is not positive definite"),
    (dict(r_b=None), "missing key(s) ['r_b']"),
    (dict(r_g=[0, 0]), "'r_g'"),
    (dict(drag=1), "unknown key(s) ['drag']"),
    (dict(randomize={"added_mass_scale": [1.2, 0.8]}), "'added_mass_scale'"),
])
def test_bad_files_name_the_file_and_key(tmp_path, changes, message):
    path = _file(tmp_path, **changes)
    with pytest.raises(ValueError) as err:
        HydroParams.from_yaml(path)
    assert str(path) in str(err.value) and message in str(err.value)


@pytest.mark.parametrize("data, message", [
    (dict(model="gauss_markov", time_constant=-5.0), "'time_constant' = -5.0"),
    (dict(model="constant", speed=float("nan")), "'speed' = nan"),
    (dict(model="constant", speed=float("inf")), "'speed' = inf"),
    (dict(model="tidal"), "'model' = 'tidal'"),
    (dict(speed_std=-0.1), "'speed_std' = -0.1"),
    (dict(knots=2), "unknown key(s) ['knots']"),
])
def test_bad_current_names_the_key(data, message):
    with pytest.raises(ValueError, match="current") as err:
        CurrentParams.from_dict(data, source="env.yaml: 'current'")
    assert message in str(err.value) and "env.yaml" in str(err.value)


def test_gauss_markov_current_has_the_stated_mean_std_and_correlation_time():
    """Least squares of x[k+1] - mean on x[k] - mean estimates exp(-dt/tau)."""
    c = CurrentParams(model="gauss_markov", speed=0.4, speed_std=0.1, direction_deg=30.0,
                      direction_std_deg=15.0, time_constant=4.0)
    plant = HydroPlant(HydroParams.from_yaml(DEFAULT_HYDRO), c)
    rng = np.random.default_rng(7)
    plant.reset(VehicleParams.thesis(), rng)
    dt, n = 0.1, 200_000
    speed, direction = np.empty(n), np.empty(n)
    for i in range(n):
        plant.advance_current(dt, rng)
        speed[i], direction[i] = plant.speed, plant.direction
    np.testing.assert_allclose(plant.current, [plant.speed * math.cos(plant.direction),
                                               plant.speed * math.sin(plant.direction), 0.0])
    for x, mean, std in ((speed, 0.4, 0.1), (direction, math.radians(30), math.radians(15))):
        # standard error of the mean of an OU process over T = n dt: std sqrt(2 tau / T)
        assert abs(x.mean() - mean) < 4 * std * math.sqrt(2 * 4.0 / (n * dt))
        assert x.std() == pytest.approx(std, rel=0.05)
        d = x - mean
        a_hat = (d[:-1] @ d[1:]) / (d[:-1] @ d[:-1])
        assert -dt / math.log(a_hat) == pytest.approx(4.0, rel=0.08)


def test_gauss_markov_step_is_the_exact_discretisation():
    a = math.exp(-0.5 / 2.0)
    assert gauss_markov_step(1.0, 0.2, 0.3, 2.0, 0.5, 0.0) == pytest.approx(0.2 + a * 0.8)
    assert gauss_markov_step(0.2, 0.2, 0.3, 2.0, 0.5, 1.0) == pytest.approx(
        0.2 + 0.3 * math.sqrt(1 - a * a))


def _run(n=40, seed=3, **kwargs):
    env = KambaraEnv(task="DepthHeading", observation="filtered", **kwargs)
    env.reset(seed=seed)
    rng = np.random.default_rng(0)
    states, obs = [], []
    for _ in range(n):
        o, *_, info = env.step(rng.uniform(-0.3, 0.3, 5).astype(np.float32))
        states.append(info["state"])
        obs.append(o)
    return env, np.array(states), np.array(obs)


def test_thesis_plant_is_the_default_and_unchanged():
    _, s_default, o_default = _run()
    env, s_thesis, o_thesis = _run(plant="thesis")
    assert env.hydro_plant is None
    np.testing.assert_array_equal(s_default, s_thesis)
    np.testing.assert_array_equal(o_default, o_thesis)


def test_hydrodynamic_plant_differs_and_the_filter_keeps_the_thesis_model():
    _, s_thesis, _ = _run()
    env, s_hydro, _ = _run(plant="hydrodynamic")
    assert env.hydro_plant is not None
    assert np.abs(s_hydro - s_thesis).max() > 1e-3
    # the filter predicts with the thesis' vehicle, not with the hydrodynamic plant
    assert env.estimator.params == VehicleParams.thesis()


def test_env_current_carries_a_passive_vehicle():
    env = KambaraEnv(task="DepthHeading", observation="truth", plant="hydrodynamic",
                     current={"model": "constant", "speed": 0.3, "direction_deg": 90.0},
                     max_depth=10.0)
    state = np.zeros(12)
    state[4] = 1.5
    env.reset(seed=0, options={"initial_state": state})
    for _ in range(400):
        *_, info = env.step(np.zeros(5, np.float32))
    np.testing.assert_allclose(env.hydro_plant.current, [0.0, 0.3, 0.0], atol=1e-15)
    assert info["state"][3] == pytest.approx(0.3, abs=0.01)  # +y (east), within 3 %
    assert abs(info["state"][1]) < 0.01


def test_env_randomizes_the_current_per_episode_and_rejects_bad_settings():
    env = KambaraEnv(plant="hydrodynamic", current={"model": "constant"},
                     randomize={"current_speed": [0.1, 0.5], "current_direction_deg": [0, 360],
                                "hydro": True})
    seen = set()
    for seed in range(3):
        env.reset(seed=seed)
        speed = float(np.linalg.norm(env.hydro_plant.current))
        assert 0.1 <= speed <= 0.5
        seen.add(round(speed, 6))
        m_a = env.hydro_plant.episode_hydro.added_mass[0, 0]
        assert 0.7 * 51.822 <= m_a <= 1.3 * 51.822
    assert len(seen) == 3
    with pytest.raises(ValueError, match="plant='hydrodynamic' only"):
        KambaraEnv(randomize={"current_speed": [0.1, 0.5]})
    with pytest.raises(ValueError, match="'plant' = 'fossen'"):
        KambaraEnv(plant="fossen")
    with pytest.raises(ValueError, match="'time_constant' = 0"):
        KambaraEnv(plant="hydrodynamic", current={"model": "gauss_markov", "time_constant": 0})


def test_hydro_file_by_name_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from kambara_env.vehicle.hydro_plant import load_hydro

    by_name, by_path = load_hydro("kambara_hydro"), load_hydro("configs/vehicle/kambara_hydro.yaml")
    np.testing.assert_array_equal(by_name.added_mass, by_path.added_mass)
    assert by_name.quadratic_damping == by_path.quadratic_damping != (0.0,) * 6
    with pytest.raises(ValueError, match="kambara_hydro"):
        load_hydro("no_such_file")


def test_compiled_hydrodynamic_step_is_the_python_path_bit_for_bit():
    """The compiled step (single env, and vehicle i of the vector env) against the readable
    Python path of the same seed: the Gauss-Markov current drawn from the same Generator,
    over episodes long enough to refill the current's normals (256 steps), with resets."""
    from kambara_env.envs.vector_env import KambaraVectorEnv

    kw = dict(task="DepthHeading", observation="filtered_uncertainty", plant="hydrodynamic",
              current={"model": "gauss_markov", "speed": 0.3, "speed_std": 0.1,
                       "direction_deg": 40.0, "direction_std_deg": 20.0, "time_constant": 5.0},
              randomize={"hydro": True, "current_speed": [0.1, 0.4]})
    vec = KambaraVectorEnv(num_envs=2, compiled=True, **kw)
    single = KambaraEnv(**kw)
    python = KambaraEnv(**kw)
    python._compiled_why = "the reference"  # the Python step: plant, current, sensors
    assert single._compiled_why is None and vec.fallback_reason is None
    rng = np.random.default_rng(0)
    for episode in range(2):
        vec.reset(seed=[4 + 10 * episode, 5 + 10 * episode])
        single.reset(seed=5 + 10 * episode)
        python.reset(seed=5 + 10 * episode)
        for k in range(300):
            a = rng.uniform(-0.4, 0.4, 5).astype(np.float32)
            rs, rp = single.step(a), python.step(a)
            rv = vec.step(np.stack([a, a]))
            for key in ("state", "estimate", "estimate_std", "thrust"):
                np.testing.assert_array_equal(rs[4][key], rp[4][key], err_msg=f"{k} {key}")
                np.testing.assert_array_equal(rv[4][key][1], rs[4][key], err_msg=f"{k} {key}")
            np.testing.assert_array_equal(rs[0], rp[0])
            np.testing.assert_array_equal(rv[0][1], rs[0])
            assert rs[1] == rp[1] == rv[1][1] and rs[2] == rp[2] == rv[2][1]
            np.testing.assert_array_equal(single.hydro_plant.current, python.hydro_plant.current)
            np.testing.assert_array_equal(vec.envs[1].hydro_plant.current,
                                          single.hydro_plant.current)
            if rs[2]:
                break
        assert k > 256 or rs[2]
    assert single.hydro_plant.speed != single.hydro_plant.mean_speed  # it moved
