"""The task scores (kambara_env.envs.tasks) against the formulas of their docstrings."""

import math

import numpy as np
import pytest

from kambara_env.envs.tasks import (
    DepthHeading,
    StationKeeping,
    Waypoint,
    action_cost,
    out_of_bounds,
)


def _state(x=0.0, y=0.0, z=1.0, psi=0.0, dphi=0.0, dtheta=0.0, dpsi=0.0, phi=0.0, theta=0.0):
    s = np.zeros(12)
    s[0], s[2], s[4], s[6], s[7], s[8], s[9], s[10], s[11] = (x, y, z, phi, dphi, theta,
                                                             dtheta, psi, dpsi)
    return s


def test_action_cost_is_the_mean_square_of_the_clipped_command():
    a = np.array([0.5, -2.0, 0.0, 1.5, -0.1])  # clipped: 0.5, -1, 0, 1, -0.1
    assert action_cost(a) == pytest.approx(0.02 * (0.25 + 1 + 0 + 1 + 0.01) / 5, rel=1e-15)


def test_station_keeping_reward_and_tolerance():
    task = StationKeeping()
    task.reset(np.random.default_rng(0), target=[1.0, 2.0, 1.5, 3.0])
    s = _state(x=1.3, y=2.4, z=1.5, psi=-3.0)  # d = 0.5 m, heading error 6 - 2 pi
    a = np.full(5, 0.2)
    e_psi = 6.0 - 2.0 * math.pi
    expected = 0.6 * math.exp(-1.0) + 0.4 * math.exp(-(e_psi / 0.35) ** 2) - 0.02 * 0.04
    assert task.reward(s, a) == pytest.approx(expected, rel=1e-12)
    assert not task.within_tolerance(s)  # 0.5 m > 0.25 m
    assert task.within_tolerance(_state(x=1.1, y=2.1, z=1.5, psi=3.1))


def test_depth_heading_reward_with_rates():
    task = DepthHeading()
    task.reset(np.random.default_rng(0), target=[2.0, 0.5])
    s = _state(z=1.7, psi=0.3, dphi=0.1, dtheta=-0.2, dpsi=0.3)
    expected = (0.6 * math.exp(-1.0) + 0.4 * math.exp(-(0.2 / 0.35) ** 2)
                - 0.01 * (0.01 + 0.04 + 0.09))
    assert task.reward(s, np.zeros(5)) == pytest.approx(expected, rel=1e-12)
    assert task.within_tolerance(_state(z=1.95, psi=0.5 + math.radians(4.0)))
    assert not task.within_tolerance(_state(z=1.95, psi=0.5 + math.radians(6.0)))


def test_waypoint_progress_bonus_and_success():
    task = Waypoint()
    task.reset(np.random.default_rng(0), target=[[3.0, 4.0, 1.0], [3.0, 4.0, 2.0]])
    task.update(_state())  # 5 m from the first waypoint
    assert task.reward(_state(x=0.6, y=0.8), np.zeros(5)) == pytest.approx(1.0)
    # 4 m -> 0.3 m from the first waypoint: reached (+5); then 0.7 m from the second
    near = _state(x=3.0, y=4.0, z=1.3)
    assert task.reward(near, np.zeros(5)) == pytest.approx(4.0 - 0.3 + 5.0)
    assert task.index == 1 and not task.done_success
    assert task.reward(_state(x=3.0, y=4.0, z=1.9), np.zeros(5)) == pytest.approx(
        0.7 - 0.1 + 5.0)  # 0.7 m -> 0.1 m from the last one: success
    assert task.done_success and task.index == 1


def test_out_of_bounds():
    lim = math.radians(60.0)
    assert not out_of_bounds(_state(z=1.0), 3.0, lim)
    assert out_of_bounds(_state(z=-0.01), 3.0, lim)
    assert out_of_bounds(_state(z=3.01), 3.0, lim)
    assert out_of_bounds(_state(phi=1.1), 3.0, lim)
    assert out_of_bounds(_state(theta=-1.1), 3.0, lim)
