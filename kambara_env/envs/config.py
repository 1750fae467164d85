"""The env's keyword arguments: defaults, YAML loading and validation.

Every kwarg is JSON-able (strings, numbers, lists, dicts), so an env spec can be
serialised. A YAML file under ``configs/env/`` holds the same keys; explicit kwargs
override the file. ``config``, ``vehicle`` and ``sensors`` take a shipped config's name
(``"depth_heading"``, ``"kambara"``, ``"thesis"``) or a YAML path
(:func:`kambara_env._config.resolve_config`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from kambara_env._config import is_real, load_yaml_mapping, resolve_config
from kambara_env.envs.state_checks import check_std
from kambara_env.envs.target_schedule import check_schedule
from kambara_env.envs.tasks import TASKS
from kambara_env.fusion import hosted
from kambara_env.fusion.estimation import ESTIMATORS, EstimatorSettings
from kambara_env.fusion.health import HEALTH_KEY, HealthSettings
from kambara_env.vehicle.hydro_params import CurrentParams
from kambara_env.vehicle.params import VehicleParams

OBSERVATIONS = ("truth", "sensors", "filtered", "filtered_uncertainty")

DEFAULTS: dict[str, Any] = {
    "task": "DepthHeading",
    "observation": "filtered",
    "estimator": "kf",
    "sensors": "thesis",
    "vehicle": "thesis",
    "control_period": 0.05,
    "substeps": 2,
    "randomize": {},
    "estimator_mismatch": {},
    "estimator_config": {},
    "thruster_failures": [],
    "max_depth": 3.0,
    "attitude_limit_deg": 60.0,
    "plant": "thesis",
    "hydro": "default",
    "current": {},
    "target_schedule": [],
}
PLANTS = ("thesis", "hydrodynamic")
PLANT_RANDOMIZE_KEYS = ("current_speed", "current_direction_deg", "hydro")
RANDOMIZE_KEYS = ("noise_scale", "mass_scale", "inertia_scale", "initial_position_m",
                  "initial_heading_deg", *PLANT_RANDOMIZE_KEYS)
MISMATCH_KEYS = ("mass_scale", "inertia_scale", "noise_scale")
DEFAULT_INITIAL_STD = EstimatorSettings.initial_std
"""The env's initial estimate error std when ``estimator_config`` has no ``initial_std``."""


def resolve_settings(kwargs: dict[str, Any], config: str | None) -> dict[str, Any]:
    """Defaults, then the YAML ``config`` (if any), then the explicit non-None kwargs."""
    settings = dict(DEFAULTS)
    source = "KambaraEnv kwargs"
    if config is not None:
        path = resolve_config("env", config)
        data = load_yaml_mapping(path)
        _check_keys(data, str(path))
        settings.update(data)
        source = f"{path} (and kwargs)"
    given = {k: v for k, v in kwargs.items() if v is not None}
    _check_keys(given, "KambaraEnv kwargs")
    settings.update(given)
    validate(settings, source)
    return settings


def _check_keys(data: dict, source: str) -> None:
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {unknown}; valid keys: {sorted(DEFAULTS)}")


# Documented bounds (the env docstring and the README's table list them).
CONTROL_PERIOD_RANGE_S = (1e-3, 1.0)
MAX_SUBSTEPS = 1000
MAX_INTEGRATION_STEP_S = 0.1
"""control_period / substeps: RK4 is stable on the vehicle's fastest mode (|lambda| ~ 4
rad/s, ~13 rad/s at inertia_scale 0.1) for steps well below 0.2 s."""
MAX_ATTITUDE_LIMIT_DEG = 85.0
"""The Euler-angle kinematics are singular at 90 deg of pitch."""
SCALE_RANGE = (0.1, 10.0)
"""mass_scale, inertia_scale (randomize ranges and estimator_mismatch)."""
MAX_NOISE_SCALE = 100.0
MAX_INITIAL_POSITION_M = 100.0
MAX_INITIAL_HEADING_DEG = 180.0
MAX_PROCESS_NOISE = 1e2
"""q_linear, q_angular [(m/s^2)^2 s], [(rad/s^2)^2 s]."""
def _choice(settings, key, options, source):
    if not isinstance(settings[key], str) or settings[key] not in options:
        raise ValueError(f"{source}: '{key}' = {settings[key]!r}; expected one of {list(options)}")


def _number(value, key, source, lo=None, hi=None, integer=False, lo_open=True):
    """``value`` a finite real (an integer if ``integer``) in (lo, hi] ([lo, hi] with
    ``lo_open`` False); ``ValueError`` naming the key, the value and the range."""
    ok = is_real(value) and math.isfinite(value)
    if ok and integer:
        ok = float(value).is_integer()  # 2 and 2.0 (a YAML float) are both fine
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        kind = "integer" if integer else "number"
        if lo == 0 and lo_open:
            text = f"a positive {kind}" + (f" <= {hi:g}" if hi is not None else "")
        elif hi is None:
            text = f"a {kind} {'>' if lo_open else '>='} {lo:g}"
        else:
            text = f"a {kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{source}: '{key}' = {value!r}; expected {text}")


def _timing(s, source) -> None:
    lo, hi = CONTROL_PERIOD_RANGE_S
    _number(s["control_period"], "control_period", source, lo, hi, lo_open=False)
    _number(s["substeps"], "substeps", source, 0, MAX_SUBSTEPS, integer=True)
    h = s["control_period"] / s["substeps"]
    if h > MAX_INTEGRATION_STEP_S:
        need = math.ceil(s["control_period"] / MAX_INTEGRATION_STEP_S - 1e-9)
        raise ValueError(f"{source}: control_period / substeps = {h:g} s; expected at most "
                         f"{MAX_INTEGRATION_STEP_S} s (RK4 step): use substeps >= {need}")


def _blocks(s, source) -> None:
    for key, allowed in (("randomize", RANDOMIZE_KEYS), ("estimator_mismatch", MISMATCH_KEYS)):
        block = s[key]
        if not isinstance(block, dict):
            raise ValueError(f"{source}: '{key}' = {block!r}; expected a mapping")
        bad = sorted(set(block) - set(allowed), key=str)
        if bad:
            raise ValueError(f"{source}: '{key}' has unknown key(s) {bad}; valid: {list(allowed)}")
    for name, value in s["randomize"].items():
        if name in PLANT_RANDOMIZE_KEYS:  # checked by _validate_plant
            continue
        if name in ("noise_scale", "mass_scale", "inertia_scale"):
            lo, hi = (0.0, MAX_NOISE_SCALE) if name == "noise_scale" else SCALE_RANGE
            ok = (isinstance(value, (list, tuple)) and len(value) == 2
                  and all(is_real(v) and math.isfinite(v) for v in value)
                  and lo <= value[0] <= value[1] <= hi and value[0] > 0)
            if not ok:
                raise ValueError(f"{source}: randomize '{name}' = {value!r}; expected a range "
                                 f"[low, high] with {lo} {'<' if lo == 0 else '<='} low <= "
                                 f"high <= {hi}")
        else:
            top = (MAX_INITIAL_POSITION_M if name == "initial_position_m"
                   else MAX_INITIAL_HEADING_DEG)
            _number(value, f"randomize.{name}", source, 0.0, top, lo_open=False)
    for name, value in s["estimator_mismatch"].items():
        if name == "noise_scale":
            _number(value, f"estimator_mismatch.{name}", source, 0.0, MAX_NOISE_SCALE)
        else:
            _number(value, f"estimator_mismatch.{name}", source, *SCALE_RANGE, lo_open=False)


def _plant_step(s, cfg, source) -> None:
    """``estimator_config.plant_step_s``: 0 or this env's RK4 step."""
    if "plant_step_s" in cfg:
        _number(cfg["plant_step_s"], "estimator_config.plant_step_s", source, 0.0,
                MAX_INTEGRATION_STEP_S, lo_open=False)
        hp, h = float(cfg["plant_step_s"]), s["control_period"] / s["substeps"]
        if hp > 0.0 and abs(hp - h) > 1e-12 * h:
            raise ValueError(f"{source}: 'estimator_config.plant_step_s' = {hp!r}; expected "
                             f"this env's RK4 step control_period / substeps = {h:g} s "
                             "(or 0: no integrator error in the process noise)")


def _estimator_config(s, source) -> None:
    cfg = s["estimator_config"]
    if not isinstance(cfg, dict):
        raise ValueError(f"{source}: 'estimator_config' = {cfg!r}; expected a mapping of "
                         "EstimatorSettings fields")
    try:  # the health monitor's block, for every estimator
        HealthSettings.from_config(cfg.get(HEALTH_KEY))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {exc}") from None
    if s["estimator"] not in ESTIMATORS:
        # any other estimator gets its config unchanged (the health block apart); only
        # the initial std is the env's, and the complementary's plant step is this env's
        if "initial_std" in cfg:
            check_std(cfg["initial_std"], f"{source}: 'estimator_config.initial_std'")
        if s["estimator"] == "complementary":
            _plant_step(s, cfg, source)
        return
    fields = [f.name for f in dataclasses.fields(EstimatorSettings)] + [HEALTH_KEY]
    bad = sorted(set(cfg) - set(fields), key=str)
    if bad:
        raise ValueError(f"{source}: 'estimator_config' has unknown key(s) {bad}; valid: "
                         f"{fields}")
    for key, hi in (("q_linear", MAX_PROCESS_NOISE), ("q_angular", MAX_PROCESS_NOISE),
                    ("noise_scale", MAX_NOISE_SCALE)):
        if key in cfg:
            _number(cfg[key], f"estimator_config.{key}", source, 0.0, hi)
    if "q_thrusting" in cfg:
        _number(cfg["q_thrusting"], "estimator_config.q_thrusting", source, 0.0,
                MAX_PROCESS_NOISE, lo_open=False)
    _plant_step(s, cfg, source)
    gate = cfg.get("gate_probability")
    if gate is not None:
        _number(gate, "estimator_config.gate_probability", source, 0.0, 1.0)
        if gate == 1.0:
            raise ValueError(f"{source}: 'estimator_config.gate_probability' = {gate!r}; "
                             "expected a probability in (0, 1) or None (no gate)")
    if "initial_std" in cfg:
        check_std(cfg["initial_std"], f"{source}: 'estimator_config.initial_std'")


def validate(s: dict[str, Any], source: str) -> None:
    _choice(s, "task", TASKS, source)
    _choice(s, "observation", OBSERVATIONS, source)
    _check_estimator(s["estimator"], source)
    _timing(s, source)
    _number(s["max_depth"], "max_depth", source, 0.0)
    _number(s["attitude_limit_deg"], "attitude_limit_deg", source, 0.0, MAX_ATTITUDE_LIMIT_DEG)
    _blocks(s, source)
    _validate_plant(s, source)
    _estimator_config(s, source)
    failures = s["thruster_failures"]
    if not isinstance(failures, (list, tuple)):
        raise ValueError(f"{source}: 'thruster_failures' = {failures!r}; expected a list of "
                         "{thruster, mode, value}")
    for entry in failures:
        check_failure(entry, source)
    check_schedule(s["target_schedule"], s["task"], source)


FAILURE_KEYS = ("thruster", "mode", "value", "onset_s", "duration_s")


def check_failure(entry, source: str) -> None:
    """One ``thruster_failures`` entry: a mapping of exactly ``FAILURE_KEYS`` (value
    optional, ``onset_s`` default 0, ``duration_s`` default null: to the end); the
    thruster index, mode, value and window are checked by ``Thrusters``."""
    if not isinstance(entry, dict) or "thruster" not in entry or "mode" not in entry:
        raise ValueError(f"{source}: thruster_failures entry {entry!r}; expected a mapping "
                         "with 'thruster' (0-4), 'mode' and optionally 'value', 'onset_s', "
                         "'duration_s'")
    bad = sorted(set(entry) - set(FAILURE_KEYS), key=str)
    if bad:
        raise ValueError(f"{source}: thruster_failures entry {entry!r} has unknown key(s) "
                         f"{bad}; valid: {list(FAILURE_KEYS)}")


def _check_estimator(spec, source: str) -> None:
    """A built-in name, an import path that resolves, or a class/factory."""
    if isinstance(spec, str) and ":" not in spec and spec not in hosted.BUILTINS:
        raise ValueError(f"{source}: 'estimator' = {spec!r}; expected one of "
                         f"{list(hosted.BUILTINS)} or an import path 'package.module:Class'")
    try:
        hosted.check_spec(spec)
    except (ValueError, hosted.EstimatorError) as exc:
        raise ValueError(f"{source}: 'estimator': {exc}") from None


def _validate_plant(s: dict[str, Any], source: str) -> None:
    """``plant``, ``current`` and the plant's ``randomize`` keys (current_speed and
    current_direction_deg ranges [low, high], hydro: bool)."""
    _choice(s, "plant", PLANTS, source)
    CurrentParams.from_dict(s["current"], source=f"{source}: 'current'")
    used = sorted(set(s["randomize"]) & set(PLANT_RANDOMIZE_KEYS))
    if used and s["plant"] != "hydrodynamic":
        raise ValueError(f"{source}: randomize {used} apply to plant='hydrodynamic' only "
                         f"(plant = {s['plant']!r})")
    for name in used:
        value = s["randomize"][name]
        if name == "hydro":
            ok = isinstance(value, bool)
        else:
            ok = (isinstance(value, (list, tuple)) and len(value) == 2
                  and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
                  and value[0] <= value[1])
        if not ok:
            expected = ("true or false" if name == "hydro"
                        else "a range [low, high] of finite numbers")
            raise ValueError(f"{source}: randomize '{name}' = {value!r}; expected {expected}")


def load_plant(s: dict[str, Any]):
    """The :class:`HydroPlant` for ``plant="hydrodynamic"``, None for the thesis plant."""
    if s["plant"] == "thesis":
        return None
    from kambara_env.vehicle.hydro_plant import HydroPlant, load_hydro

    rnd = {k: v for k, v in s["randomize"].items() if k in PLANT_RANDOMIZE_KEYS}
    return HydroPlant(load_hydro(s["hydro"]), CurrentParams.from_dict(s["current"]), rnd)


def estimator_settings(s: dict[str, Any]) -> EstimatorSettings:
    """The built-in Kalman filters' settings (``estimator_config`` plus the mismatch
    noise scale)."""
    return hosted.estimator_settings(s["estimator_config"],
                                     s["estimator_mismatch"].get("noise_scale"))


def load_vehicle(spec) -> VehicleParams:
    """``"thesis"`` (the built-in constants), a config name (``"kambara"``), a YAML path or
    a mapping."""
    if isinstance(spec, VehicleParams):
        return spec
    if isinstance(spec, dict):
        return VehicleParams.from_dict({**VehicleParams.thesis().to_dict(), **spec},
                                       source="vehicle kwargs")
    if spec == "thesis":
        return VehicleParams.thesis()
    return VehicleParams.from_yaml(resolve_config("vehicle", spec, builtin=("thesis",)))


def load_suite(spec, params: VehicleParams):
    """A sensor config name (``"thesis"``), a YAML path or a mapping."""
    from kambara_env.sensors import SensorSuite

    if isinstance(spec, dict):
        return SensorSuite(spec, source="sensors kwargs", params=params)
    return SensorSuite.from_yaml(resolve_config("sensors", spec), params=params)
