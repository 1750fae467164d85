"""The estimator protocol: what the env hands an estimator and what it expects back.

Any object with these members runs inside :class:`~kambara_env.envs.env.KambaraEnv`
(``estimator="package.module:Class"``, a class or a factory), gets the same ``info``
diagnostics, ``kambara evaluate`` and ``kambara sweep`` as the built-ins, and works in the
vector env (its Python loop). The built-ins (``kf``, ``ekf``, ``ukf``:
:class:`~kambara_env.fusion.estimation.StateEstimator`; ``complementary``:
:class:`~kambara_env.fusion.complementary.ComplementaryFilter`) implement it too.

Construction
------------
``factory(sensors, params, config)``, called once by the env:

``sensors`` : list of :class:`SensorDescription`
    One per sensor of the suite, in suite order.
``params`` : :class:`~kambara_env.vehicle.params.VehicleParams`
    The vehicle the estimator is told about: ``estimator_mismatch`` (mass, inertia)
    already applied, so it may differ from the plant.
``config`` : dict
    The env's ``estimator_config`` mapping, unchanged (the key ``initial_std`` also sets
    the env's draw of the initial estimate, below).

State and shapes (filterpy conventions; n >= 12)
------------------------------------------------
``x`` : (n,) float array
    The estimate; its first 12 entries are the vehicle state in the thesis order
    ``x, dx, y, dy, z, dz, phi, dphi, theta, dtheta, psi, dpsi`` (SI, z down, angles in
    rad); entries 12.. are the estimator's own extra states (biases, ...).
``P`` : (n, n) float array
    Its covariance: symmetric positive semi-definite. The env scores NEES with
    ``P[:12, :12]`` and reports ``sqrt(diag P[:12, :12])`` as ``info["estimate_std"]``,
    so P should be the estimator's honest belief about its error.

Calls, in the env's order for every control step [t, t + dt)
-------------------------------------------------------------
``reset(x0, P0)``
    At every episode start: ``x0`` (12,) = truth + a draw with covariance ``P0`` (12, 12)
    = ``diag(initial_std^2)``; extra states start where the estimator chooses.
``predict(thrust, dt)``
    ``thrust`` (5,) [N] is the thrust the estimator believes is applied from now on
    (held until the next ``predict``; the commanded thrust through the believed lag);
    advance the estimate by ``dt >= 0`` seconds, x(t + dt) = f(x(t), thrust). The env
    calls ``predict(thrust, 0.0)`` at the start of every step, so that samples at the
    step's first instant are modelled with the new thrust, then once before every
    sample later than the last one, and once to the end of the step.
``update(sensor, z, t) -> UpdateResult``
    One valid sample ``z`` (dim,) of the sensor named ``sensor`` (a
    :attr:`SensorDescription.name`), delivered at time ``t`` [s since reset], always
    after the ``predict`` that brought the estimate to ``t``. Invalid samples (dropout,
    compass field out of range) are not passed. A typical update is
    ``y = z - h(x, u)`` (angle components wrapped), ``S = H P H' + R``,
    ``nis = y' S^-1 y``, accept if ``nis`` is below a chi-square gate.

``probe(sensor, z, t) -> UpdateResult`` (optional)
    The innovation statistics of a sample *without* fusing it: the env's health
    monitor (:mod:`kambara_env.fusion.health`) calls it for the samples of a sensor it
    has isolated. Without it the host calls ``update`` on a deep copy of the estimator
    (sharing the sensor descriptions and the parameters) and drops the copy.

A checking host (:class:`~kambara_env.fusion.hosted.HostedEstimator`) runs every
estimator other than ``kf``/``ekf``/``ukf``: it checks ``x`` after every call and ``x``,
``P`` after ``reset`` and at the end of every env step. A non-finite ``x``/``P``, a ``P``
that is not symmetric positive semi-definite, a wrong shape, an ``update`` that returns
no :class:`UpdateResult`, or an exception raised by the estimator stops the episode with
an :class:`~kambara_env.fusion.hosted.EstimatorError` naming the estimator, the env step,
the call and what was wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

N_VEHICLE_STATES = 12
PROTOCOL_MEMBERS = ("reset", "predict", "update", "x", "P")
"""What an estimator must have: three methods and two attributes (or properties)."""


@dataclass(frozen=True)
class UpdateResult:
    """What one :meth:`Estimator.update` reports (the env's ``info`` diagnostics).

    ``accepted``: the sample changed the estimate (False: gated or rejected).
    ``innovation`` (dim,): y = z - h(x_prior) in the space the estimator compared
    (the built-in ``kf`` compares attitude-compensated, ground-frame quantities).
    ``S`` (dim, dim): the innovation covariance it believed.
    ``nis``: y' S^-1 y (NaN if the estimator has none); the env sums it over the
    accepted samples into ``info["nis"]`` with ``dim`` degrees of freedom each, over all
    of them into ``info["nis_all"]``, and its health monitor tests it (a NaN is no
    evidence either way).
    """

    accepted: bool
    innovation: np.ndarray
    S: np.ndarray
    nis: float


@dataclass(frozen=True)
class SensorDescription:
    """One sensor as the estimator sees it (built from the suite's
    :class:`~kambara_env.sensors.base.Sensor`, the same model that generates the data).

    ``name``, ``type`` (``depth``, ``accelerometer``, ``tcm2``, ``dgs3``, ``motionpak``,
    ``dvl``, ``usbl``), ``dim`` and ``output_names`` (SI units), ``rate_hz`` and
    ``latency_s`` (sample n is delivered at n / rate_hz s).

    ``h(x, thrust) -> (dim,)``: the expected reading of the 12-state ``x`` with the
    thrust [N], including the bias the filter is told about; angles wrapped to
    [-pi, pi). ``jacobian(x, thrust) -> (dim, 12)``: dh/dx. ``R`` (dim, dim): the
    white-noise covariance the filter is told (``filter_model`` and the
    ``estimator_mismatch`` noise scale applied; quantisation included). ``angle_components``:
    output indices that are angles (wrap their residuals). ``bias_walk`` (dim,) and
    ``bias_tau_s``: the drift density per output [unit/sqrt(s)] and its correlation time
    (None: random walk), for estimators that carry bias states. ``output_range``
    (dim, 2): the saturation limits [low, high] (a reading at a limit is clipped). ``model``: the
    :class:`~kambara_env.sensors.base.Sensor` itself, for estimators that want more.
    ``resolution`` (dim,): each output's quantisation step (0: none) and ``noise_var``
    (dim,): its white-noise variance without the step's resolution^2/12 that ``R``
    includes: what :mod:`estimators.quantised` (``quantum=(resolution, noise_var)`` of
    the library's filters) reads a quantised output with.
    """

    name: str
    type: str
    dim: int
    output_names: tuple[str, ...]
    rate_hz: float
    latency_s: float
    h: Callable[[np.ndarray, np.ndarray], np.ndarray]
    jacobian: Callable[[np.ndarray, np.ndarray], np.ndarray]
    R: np.ndarray
    angle_components: tuple[int, ...]
    bias_walk: np.ndarray
    bias_tau_s: float | None
    output_range: np.ndarray
    model: object = None
    resolution: np.ndarray | None = None
    noise_var: np.ndarray | None = None


@runtime_checkable
class Estimator(Protocol):
    """The protocol of the module docstring (``isinstance`` checks the members exist)."""

    x: np.ndarray
    P: np.ndarray

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None: ...

    def predict(self, thrust: np.ndarray, dt: float) -> None: ...

    def update(self, sensor: str, z: np.ndarray, t: float) -> UpdateResult: ...


def describe_sensors(suite, noise_scale: float = 1.0) -> list[SensorDescription]:
    """The :class:`SensorDescription` of every sensor of ``suite``; ``noise_scale``
    multiplies every believed noise std (the ``estimator_mismatch`` knob), so R is
    scaled by its square, as the built-ins scale theirs."""
    out = []
    for s in suite.sensors:
        out.append(SensorDescription(
            name=s.name, type=s.TYPE, dim=s.dim, output_names=tuple(s.OUTPUT_NAMES),
            rate_hz=float(s.rate_hz), latency_s=float(s.latency_s), h=s.h,
            jacobian=s.jacobian, R=np.array(s.R * noise_scale**2),
            angle_components=tuple(s.angle_components), bias_walk=s.bias_walk.copy(),
            bias_tau_s=s.bias_tau_s, output_range=s.output_range, model=s,
            resolution=s.resolution,
            noise_var=s.noise_var * noise_scale**2))
    return out


def missing_members(obj) -> list[str]:
    """The protocol members ``obj`` lacks (methods must be callable)."""
    missing = []
    for name in PROTOCOL_MEMBERS:
        if name in ("x", "P"):
            if not hasattr(obj, name):
                missing.append(name)
        elif not callable(getattr(obj, name, None)):
            missing.append(f"{name}()")
    return missing
