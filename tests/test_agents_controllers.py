"""Classical controllers hold depth and heading (truth and filtered) and hold station
with the positioning suite. Tolerances are stated next to each test."""

import math

import gymnasium as gym
import numpy as np
import pytest

import kambara_env  # noqa: F401
from agents.controllers import Allocator, PIDAxis, allocation_matrix
from agents.registry import make_controller
from kambara_env.vehicle.params import VehicleParams


def _run(env_id, controller, observation, seed, options, sensors="thesis", steps=600):
    env = gym.make(env_id, observation=observation, sensors=sensors,
                   max_episode_steps=steps)
    ctrl = make_controller(controller, env)
    obs, info = env.reset(seed=seed, options=options)
    ctrl.reset(seed)
    log = []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(ctrl.act(obs, info))
        s, ref = info["state"], env.unwrapped.task.reference()
        e_psi = math.degrees((ref.heading - s[10] + math.pi) % (2 * math.pi) - math.pi)
        d = float(np.linalg.norm(ref.position - s[[0, 2, 4]]))
        log.append((ref.position[2] - s[4], e_psi, d))
        assert not term, "episode terminated (surface, depth or attitude limit)"
        if trunc:
            break
    return np.array(log)


DEPTH_START = np.zeros(12)
DEPTH_START[4], DEPTH_START[10] = 1.0, 0.3          # 1.0 m deep, heading 17 deg


@pytest.mark.parametrize("controller", ["pid", "lqg"])
@pytest.mark.parametrize("observation", ["truth", "filtered"])
def test_depth_heading_hold(controller, observation):
    # Target: 1.8 m and -60 deg from 1.0 m and +17 deg (0.8 m and 77 deg steps). After
    # 15 s the controller must stay within half the task tolerance (0.1 m, 5 deg):
    # |e_z| < 0.05 m and |e_psi| < 2.5 deg at every step of the last 15 s. The thesis
    # suite observes depth (2 mm noise) and heading (TCM2, 0.13 deg) directly, so the
    # filtered estimate is good to ~1 mm and ~0.1 deg and must meet the same bounds.
    for seed in (0, 1):
        log = _run("Kambara-DepthHeading-v0", controller, observation, seed,
                   {"initial_state": DEPTH_START, "target": [1.8, -1.05]})
        late = log[300:]
        assert np.max(np.abs(late[:, 0])) < 0.05, (controller, observation, seed)
        assert np.max(np.abs(late[:, 1])) < 2.5, (controller, observation, seed)


STATION_START = np.zeros(12)
STATION_START[[0, 2, 4, 10]] = [0.4, -0.3, 1.2, 0.35]


@pytest.mark.parametrize("controller", ["pid", "lqg"])
def test_station_keeping_positioning_suite(controller):
    # From 0.5 m horizontal and 0.3 m vertical off a pose at 1.5 m depth, heading 0, with
    # 20 deg of heading error: the vehicle has no sway thruster, so it must turn, drive
    # and turn back (guidance). With the positioning suite (USBL 0.1 m at 1 Hz, DVL)
    # the filtered position is good to a few cm, so in the last 10 s of 45 s the true
    # distance must stay below the task tolerance (0.25 m) on average and at the end,
    # and the heading within 10 deg (the task's tolerance) at the end.
    log = _run("Kambara-StationKeeping-v0", controller, "filtered", 0,
               {"initial_state": STATION_START, "target": [0.0, 0.0, 1.5, 0.0]},
               sensors="positioning", steps=900)
    late = log[-200:]
    assert late[:, 2].mean() < 0.25 and log[-1, 2] < 0.25, controller
    assert abs(log[-1, 1]) < 10.0, controller


def test_station_keeping_thesis_suite_drifts():
    # The contrast: with the thesis suite x and y are unobservable (docs/thesis.md slip 5),
    # so the same controller holds the *estimate* but not the truth. The horizontal
    # estimation error starts as a P0 draw (0.3 m std per axis) and only drifts from
    # there (nothing measures x or y, so their sigma never falls below its initial
    # 0.3 m): after 30 s it averages past the task tolerance (0.25 m), inside the
    # filter's own sigma bound in every seed, and the true distance to the target
    # averages past the tolerance too (with positioning it stays below it). (With the
    # old white process noise, LEGACY, the error also drifted past 0.25 m in every
    # seed; with none, seed 1 keeps its 0.20 m initial draw.)
    late_true, late_err = [], []
    for seed in range(3):
        env = gym.make("Kambara-StationKeeping-v0", observation="filtered", sensors="thesis",
                       max_episode_steps=600)
        ctrl = make_controller("lqg", env)
        obs, info = env.reset(seed=seed, options={"initial_state": STATION_START,
                                                  "target": [0.0, 0.0, 1.5, 0.0]})
        ctrl.reset(seed)
        true_d, err = [], []
        for _ in range(600):
            obs, _, term, _, info = env.step(ctrl.act(obs, info))
            assert not term
            true_d.append(math.hypot(info["state"][0], info["state"][2]))
            err.append(math.hypot(*info["estimation_error"][[0, 2]]))
        sigma = info["estimate_std"][[0, 2]]
        late_true.append(np.mean(true_d[-100:]))
        late_err.append(np.mean(err[-100:]))
        assert sigma.min() >= 0.3, (seed, sigma)
        # |e|^2 / sigma^2 ~ chi2(2): P(|e| > 3.5 sigma) = exp(-3.5^2 / 2) = 0.2 %
        assert err[-1] < 3.5 * sigma.max(), seed
    assert np.mean(late_err) > 0.25, late_err
    assert np.mean(late_true) > 0.25, late_true  # 0.27 (0.3+ with LEGACY's drift)


def test_allocation_inverts_geometry_and_prioritises_moments():
    p = VehicleParams.thesis()
    alloc = Allocator(p)
    wrench = np.array([5.0, 10.0, 1.0, -2.0, 3.0])
    np.testing.assert_allclose(allocation_matrix(p) @ alloc.thrusts(wrench), wrench, atol=1e-9)
    big = alloc.thrusts([0.0, 500.0, 0.0, 0.0, 0.0])      # heave far past the limits
    assert np.all(big <= 20.0 + 1e-9) and np.all(big >= -15.0 - 1e-9)
    cmd = alloc.commands([10.0, -7.5, 0.0, 20.0, -15.0])
    np.testing.assert_allclose(cmd, [0.51, -0.51, 0.0, 1.0, -1.0], atol=1e-6)


def test_pid_anti_windup():
    axis = PIDAxis(kp=10.0, ki=5.0, kd=0.0, i_limit=2.0, out_limit=3.0, i_zone=math.inf)
    for _ in range(1000):                   # saturated for 50 s: integral must not grow
        out = axis(1.0, 0.0, 0.05)
    assert out == 3.0 and axis.integral == 0.0
    axis = PIDAxis(kp=0.1, ki=5.0, kd=0.0, i_limit=2.0, out_limit=30.0)
    for _ in range(1000):
        axis(1.0, 0.0, 0.05)
    assert axis.integral * axis.ki == pytest.approx(2.0)   # clamped at i_limit


def test_random_and_zero_controllers_are_seeded():
    env = gym.make("Kambara-DepthHeading-v0")
    r = make_controller("random", env)
    r.reset(3)
    a = [r.act(None) for _ in range(3)]
    r.reset(3)
    b = [r.act(None) for _ in range(3)]
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a) <= 1.0)
    assert not np.any(make_controller("zero", env).act(np.zeros(14)))
