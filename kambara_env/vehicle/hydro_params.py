"""Parameters of the hydrodynamic plant (:mod:`kambara_env.vehicle.hydro`) and of the ocean current.

The rigid body (mass, inertia, thruster arms, g) stays in :class:`VehicleParams`; this
file adds what the thesis does not model: added mass, quadratic damping, the centres of
gravity and buoyancy as vectors, the buoyancy/weight ratio, and the ocean current.
``configs/vehicle/kambara_hydro.yaml`` gives each value with its source.

Conventions (Fossen 2011, *Handbook of Marine Craft Hydrodynamics and Motion Control*):
body axes x forward, y starboard, z down; the origin of the body frame is the thesis'
centre of gravity, so the thesis vehicle has ``r_g = 0`` and ``r_b = (0, 0, -l6)``.
Added mass and damping are given positive: ``M_A = diag(-X_udot, ...)`` and
``D = diag(-X_u, ...)``, both positive (semi)definite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kambara_env._config import load_yaml_mapping

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
HYDRO_KEYS = ("added_mass", "linear_damping", "quadratic_damping", "r_g", "r_b",
              "buoyancy_ratio")
HYDRO_RANDOMIZE_KEYS = ("added_mass_scale", "linear_damping_scale", "quadratic_damping_scale")
CURRENT_MODELS = ("none", "constant", "gauss_markov")
CURRENT_KEYS = ("model", "speed", "direction_deg", "speed_std", "direction_std_deg",
                "time_constant")


def _vector(value: Any, length: int, key: str, where: str) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=object)
    ok = arr.shape == (length,) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in arr)
    if not ok or not all(math.isfinite(float(v)) for v in arr):
        raise ValueError(f"{where}: key '{key}' = {value!r}; expected {length} finite numbers")
    return tuple(float(v) for v in arr)


def _added_mass_matrix(value: Any, where: str) -> np.ndarray:
    """6 diagonal entries or a symmetric 6x6 nested list -> (6, 6)."""
    arr = np.asarray(value, dtype=object)
    if arr.shape == (6,):
        return np.diag(_vector(value, 6, "added_mass", where))
    if arr.shape == (6, 6):
        rows = [_vector(row, 6, "added_mass", where) for row in value]
        mat = np.array(rows)
        if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(mat).max())):
            raise ValueError(f"{where}: key 'added_mass' is not symmetric; expected a "
                             "symmetric 6x6 matrix (Fossen 2011, eq. 6.43)")
        return mat
    raise ValueError(f"{where}: key 'added_mass' = {value!r}; expected 6 diagonal entries "
                     "or a 6x6 matrix")


def require_positive_definite(mat: np.ndarray, key: str, where: str, strict: bool) -> None:
    """Raise naming ``where``/``key`` and the smallest eigenvalue unless ``mat`` is
    positive definite (``strict``) or positive semidefinite."""
    low = float(np.linalg.eigvalsh(0.5 * (mat + mat.T)).min())
    if (low <= 0.0) if strict else (low < 0.0):
        kind = "positive definite" if strict else "positive semidefinite"
        raise ValueError(f"{where}: key '{key}' is not {kind} (smallest eigenvalue {low:.6g}); "
                         "expected positive entries (Fossen's sign convention: M_A = "
                         "-diag(X_udot, ...), D = -diag(X_u, ...))")


@dataclass(frozen=True)
class HydroParams:
    """Hydrodynamic coefficients in body axes, SI (kg, kg m^2, N s/m, N m s, ...).

    Direct construction checks semidefiniteness only (so that tests can switch terms
    off with zeros); :meth:`from_dict` and :meth:`from_yaml` require what a real vehicle
    has: ``M_A`` positive definite, ``D_l + D_q`` positive definite.
    """

    added_mass: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    """M_A (6, 6), symmetric positive semidefinite [kg, kg m, kg m^2]."""
    linear_damping: tuple[float, ...] = (0.0,) * 6
    """diag(D_l) [N s/m (surge..heave), N m s/rad (roll..yaw)]."""
    quadratic_damping: tuple[float, ...] = (0.0,) * 6
    """diag(D_q) [N s^2/m^2, N m s^2/rad^2]; the damping is D_l + D_q |nu_r|."""
    r_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Centre of gravity in body axes [m] (the origin is the thesis' CG)."""
    r_b: tuple[float, float, float] = (0.0, 0.0, -0.15)
    """Centre of buoyancy in body axes [m]; the thesis' l6 = 0.15 m above the CG."""
    buoyancy_ratio: float = 1.0
    """B / W; the thesis' vehicle is neutrally buoyant (1.0)."""
    coriolis: bool = True
    """Include C_RB + C_A (switched off only by tests comparing with reduced models)."""
    randomize: dict = field(default_factory=dict)
    """Per-episode ranges [low, high] of ``added_mass_scale``, ``linear_damping_scale``,
    ``quadratic_damping_scale`` (used when the env's ``randomize`` asks for ``hydro``)."""

    def __post_init__(self) -> None:
        where = "HydroParams"
        ma = np.array(self.added_mass, dtype=np.float64)
        if ma.shape == (6,):
            ma = np.diag(ma)
        if ma.shape != (6, 6) or not np.all(np.isfinite(ma)):
            raise ValueError(f"{where}: added_mass must be 6 or 6x6 finite numbers")
        ma.setflags(write=False)
        object.__setattr__(self, "added_mass", ma)
        for key, n in (("linear_damping", 6), ("quadratic_damping", 6), ("r_g", 3), ("r_b", 3)):
            object.__setattr__(self, key, _vector(getattr(self, key), n, key, where))
        require_positive_definite(ma, "added_mass", where, strict=False)
        for key in ("linear_damping", "quadratic_damping"):
            require_positive_definite(np.diag(getattr(self, key)), key, where, strict=False)
        ratio = self.buoyancy_ratio
        if not (isinstance(ratio, (int, float)) and math.isfinite(ratio) and ratio > 0):
            raise ValueError(f"{where}: key 'buoyancy_ratio' = {ratio!r}; expected a positive "
                             "finite number (B / W)")
        _check_ranges(self.randomize, HYDRO_RANDOMIZE_KEYS, f"{where}.randomize")

    def scaled(self, added_mass: float = 1.0, linear_damping: float = 1.0,
               quadratic_damping: float = 1.0) -> HydroParams:
        """A copy with the three coefficient sets multiplied (per-episode randomisation)."""
        return HydroParams(self.added_mass * added_mass,
                           tuple(v * linear_damping for v in self.linear_damping),
                           tuple(v * quadratic_damping for v in self.quadratic_damping),
                           self.r_g, self.r_b, self.buoyancy_ratio, self.coriolis,
                           dict(self.randomize))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> HydroParams:
        """Build from a mapping with every key of :data:`HYDRO_KEYS` (``randomize``
        optional); errors name ``source`` and the key."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping of hydrodynamic parameters")
        allowed = (*HYDRO_KEYS, "randomize")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; valid keys: {list(allowed)}")
        missing = [k for k in HYDRO_KEYS if k not in data]
        if missing:
            raise ValueError(f"{source}: missing key(s) {missing}")
        ma = _added_mass_matrix(data["added_mass"], source)
        require_positive_definite(ma, "added_mass", source, strict=True)
        lin = _vector(data["linear_damping"], 6, "linear_damping", source)
        quad = _vector(data["quadratic_damping"], 6, "quadratic_damping", source)
        require_positive_definite(np.diag(lin), "linear_damping", source, strict=False)
        require_positive_definite(np.diag(quad), "quadratic_damping", source, strict=False)
        require_positive_definite(np.diag(lin) + np.diag(quad),
                                  "linear_damping + quadratic_damping", source, strict=True)
        randomize = data.get("randomize", {}) or {}
        _check_ranges(randomize, HYDRO_RANDOMIZE_KEYS, f"{source}: randomize")
        try:
            return cls(ma, lin, quad, _vector(data["r_g"], 3, "r_g", source),
                       _vector(data["r_b"], 3, "r_b", source), data["buoyancy_ratio"],
                       True, {k: tuple(v) for k, v in randomize.items()})
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> HydroParams:
        """Load ``configs/vehicle/kambara_hydro.yaml`` or a file like it."""
        return cls.from_dict(load_yaml_mapping(path), source=str(path))


def _check_ranges(block: Any, allowed: tuple[str, ...], where: str) -> None:
    if not isinstance(block, dict):
        raise ValueError(f"{where} = {block!r}; expected a mapping of ranges")
    bad = sorted(set(block) - set(allowed))
    if bad:
        raise ValueError(f"{where}: unknown key(s) {bad}; valid: {list(allowed)}")
    for key, value in block.items():
        ok = (isinstance(value, (list, tuple)) and len(value) == 2
              and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
              and 0 < value[0] <= value[1])
        if not ok:
            raise ValueError(f"{where}: '{key}' = {value!r}; expected a range [low, high] "
                             "with 0 < low <= high")


@dataclass(frozen=True)
class CurrentParams:
    """Ocean current in the ground frame, horizontal (Fossen 2011, section 8.3).

    ``constant``: speed ``speed`` [m/s] towards ``direction_deg`` (0 = +x north,
    90 = +y east). ``gauss_markov``: speed and direction are each a first-order
    Gauss-Markov process with mean ``speed`` / ``direction_deg``, stationary standard
    deviation ``speed_std`` / ``direction_std_deg`` and time constant
    ``time_constant`` [s]. The speed is not clipped at zero: a negative speed is flow
    the other way.
    """

    model: str = "none"
    speed: float = 0.0
    direction_deg: float = 0.0
    speed_std: float = 0.0
    direction_std_deg: float = 0.0
    time_constant: float = 60.0

    def __post_init__(self) -> None:
        where = "current"
        if self.model not in CURRENT_MODELS:
            raise ValueError(f"{where}: 'model' = {self.model!r}; expected one of "
                             f"{list(CURRENT_MODELS)}")
        for key in CURRENT_KEYS[1:]:
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{where}: '{key}' = {value!r}; expected a finite number")
        for key in ("speed_std", "direction_std_deg"):
            if getattr(self, key) < 0:
                raise ValueError(f"{where}: '{key}' = {getattr(self, key)!r}; expected >= 0")
        if self.time_constant <= 0:
            raise ValueError(f"{where}: 'time_constant' = {self.time_constant!r}; expected a "
                             "positive time constant in seconds")

    @classmethod
    def from_dict(cls, data: Any, source: str = "current") -> CurrentParams:
        """From the env's ``current`` kwarg; errors name ``source`` and the key."""
        if isinstance(data, CurrentParams):
            return data
        if not isinstance(data, dict):
            raise ValueError(f"{source} = {data!r}; expected a mapping with keys "
                             f"{list(CURRENT_KEYS)}")
        unknown = sorted(set(data) - set(CURRENT_KEYS))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; valid: {list(CURRENT_KEYS)}")
        try:
            return cls(**data)
        except ValueError as exc:
            raise ValueError(f"{source}: {str(exc).removeprefix('current: ')}") from None
