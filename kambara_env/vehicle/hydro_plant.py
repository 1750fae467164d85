"""The hydrodynamic plant as the env runs it: per-episode parameters and the ocean current.

:class:`HydroPlant` owns the :class:`HydroParams`, the :class:`CurrentParams`, the
episode's kernel constants and the current's state; :meth:`HydroPlant.integrate_nodes`
is the drop-in for :func:`kambara_env.vehicle.dynamics.integrate_nodes_kernel`. The
current is held over a control step and then advanced by one exact step of its
Gauss-Markov process (:func:`gauss_markov_step`).
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env._config import config_dir, resolve_config
from kambara_env.vehicle.hydro import hydro_constants, hydro_integrate_nodes_kernel
from kambara_env.vehicle.hydro_params import CurrentParams, HydroParams
from kambara_env.vehicle.params import VehicleParams

DEFAULT_HYDRO = config_dir("vehicle") / "kambara_hydro.yaml"
# env randomize keys that belong to this plant
CURRENT_RANDOMIZE_KEYS = ("current_speed", "current_direction_deg")


def gauss_markov_step(x: float, mean: float, std: float, time_constant: float, dt: float,
                      noise: float) -> float:
    """One exact step of ``dx = -(x - mean)/tau dt + std sqrt(2/tau) dW``:
    ``x' = mean + a (x - mean) + std sqrt(1 - a^2) noise`` with ``a = exp(-dt/tau)`` and
    ``noise`` a standard normal draw. Stationary mean ``mean``, standard deviation
    ``std``, autocorrelation ``exp(-lag/tau)`` (Fossen 2011, section 8.3.1)."""
    a = math.exp(-dt / time_constant)
    return mean + a * (x - mean) + std * math.sqrt(1.0 - a * a) * noise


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
        self.current = np.zeros(3)
        self.speed = 0.0
        self.direction = 0.0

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
        self.constants = hydro_constants(vehicle, hydro)
        c = self.current_params
        self.mean_speed = (rng.uniform(*self.randomize["current_speed"])
                           if "current_speed" in self.randomize else c.speed)
        direction_deg = (rng.uniform(*self.randomize["current_direction_deg"])
                         if "current_direction_deg" in self.randomize else c.direction_deg)
        self.mean_direction = math.radians(direction_deg)
        self.speed, self.direction = self.mean_speed, self.mean_direction
        if c.model == "gauss_markov":  # start in the stationary distribution
            self.speed += c.speed_std * rng.standard_normal()
            self.direction += math.radians(c.direction_std_deg) * rng.standard_normal()
        self._set_velocity()

    def _set_velocity(self) -> None:
        if self.current_params.model == "none" and not self.randomize.get("current_speed"):
            self.current[:] = 0.0
        else:  # in place: the compiled step reads this array
            self.current[0] = self.speed * math.cos(self.direction)
            self.current[1] = self.speed * math.sin(self.direction)
            self.current[2] = 0.0

    def advance_current(self, dt: float, rng: np.random.Generator) -> None:
        """Advance the Gauss-Markov speed and direction by ``dt`` (no-op otherwise)."""
        c = self.current_params
        if c.model != "gauss_markov":
            return
        n_speed, n_direction = rng.standard_normal(2).tolist()
        self.speed = gauss_markov_step(self.speed, self.mean_speed, c.speed_std,
                                       c.time_constant, dt, n_speed)
        self.direction = gauss_markov_step(self.direction, self.mean_direction,
                                           math.radians(c.direction_std_deg),
                                           c.time_constant, dt, n_direction)
        self._set_velocity()

    def integrate_nodes(self, s, thrust, h, nodes, derivs, work) -> None:
        """RK4 nodes over a control step, current held (the thesis plant's signature)."""
        hydro_integrate_nodes_kernel(s, thrust, self.constants, self.current, h, nodes,
                                     derivs, work)
