"""The env's keyword arguments: defaults, YAML loading and validation.

Every kwarg is JSON-able (strings, numbers, lists, dicts), so an env spec can be
serialised. A YAML file under ``configs/env/`` holds the same keys; explicit kwargs
override the file. ``config``, ``vehicle`` and ``sensors`` take a shipped config's name
(``"depth_heading"``, ``"kambara"``, ``"thesis"``) or a YAML path
(:func:`kambara_env._config.resolve_config`).
"""

from __future__ import annotations

import math
from typing import Any

from kambara_env._config import load_yaml_mapping, resolve_config
from kambara_env.envs.tasks import TASKS
from kambara_env.fusion import hosted
from kambara_env.fusion.estimation import ESTIMATORS, EstimatorSettings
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
}
RANDOMIZE_KEYS = ("noise_scale", "mass_scale", "inertia_scale", "initial_position_m",
                  "initial_heading_deg")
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


def _choice(settings, key, options, source):
    if settings[key] not in options:
        raise ValueError(f"{source}: '{key}' = {settings[key]!r}; expected one of {list(options)}")


def _positive(value, key, source, integer=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok or value <= 0:
        kind = "a positive integer" if integer else "a positive number"
        raise ValueError(f"{source}: '{key}' = {value!r}; expected {kind}")


def validate(s: dict[str, Any], source: str) -> None:
    _choice(s, "task", TASKS, source)
    _choice(s, "observation", OBSERVATIONS, source)
    _check_estimator(s["estimator"], source)
    _positive(s["control_period"], "control_period", source)
    _positive(s["substeps"], "substeps", source, integer=True)
    _positive(s["max_depth"], "max_depth", source)
    _positive(s["attitude_limit_deg"], "attitude_limit_deg", source)
    for key, allowed in (("randomize", RANDOMIZE_KEYS), ("estimator_mismatch", MISMATCH_KEYS)):
        block = s[key]
        if not isinstance(block, dict):
            raise ValueError(f"{source}: '{key}' = {block!r}; expected a mapping")
        bad = sorted(set(block) - set(allowed))
        if bad:
            raise ValueError(f"{source}: '{key}' has unknown key(s) {bad}; valid: {list(allowed)}")
    for name, value in s["randomize"].items():
        if name in ("noise_scale", "mass_scale", "inertia_scale"):
            ok = (isinstance(value, (list, tuple)) and len(value) == 2
                  and all(isinstance(v, (int, float)) for v in value)
                  and 0 < value[0] <= value[1])
            if not ok:
                raise ValueError(f"{source}: randomize '{name}' = {value!r}; expected a range "
                                 "[low, high] with 0 < low <= high")
        else:
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ValueError(f"{source}: randomize '{name}' = {value!r}; expected a "
                                 "number >= 0")
    for name, value in s["estimator_mismatch"].items():
        _positive(value, f"estimator_mismatch.{name}", source)
    if not isinstance(s["estimator_config"], dict):
        raise ValueError(f"{source}: 'estimator_config' = {s['estimator_config']!r}; expected "
                         "a mapping of EstimatorSettings fields")
    if s["estimator"] in ESTIMATORS:
        try:
            estimator_settings(s)
        except TypeError as exc:
            raise ValueError(f"{source}: 'estimator_config': {exc}") from None
    elif "initial_std" in s["estimator_config"]:
        std = s["estimator_config"]["initial_std"]
        ok = (isinstance(std, (list, tuple)) and len(std) == len(DEFAULT_INITIAL_STD)
              and all(isinstance(v, (int, float)) and v > 0 for v in std))
        if not ok:
            raise ValueError(f"{source}: 'estimator_config.initial_std' = {std!r}; expected "
                             f"{len(DEFAULT_INITIAL_STD)} positive standard deviations")
    if not isinstance(s["thruster_failures"], list):
        raise ValueError(f"{source}: 'thruster_failures' = {s['thruster_failures']!r}; expected "
                         "a list of {thruster, mode, value}")


def _check_estimator(spec, source: str) -> None:
    """A built-in name, an import path that resolves, or a class/factory."""
    if isinstance(spec, str) and ":" not in spec and spec not in hosted.BUILTINS:
        raise ValueError(f"{source}: 'estimator' = {spec!r}; expected one of "
                         f"{list(hosted.BUILTINS)} or an import path 'package.module:Class'")
    try:
        hosted.check_spec(spec)
    except (ValueError, hosted.EstimatorError) as exc:
        raise ValueError(f"{source}: 'estimator': {exc}") from None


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
