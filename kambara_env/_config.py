"""Small helpers shared by every config loader: YAML reading and value checks."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read config file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level, got "
                         f"{type(data).__name__}")
    return data


def require_positive(value: Any, key: str, where: str) -> None:
    """Raise ``ValueError`` naming ``where`` and ``key`` unless value is a finite > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: key '{key}' = {value!r} is not a number; expected a "
                         "positive real number")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{where}: key '{key}' = {value!r}; expected a positive, finite number")
