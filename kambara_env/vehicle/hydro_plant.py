"""The hydrodynamic plant as the env runs it: per-episode parameters and the ocean current.

:class:`HydroPlant` owns the :class:`HydroParams`, the :class:`CurrentParams`, and one
record of :data:`PLANT_DTYPE`: the episode's kernel constants (the fields of
:class:`~kambara_env.vehicle.hydro.HydroConstants`) and the current's state, with the
standard normals it is driven by. :meth:`HydroPlant.integrate_nodes` is the drop-in for
:func:`kambara_env.vehicle.dynamics.integrate_nodes_kernel`. The current is held over a
control step and then advanced by one exact step of its Gauss-Markov process
(:func:`advance_current_kernel`). The compiled env step
(:mod:`kambara_env.envs.step_kernel`) keeps the record in its own arrays
(:meth:`HydroPlant.use_row`) and runs the same kernels on it, so both paths draw the same
numbers from the same Generator and give the same bits.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from kambara_env._config import config_dir, resolve_config
from kambara_env.vehicle.hydro import (
    CONSTANTS_DTYPE,
    HydroConstants,
    hydro_constants,
    hydro_integrate_nodes_kernel,
)
from kambara_env.vehicle.hydro_params import CurrentParams, HydroParams
from kambara_env.vehicle.params import VehicleParams

DEFAULT_HYDRO = config_dir("vehicle") / "kambara_hydro.yaml"
# env randomize keys that belong to this plant
CURRENT_RANDOMIZE_KEYS = ("current_speed", "current_direction_deg")
N_CURRENT_NORMALS = 512
"""Standard normals drawn at a time for the Gauss-Markov current (two a control step).
Drawing a block gives the same numbers as drawing two at a time (numpy's Generator
fills arrays in stream order)."""

PLANT_DTYPE = np.dtype([(name, CONSTANTS_DTYPE[name].base, CONSTANTS_DTYPE[name].shape)
                        for name in CONSTANTS_DTYPE.names] + [
    ("velocity", "f8", (3,)),  # ground-frame current velocity [m/s], held over a step
    ("gm", "f8", (2,)),        # speed [m/s], direction [rad] now
    ("mean", "f8", (2,)),      # their episode means
    ("std", "f8", (2,)),       # their stationary standard deviations
    ("tau", "f8"),             # their time constant [s]
    ("normals", "f8", (N_CURRENT_NORMALS,)), ("pos", "i8"),  # next unread normal
], align=True)
"""One vehicle's hydrodynamic plant: the episode's constants and the current's state."""


@numba.njit(cache=True)
def gauss_markov_step(x: float, mean: float, std: float, time_constant: float, dt: float,
                      noise: float) -> float:
    """One exact step of ``dx = -(x - mean)/tau dt + std sqrt(2/tau) dW``:
    ``x' = mean + a (x - mean) + std sqrt(1 - a^2) noise`` with ``a = exp(-dt/tau)`` and
    ``noise`` a standard normal draw. Stationary mean ``mean``, standard deviation
    ``std``, autocorrelation ``exp(-lag/tau)`` (Fossen 2011, section 8.3.1)."""
    a = math.exp(-dt / time_constant)
    return mean + a * (x - mean) + std * math.sqrt(1.0 - a * a) * noise


@numba.njit(cache=True)
def current_velocity_kernel(rows, i):
    """Record ``rows[i]``'s ground-frame current velocity from its speed and direction
    (0 = +x north, pi/2 = +y east; horizontal)."""
    r = rows[i]
    speed, direction = r.gm[0], r.gm[1]
    r.velocity[0] = speed * math.cos(direction)
    r.velocity[1] = speed * math.sin(direction)
    r.velocity[2] = 0.0


@numba.njit(cache=True)
def advance_current_kernel(rows, i, dt):
    """Advance record ``rows[i]``'s Gauss-Markov speed and direction by ``dt`` with its
    next two normals (speed, then direction) and set the velocity; the caller makes sure
    two are left (:meth:`HydroPlant.refill`)."""
    r = rows[i]
    p = r.pos
    for j in range(2):
        r.gm[j] = gauss_markov_step(r.gm[j], r.mean[j], r.std[j], r.tau, dt, r.normals[p + j])
    r.pos = p + 2
    current_velocity_kernel(rows, i)


def load_hydro(spec) -> HydroParams:
    """``None``/``"default"`` (``configs/vehicle/kambara_hydro.yaml``), a config name
    (``"kambara_hydro"``), a YAML path or a mapping."""
    if isinstance(spec, HydroParams):
        return spec
    if spec is None or spec == "default":
        return HydroParams.from_yaml(DEFAULT_HYDRO)
    if isinstance(spec, dict):
        return HydroParams.from_dict(spec, source="hydro kwargs")
    return HydroParams.from_yaml(resolve_config("vehicle", spec))


class HydroPlant:
    """Fossen-form truth for :class:`kambara_env.envs.env.KambaraEnv` (``plant="hydrodynamic"``).

    ``randomize`` may hold ``current_speed`` [m/s] and ``current_direction_deg`` ranges
    (the episode's mean current, drawn uniformly) and ``hydro: true`` (draw the
    coefficient scales from the ranges in the hydro file).
    """

    def __init__(self, hydro: HydroParams, current: CurrentParams, randomize: dict | None = None):
        self.hydro = hydro
        self.current_params = current
        self.randomize = dict(randomize or {})
        self.constants: HydroConstants | None = None
        self.use_row(np.zeros(1, PLANT_DTYPE), 0, copy=False)

    def use_row(self, rows: np.ndarray, i: int, copy: bool = True) -> None:
        """Keep the plant's record in ``rows[i]`` (:data:`PLANT_DTYPE`; its values copied
        in first if ``copy``): ``current`` and ``constants`` become views of it."""
        if copy:
            rows[i] = self._rows[self._i]
        self._rows, self._i = rows, i
        self.current = rows["velocity"][i]
        self._gm, self._pos = rows["gm"][i], rows["pos"][i:i + 1]
        self._normals = rows["normals"][i]
        if self.constants is not None:
            self.constants = HydroConstants(*(rows[name][i] for name in HydroConstants._fields))

    def __getstate__(self):
        # a copy (deepcopy, pickle) copies each view on its own: keep the record alone
        # and make the views again (a vector env then points them at its copied records)
        state = {k: v for k, v in self.__dict__.items()
                 if k not in ("current", "_gm", "_pos", "_normals", "constants")}
        state["_rows"], state["_i"] = self._rows[self._i:self._i + 1].copy(), 0
        state["_has_constants"] = self.constants is not None
        return state

    def __setstate__(self, state) -> None:
        has_constants = state.pop("_has_constants")
        self.__dict__.update(state)
        self.constants = () if has_constants else None
        self.use_row(self._rows, 0, copy=False)

    @property
    def speed(self) -> float:
        """The current's speed now [m/s]."""
        return float(self._gm[0])

    @property
    def direction(self) -> float:
        """The current's direction now [rad] (0 = +x, pi/2 = +y)."""
        return float(self._gm[1])

    @property
    def mean_speed(self) -> float:
        return float(self._rows["mean"][self._i, 0])

    @property
    def mean_direction(self) -> float:
        return float(self._rows["mean"][self._i, 1])

    def reset(self, vehicle: VehicleParams, rng: np.random.Generator) -> None:
        """Episode constants for ``vehicle`` (already mass/inertia-scaled) and the initial
        current; every draw from ``rng``."""
        hydro = self.hydro
        if self.randomize.get("hydro"):
            scales = {k: rng.uniform(*v) for k, v in hydro.randomize.items()}
            hydro = hydro.scaled(scales.get("added_mass_scale", 1.0),
                                 scales.get("linear_damping_scale", 1.0),
                                 scales.get("quadratic_damping_scale", 1.0))
        self.episode_hydro = hydro
        rows, i = self._rows, self._i
        constants = hydro_constants(vehicle, hydro)
        for name in HydroConstants._fields:
            rows[name][i] = getattr(constants, name)
        self.constants = HydroConstants(*(rows[name][i] for name in HydroConstants._fields))
        c = self.current_params
        speed = (rng.uniform(*self.randomize["current_speed"])
                 if "current_speed" in self.randomize else c.speed)
        direction_deg = (rng.uniform(*self.randomize["current_direction_deg"])
                         if "current_direction_deg" in self.randomize else c.direction_deg)
        mean = rows["mean"][i]
        mean[:] = speed, math.radians(direction_deg)
        std = rows["std"][i]
        std[:] = c.speed_std, math.radians(c.direction_std_deg)
        rows["tau"][i] = c.time_constant
        self._gm[:] = mean
        if c.model == "gauss_markov":  # start in the stationary distribution
            self._gm[0] += std[0] * rng.standard_normal()
            self._gm[1] += std[1] * rng.standard_normal()
        self._pos[0] = N_CURRENT_NORMALS  # fresh normals at the first advance
        if c.model == "none" and not self.randomize.get("current_speed"):
            self.current[:] = 0.0
        else:
            current_velocity_kernel(rows, i)

    def refill(self, rng: np.random.Generator) -> None:
        """Draw a fresh block of normals from ``rng`` if fewer than a step's two are left
        (the Gauss-Markov current only)."""
        if self.current_params.model == "gauss_markov" and self._pos[0] + 2 > N_CURRENT_NORMALS:
            rng.standard_normal(out=self._normals)
            self._pos[0] = 0

    def advance_current(self, dt: float, rng: np.random.Generator) -> None:
        """Advance the Gauss-Markov speed and direction by ``dt`` with normals from
        ``rng`` (no-op otherwise)."""
        if self.current_params.model != "gauss_markov":
            return
        self.refill(rng)
        advance_current_kernel(self._rows, self._i, dt)

    def integrate_nodes(self, s, thrust, h, nodes, derivs, work) -> None:
        """RK4 nodes over a control step, current held (the thesis plant's signature)."""
        hydro_integrate_nodes_kernel(s, thrust, self.constants, self.current, h, nodes,
                                     derivs, work)
