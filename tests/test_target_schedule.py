"""Mid-episode target changes (``target_schedule``, ``set_target``;
:mod:`kambara_env.envs.target_schedule`): the change lands at the documented step (the
reward against the task's formula written out here), the compiled step, the Python
reference step, the vector env and a copy agree bit for bit, and bad input is refused
naming the field, the value and what was expected."""

import copy
import math
import pickle

import numpy as np
import pytest

from kambara_env.envs.env import KambaraEnv
from kambara_env.envs.vector_env import KambaraVectorEnv

DT = 0.05
SCHEDULE = [{"time_s": 0.0, "depth_m": 1.0, "heading_deg": 0.0},
            {"time_s": 0.5, "depth_m": 2.0, "heading_deg": 90.0},
            {"time_s": 1.0, "heading_deg": -45.0}]


def _dh_reward(s, depth, heading, action):
    """DepthHeading's reward as its docstring states it (independent of tasks.py)."""
    e_z = depth - s[4]
    e_psi = (heading - s[10] + math.pi) % (2 * math.pi) - math.pi
    rates = s[7] ** 2 + s[9] ** 2 + s[11] ** 2
    a = np.clip(np.asarray(action, np.float64), -1, 1)
    return (0.6 * math.exp(-(e_z / 0.3) ** 2) + 0.4 * math.exp(-(e_psi / 0.35) ** 2)
            - 0.01 * rates - 0.02 * float(np.mean(a * a)))


def _actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-0.6, 0.6, (n, 5)).astype(np.float32)


def _run(env, actions, seed=4, options=None, hook=None):
    env.reset(seed=seed, options=options)
    out = []
    for k, a in enumerate(actions):
        if hook is not None:
            hook(env, k)
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info["state"].copy(), env.task.depth, env.task.heading))
    return out


@pytest.mark.parametrize("compiled", [True, False])
def test_schedule_changes_the_target_at_the_step_that_ends_at_its_time(compiled):
    env = KambaraEnv(task="DepthHeading", observation="truth", target_schedule=SCHEDULE)
    env.estimator.use_compiled = compiled
    env.reset(seed=4)
    assert (env.task.depth, env.task.heading) == (1.0, 0.0)  # the time-0 entry
    expect = {0.5: (2.0, math.pi / 2), 1.0: (2.0, -math.pi / 4)}
    depth, heading = 1.0, 0.0
    for a in _actions(24):
        _, r, _, _, info = env.step(a)
        t = round(info["time"], 9)
        depth, heading = expect.get(t, (depth, heading))
        assert (env.task.depth, env.task.heading) == (depth, heading), t
        assert r == pytest.approx(_dh_reward(info["state"], depth, heading, a), abs=1e-12)


def test_compiled_python_and_vector_steps_agree_bit_for_bit():
    actions = _actions(30)
    runs = []
    for compiled in (True, False):
        env = KambaraEnv(task="DepthHeading", observation="truth", target_schedule=SCHEDULE)
        env.estimator.use_compiled = compiled
        runs.append(_run(env, actions))
    vec = KambaraVectorEnv(num_envs=2, task="DepthHeading", observation="truth",
                           target_schedule=SCHEDULE)
    vec.reset(seed=3)  # vehicle 1: seed 4
    for k, a in enumerate(actions):
        obs, r, *_ = vec.step(np.stack([a, a]))
        for ref in runs:
            assert obs[1].tobytes() == ref[k][0].tobytes() and r[1] == ref[k][1], k
    for k, (a, b) in enumerate(zip(*runs, strict=True)):
        assert a[0].tobytes() == b[0].tobytes() and a[2].tobytes() == b[2].tobytes(), k
        assert a[1] == b[1] and a[3:] == b[3:], k


def test_reset_option_and_set_target_agree_between_the_paths():
    def hook(env, k):
        if k == 7:
            env.set_target(depth_m=0.8)

    actions = _actions(20, seed=1)
    sched = [{"time_s": 0.2, "heading_deg": 170.0}]
    runs = []
    for compiled in (True, False):
        env = KambaraEnv(task="DepthHeading", observation="truth")
        env.estimator.use_compiled = compiled
        runs.append(_run(env, actions, options={"target_schedule": sched}, hook=hook))
    for k, (a, b) in enumerate(zip(*runs, strict=True)):
        assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1] and a[3:] == b[3:], k
    assert runs[0][3][4] == pytest.approx(math.radians(170.0))
    assert runs[0][6][3] != 0.8 and runs[0][7][3] == 0.8  # from the step after the call
    # the obs' depth error (last entry: depth; the target error in body axes first)
    env = KambaraEnv(task="StationKeeping", observation="truth",
                     target_schedule=[{"time_s": 0.1, "x_m": 3.0, "y_m": -1.0}])
    env.reset(seed=0, options={"target": [0.0, 0.0, 1.5, 0.0]})
    env.step(np.zeros(5, np.float32))
    assert env.task.position.tolist() == [0.0, 0.0, 1.5]
    env.step(np.zeros(5, np.float32))
    assert env.task.position.tolist() == [3.0, -1.0, 1.5]


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_continues_the_schedule(how):
    env = KambaraEnv(task="DepthHeading", observation="truth", target_schedule=SCHEDULE)
    env.reset(seed=2)
    actions = _actions(30)
    for a in actions[:6]:
        env.step(a)
    twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    for a in actions[6:]:
        ra, rb = env.step(a), twin.step(a)
        assert ra[0].tobytes() == rb[0].tobytes() and ra[1] == rb[1]
        assert (env.task.depth, env.task.heading) == (twin.task.depth, twin.task.heading)
    assert env.task.heading == -math.pi / 4


@pytest.mark.parametrize("schedule, words", [
    ([{"time_s": 1.0, "depth": 2.0}], ["unknown key", "'depth'", "depth_m"]),
    ([{"depth_m": 2.0}], ["no 'time_s'"]),
    ([{"time_s": 1.0, "depth_m": -0.5}], ["'depth_m' = -0.5", "[0, 1000]"]),
    ([{"time_s": 1.0, "heading_deg": 400}], ["'heading_deg' = 400", "360"]),
    ([{"time_s": 2.0, "depth_m": 1.0}, {"time_s": 1.0, "depth_m": 2.0}],
     ["strictly increasing", "[2.0, 1.0]"]),
    ([{"time_s": float("nan"), "depth_m": 1.0}], ["'time_s' = nan", "finite"]),
    ([{"time_s": 1.0}], ["changes nothing", "depth_m"]),
    ({"time_s": 1.0}, ["expected a list"]),
    ([{"time_s": float(k), "depth_m": 1.0} for k in range(17)], ["17 entries", "16"]),
])
def test_bad_schedules_name_the_field_the_value_and_what_was_expected(schedule, words):
    with pytest.raises(ValueError) as err:
        KambaraEnv(task="DepthHeading", target_schedule=schedule)
    for w in words:
        assert w in str(err.value), (w, str(err.value))
    env = KambaraEnv(task="DepthHeading")
    with pytest.raises(ValueError, match="reset option"):
        env.reset(seed=0, options={"target_schedule": schedule})


def test_waypoint_and_set_target_refuse_what_they_cannot_do():
    with pytest.raises(ValueError, match="Waypoint.*no target change"):
        KambaraEnv(task="Waypoint", target_schedule=[{"time_s": 1.0, "depth_m": 1.0}])
    env = KambaraEnv(task="DepthHeading")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="set_target.*unknown key.*'x_m'"):
        env.set_target(x_m=1.0)
    with pytest.raises(ValueError, match="set_target.*'heading_deg' = inf"):
        env.set_target(heading_deg=math.inf)


def test_set_target_in_the_vector_env_keeps_the_scheduled_changes():
    """The vector env writes its tasks back only at resets: ``set_target`` mid-episode
    must start from the record's (scheduled) target, as the single env does."""
    actions = _actions(16, seed=2)

    def hook(env, k):
        if k == 12:
            env.set_target(heading_deg=10.0)

    single = _run(KambaraEnv(task="DepthHeading", observation="truth",
                             target_schedule=SCHEDULE[:2]), actions, hook=hook)
    vec = KambaraVectorEnv(num_envs=2, task="DepthHeading", observation="truth",
                           target_schedule=SCHEDULE[:2])
    vec.reset(seed=3)
    for k, a in enumerate(actions):
        if k == 12:
            vec.envs[1].set_target(heading_deg=10.0)
        obs, r, *_ = vec.step(np.stack([a, a]))
        assert obs[1].tobytes() == single[k][0].tobytes() and r[1] == single[k][1], k
    assert single[-1][3] == 2.0 and single[-1][4] == pytest.approx(math.radians(10.0))
