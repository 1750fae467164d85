"""The tasks' rewards, tolerances and episode ends, the attitude limit and the body-frame
observation, each against numbers worked out by hand for pinned states.

The pinned states are chosen so the hand computation is short: a distance of 0.5 m and a
heading error of 0.35 rad make both Gaussian terms e^-1, and so on. The expected values
are written as the arithmetic a person does, not as calls into the code under test.
"""

import math

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.observation import task_observation
from kambara_env.envs.tasks import DepthHeading, Reference, StationKeeping, Waypoint
from tests._hand import rotation_section_2_1_2

E1 = math.exp(-1.0)
RNG = np.random.default_rng(0)  # only for Task.reset's unused draws when a target is pinned


def _state(x=0.0, dx=0.0, y=0.0, dy=0.0, z=0.0, dz=0.0, phi=0.0, dphi=0.0, theta=0.0,
           dtheta=0.0, psi=0.0, dpsi=0.0):
    return np.array([x, dx, y, dy, z, dz, phi, dphi, theta, dtheta, psi, dpsi], dtype=float)


def _station(target=(1.0, 2.0, 1.5, 0.5)):
    task = StationKeeping()
    task.reset(RNG, target)
    return task


# ---- StationKeeping ------------------------------------------------------------------
def test_station_keeping_reward_at_pinned_states():
    task = _station()
    zero = np.zeros(5)
    # on target: 0.6 + 0.4 = 1
    assert task.reward(_state(x=1.0, y=2.0, z=1.5, psi=0.5), zero) == pytest.approx(1.0, abs=1e-15)
    # 0.3, -0.4, 0 m off (a 3-4-5 triangle: d = 0.5 m) and psi 0.35 rad short of the
    # target: both terms e^-1, so 0.6/e + 0.4/e = 1/e; commands 0.5 on every thruster
    # cost 0.02 * 0.25 = 0.005.
    s = _state(x=1.3, y=1.6, z=1.5, psi=0.15)
    assert task.reward(s, np.full(5, 0.5)) == pytest.approx(E1 - 0.005, abs=1e-14)
    # d = 1.0 m straight down (z only) and the heading on target: 0.6 e^-4 + 0.4;
    # commands (1, -1, 0, 0, 0): mean square 2/5, cost 0.008.
    s = _state(x=1.0, y=2.0, z=2.5, psi=0.5)
    assert task.reward(s, np.array([1.0, -1.0, 0, 0, 0])) == pytest.approx(
        0.6 * math.exp(-4.0) + 0.4 - 0.008, abs=1e-14)


def test_station_keeping_heading_error_wraps_across_pi():
    # target 3.0 rad, psi -3.0 rad: the short way round is 2 pi - 6 = 0.2832 rad
    task = _station((0.0, 0.0, 1.0, 3.0))
    e = 2.0 * math.pi - 6.0
    s = _state(z=1.0, psi=-3.0)
    assert task.reward(s, np.zeros(5)) == pytest.approx(0.6 + 0.4 * math.exp(-(e / 0.35) ** 2),
                                                        abs=1e-14)
    assert not task.within_tolerance(s)           # 16.2 deg > 10 deg
    task = _station((0.0, 0.0, 1.0, 3.1))
    assert task.within_tolerance(_state(z=1.0, psi=-3.1))   # 2 pi - 6.2 = 0.083 rad = 4.8 deg


@pytest.mark.parametrize("offset, heading_err_deg, inside", [
    ((0.24, 0.0, 0.0), 0.0, True),
    ((0.0, 0.26, 0.0), 0.0, False),        # y counts: 0.26 m > 0.25 m
    ((0.0, 0.0, -0.26), 0.0, False),       # z counts too
    ((0.15, 0.15, 0.1), 0.0, True),        # sqrt(0.055) = 0.2345 m
    ((0.15, 0.15, 0.15), 0.0, False),      # sqrt(0.0675) = 0.2598 m
    ((0.0, 0.0, 0.0), 9.9, True),
    ((0.0, 0.0, 0.0), -10.1, False),
])
def test_station_keeping_tolerance(offset, heading_err_deg, inside):
    task = _station()
    s = _state(x=1.0 + offset[0], y=2.0 + offset[1], z=1.5 + offset[2],
               psi=0.5 - math.radians(heading_err_deg))
    assert task.within_tolerance(s) == inside


# ---- DepthHeading --------------------------------------------------------------------
def test_depth_heading_reward_at_pinned_states():
    task = DepthHeading()
    task.reset(RNG, [2.0, -1.0])
    # 0.3 m shallow of the target (e_z / 0.3 = 1), heading on target, rates (0.1, 0.2,
    # 0.2) rad/s: |w|^2 = 0.09, damping 0.01 * 0.09; x and y do not matter.
    s = _state(x=40.0, y=-7.0, z=1.7, psi=-1.0, dphi=0.1, dtheta=0.2, dpsi=0.2)
    assert task.reward(s, np.zeros(5)) == pytest.approx(0.6 * E1 + 0.4 - 0.0009, abs=1e-14)
    # on depth, heading 0.35 rad off, no rates, commands 0.5 everywhere: 0.6 + 0.4/e - 0.005
    s = _state(z=2.0, psi=-0.65)
    assert task.reward(s, np.full(5, 0.5)) == pytest.approx(0.6 + 0.4 * E1 - 0.005, abs=1e-14)


@pytest.mark.parametrize("dz, heading_err_deg, inside", [
    (0.099, 0.0, True), (-0.101, 0.0, False), (0.0, 4.9, True), (0.0, -5.1, False),
    (0.05, 4.0, True),
])
def test_depth_heading_tolerance(dz, heading_err_deg, inside):
    task = DepthHeading()
    task.reset(RNG, [2.0, -1.0])
    s = _state(x=3.0, y=3.0, z=2.0 + dz, psi=-1.0 - math.radians(heading_err_deg))
    assert task.within_tolerance(s) == inside


# ---- Waypoint ------------------------------------------------------------------------
def test_waypoint_progress_bonus_and_success():
    task = Waypoint()
    task.reset(RNG, [[3.0, 4.0, 1.5], [3.0, 4.0, 3.5], [3.0, 10.0, 3.5]])
    start = _state(z=1.5)
    task.update(start)                      # first distance: |(3, 4, 0)| = 5 m
    # 1 m closer along the line (to (0.6, 0.8, 1.5)): progress 1 m; commands 0.5: -0.005
    s = _state(x=0.6, y=0.8, z=1.5)
    task.update(s)
    assert task.reward(s, np.full(5, 0.5)) == pytest.approx(1.0 - 0.005, abs=1e-14)
    assert task.index == 0 and not task.within_tolerance(s)
    # moving away costs: back to the start is -1 m
    task.update(start)
    assert task.reward(start, np.zeros(5)) == pytest.approx(-1.0, abs=1e-14)
    # 0.4 m from the first waypoint (inside the 0.5 m radius): progress 5 - 0.4 = 4.6 m,
    # +5 bonus, and the next waypoint (2 m below the first) becomes current.
    s = _state(x=3.0, y=4.0, z=1.1)
    assert task.within_tolerance(s)
    task.update(s)
    assert task.reward(s, np.zeros(5)) == pytest.approx(4.6 + 5.0, abs=1e-12)
    assert task.index == 1 and not task.done_success
    # the progress now counts towards waypoint 2, from its distance at the switch (2.4 m)
    s = _state(x=3.0, y=4.0, z=3.1)
    task.update(s)
    assert task.reward(s, np.zeros(5)) == pytest.approx(2.0 + 5.0, abs=1e-12)
    assert task.index == 2 and not task.done_success
    # the last waypoint was |(0, 6, 0.4)| m away at that switch; reaching it (0.3 m
    # short) ends the task with success
    s = _state(x=3.0, y=9.7, z=3.5)
    task.update(s)
    assert task.reward(s, np.zeros(5)) == pytest.approx(math.sqrt(36.16) - 0.3 + 5.0,
                                                        abs=1e-12)
    assert task.done_success and task.index == 2


def test_waypoint_reference_heading_points_at_the_current_waypoint():
    task = Waypoint()
    task.reset(RNG, [[-2.0, 2.0, 1.0], [0.0, 0.0, 1.0]])
    task.update(_state(z=1.5))
    ref = task.reference()
    assert ref.heading == pytest.approx(0.75 * math.pi)  # towards (-1, +1): 135 deg
    np.testing.assert_array_equal(ref.position, [-2.0, 2.0, 1.0])


# ---- the attitude limit --------------------------------------------------------------
# From rest, the restoring moment M g l6 sin(angle) / I (M g l6 / I = 16.3 rad/s^2 in
# roll, 15.4 in pitch) pulls the angle back by about (1/2) (M g l6 / I) sin(angle) dt^2,
# 1.0 deg at 60 deg in one 0.05 s step; a rate of 1 rad/s carries it 2.9 deg further.
@pytest.mark.parametrize("axis", ["phi", "theta"])
@pytest.mark.parametrize("start_deg, rate, limit_deg, expected", [
    (62.5, 0.0, None, True),     # about 61.5 deg after the step: past 60 deg
    (60.5, 0.0, None, False),    # falls back inside (about 59.5 deg)
    (59.0, 1.0, None, True),     # 59 + 2.9 - 1.0: about 60.8 deg
    (-62.5, 0.0, None, True),    # both signs
    (32.0, 0.0, 30.0, True),     # a configured limit (0.5 deg fall-back at 30 deg)
    (28.0, 1.0, 30.0, True),
    (28.0, 0.0, 30.0, False),
])
def test_attitude_limit_terminates(axis, start_deg, rate, limit_deg, expected):
    kwargs = {} if limit_deg is None else {"attitude_limit_deg": limit_deg}
    env = KambaraEnv(task="DepthHeading", observation="truth", **kwargs)
    s = _state(z=1.5, **{axis: math.radians(start_deg), f"d{axis}": rate * np.sign(start_deg)})
    env.reset(seed=0, options={"initial_state": s, "target": [1.5, 0.0]})
    _, _, terminated, truncated, info = env.step(np.zeros(5))
    angle_deg = math.degrees(info["state"][6 if axis == "phi" else 8])
    limit = 60.0 if limit_deg is None else limit_deg
    assert (abs(angle_deg) > limit) is expected   # the hand estimates above hold
    assert terminated is expected and not truncated


# ---- the body-frame observation ------------------------------------------------------
@pytest.mark.parametrize("horizontal", [True, False])
def test_task_observation_layout_against_an_explicit_rotation(horizontal):
    s = _state(x=1.0, dx=0.4, y=-2.0, dy=-0.2, z=1.2, dz=0.1, phi=0.3, dphi=0.05,
               theta=-0.2, dtheta=-0.04, psi=2.5, dpsi=0.3)
    ref = Reference(np.array([4.0, 2.0, 2.0]), -2.9, horizontal)
    obs = task_observation(s, ref)
    R = rotation_section_2_1_2(0.3, -0.2, 2.5)
    err_ground = np.array([3.0 if horizontal else 0.0, 4.0 if horizontal else 0.0, 0.8])
    velocity_ground = np.array([0.4, -0.2, 0.1])
    np.testing.assert_allclose(obs[0:3], R.T @ err_ground, atol=1e-6)   # float32
    np.testing.assert_allclose(obs[3:6], R.T @ velocity_ground, atol=1e-6)
    np.testing.assert_allclose(obs[6:8], [0.3, -0.2], atol=1e-7)
    e = -2.9 - 2.5                          # wraps to 2 pi - 5.4 = 0.8832 rad
    np.testing.assert_allclose(obs[8:10], [math.sin(2 * math.pi - 5.4),
                                           math.cos(2 * math.pi - 5.4)], atol=1e-7)
    assert obs[8] == pytest.approx(math.sin(e), abs=1e-7)
    np.testing.assert_allclose(obs[10:13], [0.05, -0.04, 0.3], atol=1e-7)
    assert obs[13] == pytest.approx(1.2, abs=1e-7)
    # the body-frame error keeps its length and, level and at heading 0, is the ground one
    assert np.linalg.norm(obs[0:3]) == pytest.approx(np.linalg.norm(err_ground), rel=1e-6)


def test_task_observation_cardinal_headings_by_hand():
    # Level, heading 90 deg (bow pointing along ground +y): a target 1 m along ground +y
    # is 1 m ahead (body +x); one along ground +x is 1 m to port (body -y, y starboard);
    # one 1 m deeper is body +z (down). Rolled 90 deg (starboard side down), ground down
    # is body +y; pitched 90 deg nose up, ground +x is body +z.
    ref = Reference(np.array([1.0, 2.0, 3.0]), 0.0, True)
    cases = [
        (_state(x=1.0, y=1.0, z=3.0, psi=math.pi / 2), [1.0, 0.0, 0.0]),
        (_state(x=0.0, y=2.0, z=3.0, psi=math.pi / 2), [0.0, -1.0, 0.0]),
        (_state(x=1.0, y=2.0, z=2.0, psi=math.pi / 2), [0.0, 0.0, 1.0]),
        (_state(x=1.0, y=2.0, z=2.0, phi=math.pi / 2), [0.0, 1.0, 0.0]),
        (_state(x=0.0, y=2.0, z=3.0, theta=math.pi / 2), [0.0, 0.0, 1.0]),
    ]
    for s, expected in cases:
        np.testing.assert_allclose(task_observation(s, ref)[0:3], expected, atol=1e-6)


# ---- the same numbers through a step of the single env and of the compiled vector env
# (which has its own copy of the rewards and the episode end). At rest, level and with
# no thrust the vehicle stays where it is (neutral buoyancy), so the reward after one
# step is the reward of the pinned state. Commands inside the 2 % deadband give no
# thrust but are still charged: 0.02 mean(a^2).
def _steps(kind, task, options, actions, **kwargs):
    """(rewards, terminated, states) of the steps ``actions`` from ``options``."""
    if kind == "single":
        env = KambaraEnv(task=task, observation="truth", **kwargs)
        env.reset(seed=0, options=options)
        out = [env.step(a) for a in actions]
        return ([o[1] for o in out], [o[2] for o in out], [o[4]["state"] for o in out])
    from kambara_env.envs.vector_env import KambaraVectorEnv

    venv = KambaraVectorEnv(num_envs=2, compiled=True, task=task, observation="truth",
                            **kwargs)
    venv.reset(seed=0, options=options)
    out = [venv.step(np.tile(a, (2, 1))) for a in actions]
    return ([o[1][0] for o in out], [bool(o[2][0]) for o in out],
            [o[4]["state"][0] for o in out])


DEADBAND = np.full(5, 0.019)          # mean square 0.019^2: cost 7.22e-6


@pytest.mark.parametrize("kind", ["single", "vector"])
def test_rewards_through_a_step_at_rest(kind):
    cost = 0.02 * 0.019**2
    s = _state(x=1.3, y=1.6, z=1.5, psi=0.15)     # d = 0.5 m, e_psi = 0.35 rad
    (r,), (term,), (end,) = _steps(kind, "StationKeeping",
                                   {"initial_state": s, "target": [1.0, 2.0, 1.5, 0.5]},
                                   [DEADBAND])
    np.testing.assert_allclose(end, s, atol=1e-15)
    assert r == pytest.approx(E1 - cost, abs=1e-12) and not term
    s = _state(x=5.0, y=-3.0, z=1.7, psi=-0.65)   # e_z = 0.3 m, e_psi = 0.35 rad
    (r,), _, _ = _steps(kind, "DepthHeading", {"initial_state": s, "target": [2.0, -1.0]},
                        [DEADBAND])
    assert r == pytest.approx(0.6 * E1 + 0.4 * E1 - cost, abs=1e-12)


@pytest.mark.parametrize("kind", ["single", "vector"])
def test_waypoint_bonus_and_success_through_steps(kind):
    # At rest between two waypoints 0.1 m apart: step 1 reaches the first (no progress,
    # +5), step 2 the second (+5) and ends the episode with success.
    rewards, terms, _ = _steps(kind, "Waypoint",
                               {"initial_state": _state(z=1.5),
                                "target": [[0.0, 0.0, 1.5], [0.1, 0.0, 1.5]]},
                               [np.zeros(5), np.zeros(5)])
    assert rewards == pytest.approx([5.0, 5.0], abs=1e-12)
    assert terms == [False, True]
    # 2 m from a single waypoint, at rest: no progress, no bonus, no end
    rewards, terms, _ = _steps(kind, "Waypoint", {"initial_state": _state(z=1.5),
                                                  "target": [[2.0, 0.0, 1.5]]},
                               [DEADBAND])
    assert rewards == pytest.approx([-0.02 * 0.019**2], abs=1e-15) and terms == [False]


@pytest.mark.parametrize("kind", ["single", "vector"])
@pytest.mark.parametrize("start_deg, limit_deg, expected", [
    (62.5, None, True), (60.5, None, False), (-62.5, None, True), (32.0, 30.0, True),
    (28.0, 30.0, False),
])
def test_attitude_limit_through_a_step(kind, start_deg, limit_deg, expected):
    kwargs = {} if limit_deg is None else {"attitude_limit_deg": limit_deg}
    for axis in ("theta", "phi"):
        s = _state(z=1.5, **{axis: math.radians(start_deg)})
        _, (term,), _ = _steps(kind, "DepthHeading", {"initial_state": s,
                                                      "target": [1.5, 0.0]},
                               [np.zeros(5)], **kwargs)
        assert term is expected, axis
