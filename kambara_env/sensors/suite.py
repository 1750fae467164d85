"""SensorSuite: every sensor sampled at its own rate between control steps.

Clock: sensor i's n-th sample is at t = n / rate_hz (integer tick counters, so there is
no drift over long runs). A control step [t0, t0 + dt) gets the samples with
t0 - 1e-9 <= t < t0 + dt - 1e-9 s. The state at a sample time is the cubic Hermite
interpolant of the integrator's node states and derivatives (node j at t0 + j dt / k);
accelerations are interpolated linearly from the node derivatives. A sensor with latency
L measures at t and delivers at t + L (sample ``t`` is the delivery time).

Fast API (the env's hot path): ``n = suite.step_arrays(t0, dt, nodes, derivs, thrust,
rng)`` fills the preallocated ``suite.out_sensor`` (int32 sensor index),
``suite.out_t``, ``suite.out_value`` (rows of ``MAX_DIM`` = 6, NaN beyond the sensor's
dim) and ``suite.out_valid`` and returns the count; rows ``[:n]`` are sorted by time
(then sensor index). The arrays are reused (and may be reallocated if a step needs more
room): copy what you keep. ``suite.step(...)`` returns the same as ``SensorSample``
records. One compiled kernel call does everything; random numbers are drawn from the
caller's Generator in blocks into buffers (normals and uniforms) and consumed in order,
so the same seed and call sequence give bit-identical samples.

Invalid samples (dropout, TCM2 magnetometer out of range) have ``valid=False`` and NaN
values. Config files: ``SensorSuite.from_yaml(path)`` or ``SensorSuite.from_name(name)``
(or the constructor with a name such as ``"thesis"`` or a YAML path), resolved by
:func:`kambara_env._config.resolve_config` (``configs/sensors/<name>.yaml``, shipped in the
wheel as ``kambara_env/configs/sensors/``). A config may ``include: <name or path>``
another and then add or override sensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kambara_env import _config
from kambara_env import _packing as packing
from kambara_env._config import is_real, load_yaml_mapping
from kambara_env.sensors import _kernels as K
from kambara_env.sensors.base import Sensor
from kambara_env.sensors.instruments import SENSOR_TYPES
from kambara_env.vehicle.params import VehicleParams

_SUITE_KEYS = ("include", "noise_scale", "sensors")
MAX_NOISE_SCALE = 100.0


@dataclass(frozen=True)
class SensorSample:
    """One delivered reading: sensor name, delivery time [s], SI value, validity."""

    sensor: str
    t: float
    value: np.ndarray
    valid: bool


def resolve_config(name: str | Path) -> Path:
    """Path of a sensor config given by name (``thesis`` -> ``configs/sensors/thesis.yaml``)
    or by path; the ``sensors`` case of :func:`kambara_env._config.resolve_config`."""
    return _config.resolve_config("sensors", name)


def _load(cfg: Any, source: str, depth: int = 0) -> tuple[float, dict]:
    if not isinstance(cfg, dict):
        raise ValueError(f"{source}: expected a mapping with 'sensors', got "
                         f"{type(cfg).__name__}")
    unknown = sorted(set(cfg) - set(_SUITE_KEYS))
    if unknown:
        raise ValueError(f"{source}: unknown key '{unknown[0]}' = {cfg[unknown[0]]!r}; "
                         f"valid keys: {list(_SUITE_KEYS)}")
    noise_scale, sensors = 1.0, {}
    if cfg.get("include") is not None:
        if depth > 8:
            raise ValueError(f"{source}: include nesting too deep")
        path = resolve_config(cfg["include"])
        noise_scale, sensors = _load(load_yaml_mapping(path), str(path), depth + 1)
        sensors = {k: (dict(v), src) for k, (v, src) in sensors.items()}
    if "noise_scale" in cfg:
        noise_scale = cfg["noise_scale"]
        if not (is_real(noise_scale) and 0 <= noise_scale <= MAX_NOISE_SCALE):
            raise ValueError(f"{source}: key 'noise_scale' = {noise_scale!r}; expected a "
                             f"number in [0, {MAX_NOISE_SCALE:g}]")
    own = cfg.get("sensors", {})
    if not isinstance(own, dict):
        raise ValueError(f"{source}: key 'sensors' = {own!r}; expected a mapping of "
                         "sensor name -> settings")
    for name, scfg in own.items():
        if name in sensors and isinstance(scfg, dict) and "type" not in scfg:
            merged = dict(sensors[name][0])
            merged.update(scfg)
            sensors[name] = (merged, source)
        else:
            sensors[name] = (scfg, source)
    return float(noise_scale), sensors


class SensorSuite:
    """All sensors of a config, sampled by one compiled kernel per control step.

    Parameters
    ----------
    config:
        A mapping ``{include?, noise_scale?, sensors: {name: {type: ..., ...}}}`` or the
        name of a config in ``configs/sensors/`` (e.g. ``"thesis"``) or a YAML path.
    source:
        Name used in error messages (the file name).
    params:
        Vehicle constants for the measurement model ``h`` (accelerations from the
        dynamics); the data itself uses the derivatives handed to :meth:`step`.
    """

    def __init__(self, config: dict | str | Path, source: str = "<dict>",
                 params: VehicleParams | None = None):
        if isinstance(config, (str, Path)):
            path = resolve_config(config)
            config, source = load_yaml_mapping(path), str(path)
        noise_scale, specs = _load(config, source)
        self.source = source
        self.noise_scale = noise_scale
        self._c = (params or VehicleParams()).kernel_constants()
        sensors: list[Sensor] = []
        for name, (scfg, src) in specs.items():
            if not isinstance(scfg, dict):
                raise ValueError(f"{src}: sensor '{name}': expected a mapping of settings, "
                                 f"got {scfg!r}")
            typ = scfg.get("type")
            if typ not in SENSOR_TYPES:
                raise ValueError(f"{src}: sensor '{name}': key 'type' = {typ!r}; expected "
                                 f"one of {sorted(SENSOR_TYPES)}")
            sensor = SENSOR_TYPES[typ](name, scfg, src, self._c)
            if sensor.enabled:
                sensors.append(sensor)
        self.sensors = sensors
        self.names = tuple(s.name for s in sensors)
        n = len(sensors)
        self._pend_cap = cap = max([int(math.ceil(s.latency_s * s.rate_hz)) + 64
                                    for s in sensors] + [1])
        # one float64 and one int64 buffer; the attributes below are views into them
        i_head = 2 + len(K.F_FIELDS) + len(K.I_FIELDS)
        f_off, i_off, f_len, i_len = packing.layout(K.field_shapes(n, cap), K.F_FIELDS,
                                                    K.I_FIELDS, i_head)
        F, I = np.zeros(f_len), np.zeros(i_len, np.int64)
        I[0], I[1] = n, cap
        I[2:i_head] = np.concatenate([f_off, i_off])
        self.use_buffers(F, I)
        for i, s in enumerate(sensors):
            self._typ[i], self._dims[i] = s.CODE, s.dim
            self._lvl[i], self._comp[i], self._sp[i] = s.lvl, s.comp, s.sp
        self._dt_cache: float | None = None
        self._need = (0, 0, 0)
        self.out_sensor = np.zeros(0, np.int32)
        self.out_t = np.zeros(0)
        self.out_value = np.zeros((0, K.MAX_DIM))
        self.out_valid = np.zeros(0, np.bool_)
        self._normals = np.zeros(0)
        self._unif = np.zeros(0)
        self.reset()

    def use_buffers(self, F: np.ndarray, I: np.ndarray) -> None:
        """Keep the kernel state in ``F``/``I`` (same layout and contents as this suite's
        own): the vector env points each suite at a row of its stacked buffers."""
        n, cap = int(I[0]), int(I[1])
        fields = packing.views(F, I, K.field_shapes(n, cap), K.F_FIELDS, K.I_FIELDS, I[2:])
        for name, view in fields.items():
            setattr(self, "_" + name, view)
        self._F, self._I = F, I

    def __getstate__(self):
        # The named fields are views into _F/_I; a copy (deepcopy, pickle) would copy each
        # view on its own and the kernel (which reads _F/_I) and Python (which reads the
        # views: counters, random-number positions, reset) would drift apart.
        state = self.__dict__.copy()
        for name in K.F_FIELDS + K.I_FIELDS:
            state.pop("_" + name, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.use_buffers(self._F, self._I)

    # ---- construction -------------------------------------------------------------
    @classmethod
    def from_yaml(cls, path: str | Path, params: VehicleParams | None = None) -> SensorSuite:
        """From a YAML path (or a shipped name; see :func:`resolve_config`)."""
        path = resolve_config(path)
        return cls(load_yaml_mapping(path), source=str(path), params=params)

    @classmethod
    def from_name(cls, name: str, params: VehicleParams | None = None) -> SensorSuite:
        return cls.from_yaml(resolve_config(name), params=params)

    def __getitem__(self, name: str) -> Sensor:
        return self.sensors[self.names.index(name)]

    def __len__(self) -> int:
        return len(self.sensors)

    # ---- state ----------------------------------------------------------------------
    def reset(self, t0: float = 0.0, noise_scale: float | None = None) -> None:
        """Clear drift, filters, latency queues, stuck memory and counters; the next
        samples are the first ticks at or after ``t0``. Discards buffered random numbers
        (the next step draws fresh ones from its Generator)."""
        if noise_scale is not None:
            if not (math.isfinite(noise_scale) and noise_scale >= 0):
                raise ValueError(f"noise_scale = {noise_scale!r}; expected a number >= 0")
            self.noise_scale = float(noise_scale)
        self._ticks[:] = np.ceil((t0 - K.TIME_TOL) * self._lvl[:, K.L_RATE])
        for arr in (self._drift, self._lpv, self._flags, self._last, self._pend_t,
                    self._pend_v, self._pend_ok, self._pend_meta, self._counters):
            arr[...] = 0
        self._pos[:] = (len(self._normals), len(self._unif))

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """Per sensor: samples, dropouts, spikes, invalid (TCM2 field out of range),
        stuck, saturated, since the last :meth:`reset`."""
        return {name: dict(zip(K.COUNTER_NAMES, map(int, row), strict=True))
                for name, row in zip(self.names, self._counters, strict=True)}

    # ---- stepping -------------------------------------------------------------------
    def _prepare(self, dt: float) -> None:
        rates = self._lvl[:, K.L_RATE]
        new = int(np.sum(np.floor(dt * rates) + 2))
        lat = self._lvl[:, K.L_LATENCY] > 0
        out = new + int(np.sum(np.where(lat, self._pend_cap, 0)))
        per = np.floor(dt * rates) + 2
        nn = int(np.sum(per * 2 * self._dims))
        nu = int(np.sum(per * (2 + self._dims)))
        self._need = (out, nn, nu)
        if len(self.out_t) < out:
            self.out_sensor = np.zeros(out, np.int32)
            self.out_t = np.zeros(out)
            self.out_value = np.zeros((out, K.MAX_DIM))
            self.out_valid = np.zeros(out, np.bool_)
        self._dt_cache = dt

    def step_arrays(self, t0: float, dt: float, node_states: np.ndarray,
                    node_derivs: np.ndarray, thrust: np.ndarray,
                    rng: np.random.Generator) -> int:
        """Sample [t0, t0 + dt); see the module docstring. ``node_states`` and
        ``node_derivs`` are (k+1, 12) float64 (C-contiguous), ``thrust`` (5,)."""
        if dt != self._dt_cache:
            if not (dt > 0 and math.isfinite(dt)):
                raise ValueError(f"dt = {dt!r}; expected a positive step in seconds")
            self._prepare(dt)
        _, nn, nu = self._need
        pos = self._pos
        if pos[0] + nn > len(self._normals):
            if len(self._normals) < 4 * nn:
                self._normals = np.empty(max(4096, 16 * nn))
            rng.standard_normal(out=self._normals)
            pos[0] = 0
        if pos[1] + nu > len(self._unif):
            if len(self._unif) < 4 * nu:
                self._unif = np.empty(max(4096, 16 * nu))
            rng.random(out=self._unif)
            pos[1] = 0
        n = K.suite_kernel(t0, dt, node_states, node_derivs, thrust, self._F, self._I,
                           self._normals, self._unif, self.noise_scale, self.out_sensor,
                           self.out_t, self.out_value, self.out_valid)
        if n < 0:
            raise RuntimeError("sensor latency queue overflow (step longer than expected)")
        return n

    def step(self, t0: float, dt: float, node_states, node_derivs, thrust,
             rng: np.random.Generator) -> list[SensorSample]:
        """Like :meth:`step_arrays` (validated inputs) but returns ``SensorSample``s."""
        nodes = np.ascontiguousarray(node_states, dtype=np.float64)
        derivs = np.ascontiguousarray(node_derivs, dtype=np.float64)
        u = np.ascontiguousarray(thrust, dtype=np.float64)
        if nodes.ndim != 2 or nodes.shape[0] < 2 or nodes.shape[1] != 12 or (
                derivs.shape != nodes.shape):
            raise ValueError(f"node_states {nodes.shape} and node_derivs {derivs.shape}: "
                             "expected the same shape (k+1, 12) with k >= 1")
        if u.shape != (5,):
            raise ValueError(f"thrust has shape {u.shape}, expected (5,)")
        n = self.step_arrays(float(t0), float(dt), nodes, derivs, u, rng)
        dims, names = self._dims, self.names
        return [SensorSample(names[i], float(self.out_t[r]),
                             self.out_value[r, : dims[i]].copy(), bool(self.out_valid[r]))
                for r, i in enumerate(self.out_sensor[:n].tolist())]
