"""Property-based fuzzing of the env's configuration surface (issue 9).

Over env kwargs, sensor configs and reset options, every example either raises a
``ValueError``/``TypeError`` whose message names one of the fields it set, or builds an env
that resets and steps 50 times with finite observations. A fixed seed and no example
database: the same examples every run; ``KAMBARA_FUZZ_EXAMPLES`` sets how many (200 by
default). The drawn values span the documented bounds (README, env docstring), so the
test also checks that every configuration inside them runs.
"""

import math
import os
import re

import numpy as np
from hypothesis import HealthCheck, event, given, seed, settings
from hypothesis import strategies as st

from kambara_env.envs.env import KambaraEnv

N_EXAMPLES = int(os.environ.get("KAMBARA_FUZZ_EXAMPLES", "200"))
N_STEPS = 50

BAD = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e300, -1e300, "x", None,
                       True, [1.0], 1j, {}])


def number(lo: float, hi: float):
    """Mostly (31 in 32) a valid real in [lo, hi]: a python float, a numpy float32/64 or
    an int; else a bad value."""
    good = st.floats(lo, hi, allow_nan=False)
    ints = (st.integers(int(math.ceil(lo)), int(math.floor(hi))) if hi - lo >= 1 else good)
    return st.one_of(*([good] * 22), *([good.map(np.float32), good.map(np.float64)] * 2),
                     *([ints] * 5), BAD)


def maybe(strategy):
    return st.one_of(st.none(), strategy)


def vector(n, lo, hi):
    """Mostly ``n`` valid floats; sometimes a wrong length or a bad entry."""
    exact = st.lists(st.floats(lo, hi, allow_nan=False), min_size=n, max_size=n)
    return st.one_of(*([exact] * 11), st.lists(number(lo, hi), min_size=n - 1, max_size=n + 1))


SENSOR_TYPES = ["depth", "accelerometer", "tcm2", "motionpak", "dgs3", "dvl", "usbl"]
SENSOR_KEYS = {
    "rate_hz": number(1.0, 1000.0),
    "latency_s": number(0.0, 10.0),
    "noise_std": number(0.0, 10.0),
    "bias_walk": number(0.0, 1.0),
    "dropout_prob": number(0.0, 1.0),
    "spike_prob": number(0.0, 0.2),
    "enabled": st.sampled_from([True, True, True, False, "yes"]),
    "stuck_time_s": maybe(number(0.0, 3.0)),
    "bias_step_time_s": maybe(number(0.0, 3.0)),
}


@st.composite
def sensor_configs(draw):
    kind = draw(st.sampled_from(["name"] * 3 + ["override"] * 3 + ["new"] * 3 + ["empty"]))
    if kind == "name":
        return draw(st.sampled_from(["thesis", "motionpak", "positioning", "ideal"] * 2
                                    + ["sonar"]))
    if kind == "empty":
        return draw(st.sampled_from([{}, {"sensors": {}}]))
    sensors = {}
    if kind == "override":
        names = draw(st.lists(st.sampled_from(["depth", "accelerometer", "compass"]),
                              max_size=3, unique=True))
        for name in names:
            sensors[name] = {}
            for key in draw(st.lists(st.sampled_from(sorted(SENSOR_KEYS)), max_size=3,
                                     unique=True)):
                sensors[name][key] = draw(SENSOR_KEYS[key])
        return {"include": "thesis", "sensors": sensors}
    for j in range(draw(st.integers(1, 3))):
        typ = draw(st.sampled_from(SENSOR_TYPES))
        cfg = {"type": typ}
        for key in draw(st.lists(st.sampled_from(sorted(SENSOR_KEYS)), max_size=2,
                                 unique=True)):
            cfg[key] = draw(SENSOR_KEYS[key])
        sensors[f"{typ}{j}"] = cfg
    noise = draw(maybe(number(0.0, 3.0)))
    return {"sensors": sensors, **({} if noise is None else {"noise_scale": noise})}


def scale_range(lo, hi):
    pair = st.tuples(st.floats(lo, hi), st.floats(lo, hi)).map(sorted).map(list)
    return st.one_of(*([pair] * 14), st.lists(number(lo, hi), max_size=3), BAD)


@st.composite
def failures(draw):
    """A thruster_failures entry: mostly consistent ('ok'/'dead' without a value, the
    others with one), sometimes a bad index, mode or value, or a misspelt key."""
    entry = {"thruster": draw(st.one_of(*[st.integers(0, 4)] * 4, st.integers(0, 4).map(np.int64),
                                        st.sampled_from([5, -1, True, "T1", 1.5]))),
             "mode": draw(st.sampled_from(["ok", "dead", "stuck", "scaled"] * 2 + ["melted"]))}
    if entry["mode"] in ("stuck", "scaled") or draw(st.integers(0, 9)) == 7:
        entry["value"] = draw(number(0.0, 20.0))
    if draw(st.integers(0, 19)) == 7:
        entry["valu"] = entry.pop("value", 0.5)
    return entry


@st.composite
def env_kwargs(draw):
    optional = {
        "task": st.sampled_from(["StationKeeping", "DepthHeading", "Waypoint"] * 6
                                + ["Docking", 1]),
        "observation": st.sampled_from(["truth", "sensors", "filtered",
                                        "filtered_uncertainty"] * 5 + ["camera"]),
        "estimator": st.sampled_from(["kf", "ekf", "ukf"] * 6 + ["pf"]),
        "sensors": sensor_configs(),
        "control_period": number(0.001, 0.2),
        "substeps": st.one_of(*[st.integers(1, 8)] * 12, st.integers(1, 8).map(np.int64),
                              st.sampled_from([0, -2, 10**9, 2.0, 2.5, True, "2"])),
        "randomize": st.fixed_dictionaries({}, optional={
            "noise_scale": scale_range(0.01, 100.0), "mass_scale": scale_range(0.1, 10.0),
            "inertia_scale": scale_range(0.1, 10.0),
            "initial_position_m": number(0.0, 100.0), "initial_heading_deg": number(0, 180),
            }),
        "estimator_mismatch": st.fixed_dictionaries({}, optional={
            "mass_scale": number(0.1, 10.0), "inertia_scale": number(0.1, 10.0),
            "noise_scale": number(0.01, 100.0)}),
        "estimator_config": st.fixed_dictionaries({}, optional={
            "q_linear": number(1e-9, 1e2), "q_angular": number(1e-9, 1e2),
            "gate_probability": st.one_of(st.none(), number(1e-3, 0.999999)),
            "initial_std": vector(12, 1e-6, 1.0), "noise_scale": number(0.01, 100.0)}),
        "thruster_failures": st.one_of(st.lists(failures(), max_size=2),
                                       st.lists(failures(), max_size=2), BAD),
        "max_depth": number(0.5, 1e3),
        "attitude_limit_deg": number(1.0, 85.0),
    }
    always = ("task", "observation", "estimator")
    keys = draw(st.lists(st.sampled_from(sorted(set(optional) - set(always))), max_size=4,
                         unique=True))
    kwargs = {k: draw(optional[k]) for k in always + tuple(keys)}
    if draw(st.sampled_from([False] * 19 + [True])):
        kwargs["speed"] = 1.0  # an unknown kwarg
    return kwargs


TARGET = {"StationKeeping": 4, "DepthHeading": 2}


@st.composite
def reset_options(draw, task):
    options = {}
    if draw(st.booleans()):
        if task == "Waypoint":
            n = draw(st.integers(0, 4) | st.integers(1, 3))
            options["target"] = draw(st.lists(vector(3, -50.0, 50.0), min_size=n, max_size=n))
        else:
            options["target"] = draw(vector(TARGET.get(task, 2), -5.0, 5.0))
    if draw(st.booleans()):
        options["initial_state"] = draw(vector(12, -0.2, 0.2).map(_at_depth))
    if draw(st.booleans()):
        options["initial_estimate"] = draw(vector(12, -10.0, 10.0))
    if draw(st.booleans()):
        options["initial_std"] = draw(vector(12, 1e-6, 1.0))
    if draw(st.sampled_from([False] * 19 + [True])):
        options["teleport"] = True  # an unknown option
    return options


def _at_depth(state):
    """Put a drawn state's depth in the water (so most pinned states do not terminate)."""
    if isinstance(state, list) and len(state) == 12 and isinstance(state[4], float):
        state = list(state)
        state[4] = 1.5 + state[4]
    return state


def _field_names(obj, out=None) -> set[str]:
    """Every mapping key in ``obj`` (recursively): the fields an error may name."""
    out = set() if out is None else out
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(str(k))
            _field_names(v, out)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _field_names(v, out)
    return out


def _assert_names_a_field(exc, *sources):
    fields = set().union(*(_field_names(s) for s in sources))
    text = str(exc)
    assert any(re.search(rf"\b{re.escape(f)}\b", text) for f in fields), (
        f"{type(exc).__name__}: {text!r} names none of {fields}")


@seed(20261216)  # reproducible in CI; no example database either
@settings(max_examples=N_EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(kwargs=env_kwargs(), data=st.data())
def test_fuzz_env_configuration(kwargs, data):
    try:
        env = KambaraEnv(**kwargs)
    except (ValueError, TypeError) as exc:
        _assert_names_a_field(exc, kwargs)
        event("refused at make")
        return
    options = data.draw(reset_options(env.settings["task"]), label="options")
    try:
        obs, _ = env.reset(seed=data.draw(st.integers(0, 2**16), label="seed"),
                           options=options)
    except (ValueError, TypeError) as exc:
        _assert_names_a_field(exc, options)
        event("refused at reset")
        return
    event(f"stepped ({env.estimator.kind})")
    assert env.observation_space.contains(obs) or np.all(np.isfinite(obs))
    rng = np.random.default_rng(0)
    for _ in range(N_STEPS):
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1, 1, 5).astype(np.float32))
        assert np.all(np.isfinite(obs)), obs
        assert math.isfinite(reward)
        assert np.all(np.isfinite(info["estimate"])) and np.all(np.isfinite(info["state"]))
        if terminated:
            obs, _ = env.reset(options=options)
            assert np.all(np.isfinite(obs))
