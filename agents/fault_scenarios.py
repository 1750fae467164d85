"""Fault scenario files (``configs/faults/*.yaml``) of ``kambara faults``: reading,
checking and turning one into env kwargs.

A scenario is one fault on one vehicle configuration::

    name: depth_bias_step              # optional, default: the file name
    description: ...                   # optional, free text
    env: Kambara-DepthHeading-v0
    sensors: thesis                    # a sensor config name or YAML path
    controller: pid                    # a controller spec of the registry
    observation: truth                 # what the controller sees (default truth: every
                                       # estimator then sees the same trajectory)
    episode_s: 40                      # episode length [s]
    seeds: 10                          # paired seeds seed_base .. seed_base + seeds - 1
    seed_base: 0                       # optional, default 0
    recovery_margin_s: 5               # optional (default 5): after the fault ends, rising
                                       # edges of the health flag are not yet false alarms
    target_schedule:                   # optional: the task's target changes (the env
      - {time_s: 0, depth_m: 1.0}      # kwarg, kambara_env.envs.target_schedule: fields
      - {time_s: 15, depth_m: 2.0}     # depth_m, heading_deg; StationKeeping also x_m,
                                       # y_m); e.g. a dive commanded at the onset loads a
                                       # failed vertical thruster
    fault:
      type: bias_step                  # stuck | bias_step | spikes | dropout |
                                       # out_of_range | thruster_dead | thruster_stuck
      target: depth                    # a sensor of the suite, or a thruster T1 .. T5
      onset_s: 15
      duration_s: 10                   # null: to the end of the episode
      magnitude: 0.3                   # see MAGNITUDE below (units of the sensor's keys:
                                       # SI, or degrees for angles)
      probability: 1.0                 # spikes and dropout only (default 1)
      group: ""                        # the output group prefix (gyro_, accel_) of a
                                       # sensor with more than one

Every error names the file, the key, the value and what was expected.
"""

from __future__ import annotations

import math
from pathlib import Path

from kambara_env._config import is_integer, is_real, load_yaml_mapping, resolve_config
from kambara_env.vehicle.dynamics import THRUSTER_NAMES

SENSOR_FAULTS = ("stuck", "bias_step", "spikes", "dropout", "out_of_range")
THRUSTER_FAULTS = ("thruster_dead", "thruster_stuck")
FAULT_TYPES = SENSOR_FAULTS + THRUSTER_FAULTS
MAGNITUDE = {
    # type: (required, what it is)
    "stuck": (False, "the stuck output (null: the last good value)"),
    "bias_step": (True, "the bias step added to the output"),
    "spikes": (True, "the size of each outlier (+- at random)"),
    "dropout": (False, "unused (give the loss probability as 'probability')"),
    "out_of_range": (False, "unused (every sample in the window is invalid)"),
    "thruster_dead": (False, "unused (no thrust)"),
    "thruster_stuck": (True, "the thrust it delivers [N] whatever the command"),
}
SCENARIO_KEYS = ("name", "description", "env", "sensors", "controller", "observation",
                 "episode_s", "seeds", "seed_base", "recovery_margin_s", "target_schedule",
                 "fault")
REQUIRED = ("env", "sensors", "controller", "episode_s", "seeds", "fault")
FAULT_KEYS = ("type", "target", "onset_s", "duration_s", "magnitude", "probability", "group")


class ScenarioError(ValueError):
    """A scenario file with a missing, unknown or wrong key."""


def _err(src: str, key: str, value, expected: str) -> ScenarioError:
    return ScenarioError(f"{src}: key '{key}' = {value!r}; expected {expected}")


def _number(src, key, value, lo=None, positive=False, allow_none=False):
    if value is None and allow_none:
        return None
    if not (is_real(value) and math.isfinite(value)):
        raise _err(src, key, value, "a finite number")
    if (positive and value <= 0) or (lo is not None and value < lo):
        raise _err(src, key, value, "a number > 0" if positive else f"a number >= {lo}")
    return float(value)


def _keys(src: str, cfg: dict, valid, required, prefix: str = "") -> None:
    for k in cfg:
        if k not in valid:
            raise _err(src, prefix + str(k), cfg[k], f"one of the keys {list(valid)}")
    for k in required:
        if k not in cfg:
            raise ScenarioError(f"{src}: missing key '{prefix}{k}'; a scenario needs "
                                f"{[prefix + r for r in required]}")


def scenario_names() -> list[str]:
    """The shipped scenarios (``configs/faults/``)."""
    from kambara_env._config import config_names

    return config_names("faults")


def load_scenario(spec: str | Path) -> dict:
    """A scenario by name (``depth_bias_step``) or path, checked, with ``env_kwargs``
    (the fault injected), ``window`` (onset, end [s]) and ``seeds`` (a list) added."""
    try:
        path = resolve_config("faults", spec)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    src = str(path)
    cfg = load_yaml_mapping(path)
    _keys(src, cfg, SCENARIO_KEYS, REQUIRED)
    from agents.config import check_env_id, check_observation
    from agents.registry import check_spec

    sc = {"name": cfg.get("name", path.stem), "description": cfg.get("description", ""),
          "file": src}
    for key, check in (("env", check_env_id), ("controller", check_spec),
                       ("observation", check_observation)):
        value = cfg.get(key, "truth")
        try:
            check(value)
        except Exception as exc:  # each checker has its own error type; name the file
            raise _err(src, key, value, str(exc)) from None
        sc[key] = value
    if not isinstance(cfg["sensors"], str):
        raise _err(src, "sensors", cfg["sensors"], "a sensor config name or YAML path")
    sc["sensors"] = cfg["sensors"]
    sc["episode_s"] = _number(src, "episode_s", cfg["episode_s"], positive=True)
    for key in ("seeds", "seed_base"):
        v = cfg.get(key, 0)
        if not is_integer(v) or v < (1 if key == "seeds" else 0):
            raise _err(src, key, v, "an integer >= 1" if key == "seeds" else "an integer >= 0")
        sc[key] = int(v)
    sc["recovery_margin_s"] = _number(src, "recovery_margin_s",
                                      cfg.get("recovery_margin_s", 5.0), lo=0.0)
    sc["fault"] = _fault(src, cfg["fault"], sc)
    f = sc["fault"]
    end = math.inf if f["duration_s"] is None else f["onset_s"] + f["duration_s"]
    sc["window"] = (f["onset_s"], end)
    sc["env_kwargs"] = fault_env_kwargs(src, sc)
    if cfg.get("target_schedule"):
        sc["env_kwargs"]["target_schedule"] = _schedule(src, cfg["target_schedule"], sc)
    return sc


def _schedule(src: str, value, sc: dict) -> list:
    """The scenario's ``target_schedule``, checked against its env's task."""
    import gymnasium as gym

    from kambara_env.envs.target_schedule import check_schedule

    task = gym.spec(sc["env"]).kwargs.get("task", "")
    try:
        check_schedule(value, task, src)
    except ValueError as exc:
        raise ScenarioError(str(exc).replace(f"{src}: ", f"{src}: key ", 1)) from None
    return list(value)


def _fault(src: str, fault, sc: dict) -> dict:
    if not isinstance(fault, dict):
        raise _err(src, "fault", fault, "a mapping with " + ", ".join(FAULT_KEYS[:4]))
    _keys(src, fault, FAULT_KEYS, ("type", "target", "onset_s"), "fault.")
    typ = fault["type"]
    if typ not in FAULT_TYPES:
        raise _err(src, "fault.type", typ, f"one of {list(FAULT_TYPES)}")
    onset = _number(src, "fault.onset_s", fault["onset_s"], lo=0.0)
    if onset >= sc["episode_s"]:
        raise _err(src, "fault.onset_s", onset, f"a time before the episode's end "
                   f"(episode_s = {sc['episode_s']})")
    duration = _number(src, "fault.duration_s", fault.get("duration_s"), positive=True,
                       allow_none=True)
    required, what = MAGNITUDE[typ]
    mag = fault.get("magnitude")
    if required and mag is None:
        raise ScenarioError(f"{src}: missing key 'fault.magnitude' for type {typ!r} "
                            f"({what})")
    if what.startswith("unused") and mag is not None:
        raise _err(src, "fault.magnitude", mag, f"no magnitude for type {typ!r}: {what}")
    mag = _number(src, "fault.magnitude", mag, allow_none=True)
    prob = fault.get("probability")
    if prob is not None and typ not in ("spikes", "dropout"):
        raise _err(src, "fault.probability", prob, "no probability: only spikes and dropout "
                   "take one")
    prob = 1.0 if prob is None else _number(src, "fault.probability", prob)
    if not 0.0 < prob <= 1.0:
        raise _err(src, "fault.probability", prob, "a probability in (0, 1]")
    return {"type": typ, "target": fault["target"], "onset_s": onset, "duration_s": duration,
            "magnitude": mag, "probability": prob, "group": fault.get("group")}


def fault_env_kwargs(src: str, sc: dict) -> dict:
    """The env kwargs that inject the scenario's fault (checked by building the suite or
    the thrusters, so a bad value fails here and not in a worker)."""
    f = sc["fault"]
    on, dur = f["onset_s"], f["duration_s"]
    end = None if dur is None else on + dur
    if f["type"] in THRUSTER_FAULTS:
        names = list(THRUSTER_NAMES)
        if f["target"] not in names:
            raise _err(src, "fault.target", f["target"], f"a thruster, one of {names}")
        entry = {"thruster": names.index(f["target"]),
                 "mode": "dead" if f["type"] == "thruster_dead" else "stuck",
                 "onset_s": on, "duration_s": dur}
        if f["type"] == "thruster_stuck":
            entry["value"] = f["magnitude"]
        from kambara_env.vehicle.thrusters import Thrusters

        try:
            Thrusters().set_failure(entry["thruster"], entry["mode"], entry.get("value"),
                                    on, dur)
        except ValueError as exc:
            raise ScenarioError(f"{src}: fault: {exc}") from None
        return {"sensors": sc["sensors"], "thruster_failures": [entry]}
    keys = _sensor_keys(src, sc, f, on, end)
    sensors = {"include": sc["sensors"], "sensors": {f["target"]: keys}}
    from kambara_env.sensors import SensorSuite

    try:
        SensorSuite(sensors, source=src)
    except ValueError as exc:
        raise ScenarioError(f"{src}: fault: {exc}") from None
    return {"sensors": sensors}


def _sensor_keys(src: str, sc: dict, f: dict, on: float, end: float | None) -> dict:
    """The sensor config keys (``sensors/base.py``'s table) of a sensor fault."""
    from kambara_env.sensors import SensorSuite

    try:
        suite = SensorSuite(sc["sensors"])
    except ValueError as exc:
        raise _err(src, "sensors", sc["sensors"], f"a valid sensor config ({exc})") from None
    if f["target"] not in suite.names:
        raise _err(src, "fault.target", f["target"], f"a sensor of suite {sc['sensors']!r}, "
                   f"one of {list(suite.names)}, or a thruster {list(THRUSTER_NAMES)} "
                   "(types thruster_dead, thruster_stuck)")
    groups = {g[0]: g[1] for g in suite[f["target"]].GROUPS}
    group = f["group"] if f["group"] is not None else next(iter(groups))
    if group not in groups or (f["group"] is None and len(groups) > 1):
        raise _err(src, "fault.group", f["group"], f"one of {list(groups)} (the output "
                   f"groups of sensor {f['target']!r})")

    def key(base):
        return f"{group}{base}{groups[group]}"

    typ, mag = f["type"], f["magnitude"]
    if typ == "stuck":
        return {"stuck_time_s": on, "stuck_end_s": end, key("stuck_value"): mag}
    if typ == "bias_step":
        return {"bias_step_time_s": on, "bias_step_end_s": end, key("bias_step"): mag}
    if typ == "spikes":
        return {"spike_prob": f["probability"], key("spike_magnitude"): mag,
                "spike_start_s": on, "spike_end_s": end}
    if typ == "dropout":
        return {"dropout_prob": f["probability"], "dropout_start_s": on,
                "dropout_end_s": end}
    return {"invalid_start_s": on, "invalid_end_s": end}
