"""Checks of 12-state vectors given to the env (``initial_state``, ``initial_estimate``,
``initial_std``, the reset option ``target``): their per-group limits and the errors that
name the offending entries."""

from __future__ import annotations

import math

import numpy as np

from kambara_env._config import is_real
from kambara_env.vehicle.dynamics import STATE_NAMES

_GROUPS = ("position", "velocity", "angle", "rate")
STATE_LIMITS = dict(zip(_GROUPS, (1e3, 10.0, 2 * math.pi, 10.0), strict=True))
"""|initial_state|, |initial_estimate| per entry: position [m], velocity [m/s], angle
[rad], rate [rad/s]."""
STD_LIMITS = dict(zip(_GROUPS, (100.0, 10.0, 1.0, 10.0), strict=True))
"""initial_std per entry (same groups): an angle sigma past 1 rad makes the unscented
filter's sigma points wrap, and it resets over and over."""


def state_group_limits(limits: dict[str, float]) -> np.ndarray:
    """The 12 per-state bounds of a group table, in the state order (x, dx, y, dy, ...)."""
    groups = ("position", "velocity") * 3 + ("angle", "rate") * 3
    return np.array([limits[g] for g in groups])


def check_std(value, name: str) -> np.ndarray:
    """12 initial standard deviations in (0, STD_LIMITS]; ``ValueError`` names ``name``,
    the offending entries and the bounds."""
    arr = _state_vector(value, name, "standard deviations", STD_LIMITS)
    top = state_group_limits(STD_LIMITS)
    _name_entries(arr, ~((arr > 0) & (arr <= top)), name, "(0, limit]", STD_LIMITS)
    return arr


def check_state(value, name: str) -> np.ndarray:
    """A 12-state with every |entry| within STATE_LIMITS; ``ValueError`` names ``name``,
    the offending entries and the bounds."""
    arr = _state_vector(value, name, "finite numbers", STATE_LIMITS)
    top = state_group_limits(STATE_LIMITS)
    _name_entries(arr, ~(np.abs(arr) <= top), name, "[-limit, limit]", STATE_LIMITS)
    return arr


def _state_vector(value, name, what, limits) -> np.ndarray:
    arr = real_array(value)
    if arr is None or arr.shape != (len(STATE_NAMES),):
        raise ValueError(f"{name} = {value!r}; expected {len(STATE_NAMES)} {what} "
                         f"({', '.join(STATE_NAMES)}) within {_limit_text(limits)}")
    return arr


def _name_entries(arr, bad, name, span, limits) -> None:
    if np.any(bad):
        entries = ", ".join(f"{STATE_NAMES[i]} = {arr[i]:g}" for i in np.flatnonzero(bad))
        raise ValueError(f"{name}: {entries}; expected every entry in {span} with the "
                         f"limits {_limit_text(limits)}")


def _limit_text(limits) -> str:
    units = {"position": "m", "velocity": "m/s", "angle": "rad", "rate": "rad/s"}
    return ", ".join(f"{g} {v:g} {units[g]}" for g, v in limits.items())


def real_array(value) -> np.ndarray | None:
    """``value`` as a float64 array, or None if it holds anything but real numbers."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        return None
    if arr.dtype == object:
        if not all(is_real(v) for v in arr.ravel()):
            return None
    elif arr.dtype.kind not in "iuf":
        return None
    return arr.astype(np.float64)


def check_target_option(value) -> np.ndarray:
    """The reset option ``target`` as float64 (its shape is the task's to check)."""
    arr = real_array(value)
    if arr is None or not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_TARGET):
        raise ValueError(f"reset option 'target' = {value!r}; expected finite numbers with "
                         f"|entry| <= {MAX_TARGET:g} (the task's target)")
    return arr


MAX_TARGET = STATE_LIMITS["position"]
