"""Strict reading of one sensor's config mapping: every error names the file (source),
the sensor, the key and the value; unknown keys are errors, not silently ignored."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kambara_env._config import is_integer, is_real

DEG = math.pi / 180.0
UNIT_FACTORS = {"": 1.0, "_deg": DEG, "_deg_s": DEG}


class Reader:
    """Pops typed values out of a sensor's mapping and remembers which keys it used."""

    def __init__(self, cfg: Any, source: str, sensor: str):
        self.source = source
        self.sensor = sensor
        if not isinstance(cfg, dict):
            raise ValueError(f"{source}: sensor '{sensor}': expected a mapping of settings, "
                             f"got {type(cfg).__name__} {cfg!r}")
        self.cfg = cfg
        self.used: set[str] = set()

    def error(self, key: str, value: Any, expected: str) -> ValueError:
        return ValueError(f"{self.source}: sensor '{self.sensor}': key '{key}' = {value!r}; "
                          f"expected {expected}")

    def raw(self, key: str, default: Any) -> Any:
        self.used.add(key)
        return self.cfg.get(key, default)

    def _num(self, key: str, value: Any) -> float:
        if not is_real(value) or not math.isfinite(value):
            raise self.error(key, value, "a finite real number")
        return float(value)

    def number(self, key: str, default: float | None, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False,
               allow_none: bool = False) -> float | None:
        value = self.raw(key, default)
        if value is None:
            if allow_none:
                return None
            raise self.error(key, value, "a number")
        v = self._num(key, value)
        if positive and v <= 0:
            raise self.error(key, value, "a positive number")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            span = (f"in [{lo}, {hi}]" if lo is not None and hi is not None
                    else f">= {lo}" if lo is not None else f"<= {hi}")
            raise self.error(key, value, f"a number {span}")
        return v

    def probability(self, key: str, default: float = 0.0) -> float:
        value = self.raw(key, default)
        v = self._num(key, value)
        if not 0.0 <= v <= 1.0:
            raise self.error(key, value, "a probability in [0, 1]")
        return v

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        value = self.raw(key, default)
        if not is_integer(value) or not lo <= value <= hi:
            raise self.error(key, value, f"an integer in [{lo}, {hi}]")
        return int(value)

    def flag(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, value, "true or false")
        return value

    def vector(self, key: str, n: int, default: Any, factor: float = 1.0, *,
               nonneg: bool = False, allow_none: bool = False) -> np.ndarray | None:
        """A scalar (broadcast) or a list of ``n`` numbers, times ``factor``."""
        value = self.raw(key, default)
        if value is None and allow_none:
            return None
        items = value if isinstance(value, (list, tuple)) else [value] * n
        if len(items) != n:
            raise self.error(key, value, f"a number or a list of {n} numbers")
        out = np.array([self._num(key, v) for v in items]) * factor
        if nonneg and np.any(out < 0):
            raise self.error(key, value, "non-negative numbers")
        return out

    def ranges(self, key: str, n: int, default: Any, factor: float = 1.0) -> np.ndarray:
        """``[min, max]`` for all components, or a list of ``n`` such pairs; min < max."""
        value = self.raw(key, default)
        pairs = value
        if (isinstance(value, (list, tuple)) and len(value) == 2
                and not isinstance(value[0], (list, tuple))):
            pairs = [value] * n
        if not isinstance(pairs, (list, tuple)) or len(pairs) != n or not all(
                isinstance(p, (list, tuple)) and len(p) == 2 for p in pairs):
            raise self.error(key, value, f"[min, max] or a list of {n} [min, max] pairs")
        out = np.array([[self._num(key, p[0]), self._num(key, p[1])] for p in pairs]) * factor
        if np.any(out[:, 0] >= out[:, 1]):
            raise self.error(key, value, "min < max")
        return out

    def finish(self) -> None:
        unknown = sorted(set(self.cfg) - self.used)
        if unknown:
            key = unknown[0]
            raise ValueError(
                f"{self.source}: sensor '{self.sensor}': unknown key '{key}' = "
                f"{self.cfg[key]!r}; valid keys: {sorted(self.used)}")
