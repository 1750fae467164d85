"""Physical constants of the AUV Kambara.

Every number cites the thesis "An Inertial Navigation System for the AUV Kambara"
(ANU, the project's seed text): Appendix A (geometry, masses, lengths l1..l12) and the
MATLAB script of Appendix C (friction coefficients, g, the inertia formulas). Thruster
limits and time constants are *not* in the thesis; the defaults here are assumptions
stated next to each field.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kambara_env._config import load_yaml_mapping, require_positive, resolve_config
from kambara_env.vehicle.hydro_params import HYDRO_KEYS

N_THRUSTERS = 5

# Fields that must be strictly positive (masses, radii, chamber/motor lengths, g, ...).
# l1..l12 are signed offsets (l10 and l12 are negative in Appendix A), so only their
# finiteness is checked.
_POSITIVE_FIELDS = (
    "m_bottom", "r_bottom", "len_bottom", "m_top", "r_top", "len_top",
    "m_motor", "r_motor", "len_motor", "g", "mass_scale", "inertia_scale",
    "mu_x", "mu_y", "mu_z", "mu_phi", "mu_theta", "mu_psi",
)
_OPTIONAL_FIELDS = ("mass_scale", "inertia_scale")
_PER_THRUSTER_FIELDS = (
    "thrust_forward_max", "thrust_reverse_max", "thruster_time_constant", "thruster_deadband",
)


@dataclass(frozen=True)
class VehicleParams:
    """Kambara's constants, SI units throughout.

    Inertia is not a field: :attr:`inertia` computes it from the geometry with the
    formulas of the thesis script (Appendix C), which give Ixx = 9.9294,
    Iyy = 10.4955 and Izz = 26.1265 kg m^2 for the thesis vehicle. The printed
    Appendix A formula for Izz is garbled; the script's formula is the one used.
    """

    m_bottom: float = 50.0
    """Mass of the bottom (battery) chamber [kg], Appendix A."""
    r_bottom: float = 0.135
    """Radius of the bottom chamber [m]."""
    len_bottom: float = 0.7
    """Length of the bottom chamber [m]."""
    m_top: float = 25.0
    """Mass of the top chamber [kg]."""
    r_top: float = 0.135
    """Radius of the top chamber [m]."""
    len_top: float = 0.55
    """Length of the top chamber [m]."""
    m_motor: float = 7.0
    """Mass of one of the five motors [kg] (modelled as cylinders)."""
    r_motor: float = 0.05
    """Radius of a motor [m]."""
    len_motor: float = 0.4
    """Length of a motor [m]."""
    l1: float = 0.28
    """Lateral arm of the vertical thrusters T3, T4 [m]: roll moment (T3 - T4) l1."""
    l2: float = 0.52
    """Lateral arm of the horizontal thrusters T1, T2 [m]: yaw moment (T1 - T2) l2."""
    l3: float = 0.22
    """Longitudinal arm of T3, T4 [m]: pitch moment (T3 + T4) l3."""
    l4: float = 0.54
    """Longitudinal arm of the aft vertical thruster T5 [m]: pitch moment -T5 l4."""
    l5: float = 0.10
    """Vertical arm of T1, T2 [m]: forward thrust pitches by -(T1 + T2) l5."""
    l6: float = 0.15
    """Height of the centre of buoyancy above the centre of gravity [m]."""
    l7: float = 0.38
    """Offset of the top chamber's axis from the centre of gravity [m]."""
    l8: float = 0.05
    """Offset of the bottom chamber's axis [m]."""
    l9: float = 0.01
    """Appendix A geometry offset [m] (motor positions)."""
    l10: float = -0.01
    """Appendix A geometry offset [m] (top chamber, longitudinal)."""
    l11: float = 0.04
    """Appendix A geometry offset [m] (bottom chamber, longitudinal)."""
    l12: float = -0.10
    """Appendix A geometry offset [m] (motor positions)."""
    mu_x: float = 10.0
    """Linear friction on surge velocity [N s/m], script value ``ux = 10``."""
    mu_y: float = 10.0
    """Linear friction on sway velocity [N s/m]."""
    mu_z: float = 10.0
    """Linear friction on heave velocity [N s/m]."""
    mu_phi: float = 10.0
    """Friction on roll rate [N m s/rad]."""
    mu_theta: float = 10.0
    """Friction on pitch rate [N m s/rad]."""
    mu_psi: float = 10.0
    """Friction on yaw rate [N m s/rad]."""
    g: float = 9.81
    """Gravitational acceleration [m/s^2]."""
    thrust_forward_max: tuple[float, ...] = field(default=(20.0,) * N_THRUSTERS)
    """Largest forward thrust per thruster [N]. Assumed (not in the thesis): the thesis'
    test inputs reach 4 N, and ~20 N is typical of thrusters of Kambara's size."""
    thrust_reverse_max: tuple[float, ...] = field(default=(15.0,) * N_THRUSTERS)
    """Largest reverse thrust per thruster [N] (magnitude). Assumed: propellers give less
    thrust in reverse."""
    thruster_time_constant: tuple[float, ...] = field(default=(0.1,) * N_THRUSTERS)
    """First-order lag of each thruster [s]. Assumed."""
    thruster_deadband: tuple[float, ...] = field(default=(0.02,) * N_THRUSTERS)
    """Command magnitude below which a thruster gives no thrust (fraction of full scale)."""
    mass_scale: float = 1.0
    """Multiplies the total mass M (not a thesis constant: the env's per-episode
    randomisation and the filter's mismatch use it; optional in config files)."""
    inertia_scale: float = 1.0
    """Multiplies (Ixx, Iyy, Izz) after the geometry formulas (as ``mass_scale``)."""

    def __post_init__(self) -> None:
        for name in _PER_THRUSTER_FIELDS:
            value = getattr(self, name)
            if np.ndim(value) == 0:
                value = (float(value),) * N_THRUSTERS
            value = tuple(float(v) for v in value)
            if len(value) != N_THRUSTERS:
                raise ValueError(
                    f"VehicleParams.{name} has {len(value)} entries, expected {N_THRUSTERS} "
                    "(one per thruster T1..T5)"
                )
            object.__setattr__(self, name, value)
        for f in dataclasses.fields(self):
            for v in np.atleast_1d(getattr(self, f.name)):
                if not math.isfinite(float(v)):
                    raise ValueError(f"VehicleParams.{f.name} = {v!r} is not finite")
        for name in _POSITIVE_FIELDS:
            require_positive(getattr(self, name), key=name, where="VehicleParams")
        for name in ("thrust_forward_max", "thrust_reverse_max", "thruster_time_constant"):
            for v in getattr(self, name):
                require_positive(v, key=name, where="VehicleParams")
        for v in self.thruster_deadband:
            if not 0.0 <= v < 1.0:
                raise ValueError(
                    f"VehicleParams.thruster_deadband entry {v!r} is outside [0, 1): "
                    "expected a fraction of full-scale command"
                )

    # ---- derived quantities -------------------------------------------------------
    @property
    def mass(self) -> float:
        """Total mass M = m_bottom + m_top + 5 m_motor [kg] (Appendix A): 110 kg, times
        ``mass_scale``."""
        return (self.m_bottom + self.m_top + N_THRUSTERS * self.m_motor) * self.mass_scale

    @property
    def inertia(self) -> tuple[float, float, float]:
        """(Ixx, Iyy, Izz) [kg m^2] from the script's formulas (Appendix C).

        Chambers and motors are cylinders; parallel-axis terms place them at the offsets
        l1..l12. The formulas are transcribed term by term from the script::

            Ixx = mt(Rt^2/2 + l7^2) + mb(Rb^2/2 + l8^2) + mm(3Rm^2 + Lm^2)/4
                  + mm(3 l9^2 + 2 l1^2) + mm(Rm^2 + 2 l6^2 + 2 l2^2)
            Iyy = mt(3Rt^2 + Lt^2)/12 + mt(l10^2 + l7^2) + mb(3Rb^2 + Lb^2)/12
                  + mb(l11^2 + l8^2) + 5 mm(3Rm^2 + Lm^2)/12
                  + mm(2 l6^2 + 2 l12^2 + 3 l9^2 + l4^2 + 2 l3^2)
            Izz = mt(3Rt^2 + Lt^2 + l10^2)/2 + mb(3Rb^2 + Lb^2 + 2 l11^2)/2 + 3 mm Rm^2/2
                  + 2 mm(l3^2 + l1^2 + l4^2/2) + mm(3Rm^2 + Lm^2)/6 + 2 mm(l12^2 + l2^2)
        """
        mt, rt, lt = self.m_top, self.r_top, self.len_top
        mb, rb, lb = self.m_bottom, self.r_bottom, self.len_bottom
        mm, rm, lm = self.m_motor, self.r_motor, self.len_motor
        l1, l2, l3, l4, l6 = self.l1, self.l2, self.l3, self.l4, self.l6
        l7, l8, l9, l10, l11, l12 = self.l7, self.l8, self.l9, self.l10, self.l11, self.l12
        ixx = (
            mt * (0.5 * rt**2 + l7**2)
            + mb * (0.5 * rb**2 + l8**2)
            + 0.25 * mm * (3 * rm**2 + lm**2)
            + mm * (3 * l9**2 + 2 * l1**2)
            + mm * (rm**2 + 2 * l6**2 + 2 * l2**2)
        )
        iyy = (
            mt * (3 * rt**2 + lt**2) / 12
            + mt * (l10**2 + l7**2)
            + mb * (3 * rb**2 + lb**2) / 12
            + mb * (l11**2 + l8**2)
            + 5 * mm * (3 * rm**2 + lm**2) / 12
            + mm * (2 * l6**2 + 2 * l12**2 + 3 * l9**2 + l4**2 + 2 * l3**2)
        )
        izz = (
            0.5 * mt * (3 * rt**2 + lt**2 + l10**2)
            + 0.5 * mb * (3 * rb**2 + lb**2 + 2 * l11**2)
            + 1.5 * mm * rm**2
            + 2 * mm * (l3**2 + l1**2 + 0.5 * l4**2)
            + mm * (3 * rm**2 + lm**2) / 6
            + 2 * mm * (l12**2 + l2**2)
        )
        k = self.inertia_scale
        return (ixx * k, iyy * k, izz * k)

    def kernel_constants(self) -> np.ndarray:
        """The constants the compiled dynamics kernel reads, packed in a read-only float64
        array (computed once per instance). Layout (see :mod:`kambara_env.vehicle.dynamics`): M,
        Ixx, Iyy, Izz, l1, l2, l3, l4, l5, l6, mu_x, mu_y, mu_z, mu_phi, mu_theta, mu_psi, g.
        """
        return self._nominal_constants

    @functools.cached_property
    def _nominal_constants(self) -> np.ndarray:
        # Computed once per (frozen) instance; read-only so no caller can corrupt it.
        ixx, iyy, izz = self.inertia
        out = np.array(
            [
                self.mass, ixx, iyy, izz, self.l1, self.l2, self.l3, self.l4, self.l5,
                self.l6, self.mu_x, self.mu_y, self.mu_z, self.mu_phi, self.mu_theta,
                self.mu_psi, self.g,
            ],
            dtype=np.float64,
        )
        out.setflags(write=False)
        return out

    # ---- construction -------------------------------------------------------------
    @classmethod
    def thesis(cls) -> VehicleParams:
        """The vehicle of the thesis (Appendix A and C)."""
        return cls()

    def to_dict(self) -> dict[str, Any]:
        """Plain (YAML/JSON-able) dict of every field."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> VehicleParams:
        """Build from a mapping that names every field exactly once.

        Raises
        ------
        ValueError
            On an unknown key, a missing key, a non-numeric value or a non-positive
            value where one must be positive; the message names ``source``, the key, the
            value and what was expected.
        """
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping of vehicle parameters, got "
                             f"{type(data).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        hydro = sorted(set(unknown) & set(HYDRO_KEYS))
        if hydro:
            raise ValueError(
                f"{source}: {hydro} are hydrodynamic coefficients, not rigid-body vehicle "
                "parameters: give this file as hydro=... (e.g. hydro='kambara_hydro') and "
                "select the Fossen-form plant with plant='hydrodynamic'; vehicle= takes the "
                "rigid body (default 'thesis', or 'kambara')")
        if unknown:
            raise ValueError(f"{source}: unknown vehicle key(s) {unknown}; valid keys: {names}")
        missing = [n for n in names if n not in data and n not in _OPTIONAL_FIELDS]
        if missing:
            raise ValueError(f"{source}: missing vehicle key(s) {missing}")
        values: dict[str, Any] = {}
        for name in names:
            if name not in data:
                continue
            raw = data[name]
            if name in _PER_THRUSTER_FIELDS:
                items = raw if isinstance(raw, (list, tuple)) else [raw]
                values[name] = tuple(_number(v, source, name) for v in items)
            else:
                values[name] = _number(raw, source, name)
        for name in _POSITIVE_FIELDS:
            if name in values:
                require_positive(values[name], key=name, where=source)
        try:
            return cls(**values)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> VehicleParams:
        """Load from a YAML file such as ``configs/vehicle/kambara.yaml`` (or a shipped
        vehicle config's name, ``"kambara"``; see :func:`kambara_env._config.resolve_config`)."""
        path = resolve_config("vehicle", path)
        return cls.from_dict(load_yaml_mapping(path), source=str(path))


def _number(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{source}: key '{key}' = {value!r} is not a number; expected a "
                         "real number in SI units")
    return float(value)
