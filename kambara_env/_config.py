"""Small helpers shared by every config loader: finding a config by name or path, YAML
reading and value checks.

The project's configs live in one place, the top-level ``configs/`` folder of the
repository (``vehicle/``, ``sensors/``, ``env/``, ``train/``). The wheel carries the same
files as ``kambara_env/configs/`` (a setuptools package-dir mapping in ``pyproject.toml``),
so a checkout and an installed package resolve the same names.
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import Any

import numpy as np
import yaml

CONFIG_KINDS = ("vehicle", "sensors", "env", "train", "benchmark", "faults")
_PKG = Path(__file__).resolve().parent
# installed wheel first (kambara_env/configs), then the checkout's top-level configs/
_ROOTS = (_PKG / "configs", _PKG.parent / "configs")
_SUFFIXES = (".yaml", ".yml")


def config_dir(kind: str) -> Path:
    """The folder holding the shipped configs of one kind (``configs/<kind>``)."""
    if kind not in CONFIG_KINDS:
        raise ValueError(f"config kind {kind!r}; expected one of {list(CONFIG_KINDS)}")
    for root in _ROOTS:
        if (root / kind).is_dir():
            return root / kind
    raise ValueError(f"no shipped {kind} configs: neither of {[str(r) for r in _ROOTS]} "
                     f"has a '{kind}' folder (a broken install?)")


def config_names(kind: str) -> list[str]:
    """The names of the shipped configs of one kind, e.g. ``['ideal', 'motionpak', ...]``."""
    return sorted(p.stem for p in config_dir(kind).iterdir() if p.suffix in _SUFFIXES)


def resolve_config(kind: str, spec: str | Path, builtin: tuple[str, ...] = ()) -> Path:
    """The YAML file of a ``kind`` config given by name (``"thesis"``) or by path.

    A spec with a YAML suffix or a path separator is a path: absolute, relative to the
    working directory, or, failing that, of the form ``configs/<kind>/<file>`` and then
    taken from the shipped folder (so the repository-relative paths of the README work
    from any directory and from an installed wheel). Anything else is the name of a
    shipped config. ``builtin`` lists names the caller handles without a file; they
    appear in the error message only. The error lists the valid names.
    """
    if not isinstance(spec, (str, Path)):
        raise ValueError(f"{kind} config {spec!r}: expected a config name or a YAML path")
    text = str(spec)
    as_path = (isinstance(spec, Path) or Path(text).suffix in _SUFFIXES
               or any(sep in text for sep in ("/", "\\")))
    if as_path:
        path = Path(text).expanduser()
        if path.is_file():
            return path
        parts = path.parts
        if not path.is_absolute() and parts[:2] == ("configs", kind) and len(parts) > 2:
            shipped = config_dir(kind).joinpath(*parts[2:])
            if shipped.is_file():
                return shipped
    else:
        for suffix in _SUFFIXES:
            path = config_dir(kind) / f"{text}{suffix}"
            if path.is_file():
                return path
    names = sorted(set(config_names(kind)) | set(builtin))
    what = "no such file" if as_path else f"no {text}.yaml in {config_dir(kind)}"
    raise ValueError(f"{kind} config {text!r}: {what}; valid names: {names}, or a path to "
                     "a YAML file")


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
    if not is_real(value):
        raise ValueError(f"{where}: key '{key}' = {value!r} is not a number; expected a "
                         "positive real number")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{where}: key '{key}' = {value!r}; expected a positive, finite number")


def is_real(value: Any) -> bool:
    """A real number: int, float or a numpy integer/float scalar (not bool, not complex)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_integer(value: Any) -> bool:
    """An int or a numpy integer scalar (not bool)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
