"""Estimators behind the protocol: resolving ``estimator=``, checking what comes back,
and the env's per-step fusion loop (the Python path every estimator can take).

``estimator=`` accepts a built-in name (:data:`BUILTINS`), an import path
``"package.module:Class"`` (the module is imported with the normal ``sys.path``; the
attribute may be dotted, ``"pkg.mod:Outer.Inner"``), or a class or factory callable
``factory(sensors, params, config)`` (:mod:`kambara_env.fusion.protocol`). Every
estimator other than ``kf``/``ekf``/``ukf`` (which are
:class:`~kambara_env.fusion.estimation.StateEstimator` and keep the compiled ``kf`` path)
runs inside a :class:`HostedEstimator`, which checks each result and counts what the env
reports in ``info``.
"""

from __future__ import annotations

import copy
import importlib
import math

import numpy as np

from kambara_env.fusion.estimation import ESTIMATORS, EstimatorSettings, StateEstimator
from kambara_env.fusion.health import HEALTH_KEY, S_FUSED, S_REJECTED
from kambara_env.fusion.protocol import (
    N_VEHICLE_STATES,
    UpdateResult,
    describe_sensors,
    missing_members,
)

BUILTINS = (*ESTIMATORS, "complementary")


class EstimatorError(RuntimeError):
    """An estimator could not be built, broke the protocol, or failed mid-episode."""


def spec_label(spec) -> str:
    """A printable name of an ``estimator=`` value (the import path, or the class name)."""
    if isinstance(spec, str):
        return spec
    return f"{getattr(spec, '__module__', '?')}:{getattr(spec, '__qualname__', repr(spec))}"


def resolve_factory(spec):
    """The factory of a non-Kalman ``estimator=`` value; errors name the value and what
    was expected."""
    if spec == "complementary":
        from kambara_env.fusion.complementary import ComplementaryFilter

        return ComplementaryFilter
    if callable(spec):
        return spec
    if not isinstance(spec, str) or ":" not in spec:
        raise ValueError(f"estimator = {spec!r}; expected one of {list(BUILTINS)}, an import "
                         "path 'package.module:Class', or a class/factory")
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"estimator = {spec!r}: an import path needs both parts, "
                         "'package.module:Class'")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"estimator = {spec!r}: module {module_name!r} cannot be imported "
                         f"({exc}); is its folder on sys.path?") from None
    owner = f"module {module_name!r}"
    for k, part in enumerate(parts := attr.split(".")):
        if not hasattr(obj, part):
            raise ValueError(f"estimator = {spec!r}: {owner} has no attribute {part!r}")
        obj = getattr(obj, part)
        owner = repr(f"{module_name}:{'.'.join(parts[:k + 1])}")
    if not callable(obj):
        raise ValueError(f"estimator = {spec!r}: {attr!r} is of type {type(obj).__name__}, "
                         "expected a class or factory")
    return obj


def check_spec(spec) -> None:
    """Raise ValueError if ``spec`` names no estimator (what the CLI checks up front)."""
    if isinstance(spec, str) and spec in ESTIMATORS:
        return
    factory = resolve_factory(spec)
    if isinstance(factory, type):
        _check_members(factory, spec_label(spec), methods_only=True)


def _check_members(obj, label: str, methods_only: bool = False) -> None:
    missing = [m for m in missing_members(obj) if not methods_only or m.endswith("()")]
    if missing:
        raise EstimatorError(f"estimator {label!r} lacks protocol member(s) {missing}; an "
                             "estimator needs reset(x0, P0), predict(thrust, dt), "
                             "update(sensor, z, t) and the attributes x, P "
                             "(kambara_env.fusion.protocol)")


def build_estimator(spec, suite, params, config: dict, noise_scale: float | None = None):
    """The env's estimator: a :class:`StateEstimator` for ``kf``/``ekf``/``ukf`` (with
    ``config`` as :class:`EstimatorSettings`), else the factory's object in a
    :class:`HostedEstimator`. ``noise_scale``: the ``estimator_mismatch`` one (None:
    not given), which scales every believed R."""
    if isinstance(spec, str) and spec in ESTIMATORS:
        return StateEstimator(spec, suite, params, estimator_settings(config, noise_scale))
    label = spec_label(spec)
    factory = resolve_factory(spec)
    if isinstance(factory, type):
        _check_members(factory, label, methods_only=True)
    sensors = describe_sensors(suite, 1.0 if noise_scale is None else noise_scale)
    try:
        impl = factory(sensors, params, {k: v for k, v in config.items() if k != HEALTH_KEY})
    except (ValueError, TypeError) as exc:  # bad config: a ValueError, as every kwarg's
        raise ValueError(f"estimator {label!r} could not be built: {exc}") from exc
    except Exception as exc:
        raise EstimatorError(f"estimator {label!r} could not be built: "
                             f"{type(exc).__name__}: {exc}") from exc
    _check_members(impl, label, methods_only=True)
    host = HostedEstimator(impl, label, [s.name for s in suite.sensors])
    host.shared = (sensors, params)  # what a probe's copy of impl shares with impl
    return host


def estimator_settings(config: dict, noise_scale: float | None = None) -> EstimatorSettings:
    """:class:`EstimatorSettings` of the built-in Kalman filters from ``estimator_config``
    (the mismatch ``noise_scale``, if given, wins over a ``noise_scale`` key)."""
    tuples = ("initial_std", "model_error_time_s")
    cfg = {k: v if v is None or isinstance(v, str) or (k in tuples and np.ndim(v)) else float(v)
           for k, v in config.items() if k != HEALTH_KEY}
    if np.ndim(cfg.get("model_error_time_s", 0.0)):
        cfg["model_error_time_s"] = tuple(float(v) for v in cfg["model_error_time_s"])
    if "initial_std" in cfg:  # numbers of any real type (numpy scalars, a 1-D array)
        cfg["initial_std"] = tuple(float(v) for v in np.ravel(cfg["initial_std"]))
    if noise_scale is not None:
        cfg["noise_scale"] = float(noise_scale)
    return EstimatorSettings(**cfg)


class HostedState:
    """The hosted estimator's last checked ``x`` (n,) and ``P`` (n, n), where the env
    reads them (the built-ins' ``StateEstimator.filter`` holds the same two arrays)."""

    __slots__ = ("x", "P")

    def __init__(self, x: np.ndarray, P: np.ndarray):
        self.x, self.P = x, P


class HostedEstimator:
    """Runs a protocol estimator for the env: forwards the calls, checks every result
    (shapes, finiteness, symmetric PSD covariance), turns an exception raised inside the
    estimator into an :class:`EstimatorError` naming it, and keeps the counters the env
    reports: ``n_gated`` counts the samples the estimator did not accept, ``nis_sum`` /
    ``nis_dof`` the NIS of the accepted ones, ``n_resets`` stays 0 (a hosted estimator's
    own recoveries are its business). ``impl`` is the user's object, ``kind`` its label."""

    def __init__(self, impl, label: str, sensor_names: list[str]):
        self.impl, self.kind = impl, label
        self.sensor_names = sensor_names
        self.n_gated = 0
        self.n_resets = 0
        self.n_updates = 0
        self.nis_sum, self.nis_dof = 0.0, 0
        self.step = 0
        self.shared = ()
        self.filter = HostedState(np.zeros(N_VEHICLE_STATES),
                                  np.eye(N_VEHICLE_STATES))

    # ---- what the env reads --------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        return self.filter.x[:N_VEHICLE_STATES]

    @property
    def P(self) -> np.ndarray:
        return self.filter.P[:N_VEHICLE_STATES, :N_VEHICLE_STATES]

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.P), 0.0))

    def step_nis(self) -> tuple[float, int]:
        """(sum of NIS, sum of degrees of freedom) since the last call; resets both."""
        out = (self.nis_sum, self.nis_dof)
        self.nis_sum, self.nis_dof = 0.0, 0
        return out

    def fuse_compiled(self, *args, **kwargs) -> bool:
        return False  # user code runs in Python

    # ---- the protocol, checked -------------------------------------------------------
    def reset(self, x0, P0) -> None:
        self.step = 0
        self._call("reset", self.impl.reset, np.array(x0, dtype=np.float64),
                   np.array(P0, dtype=np.float64))
        _check_members(self.impl, self.kind)
        self._read("reset", full=True)

    def predict(self, thrust, dt: float) -> None:
        self._call("predict", self.impl.predict, np.array(thrust, dtype=np.float64),
                   float(dt))
        self._read("predict")

    def update(self, sensor: str, z, t: float) -> UpdateResult:
        what = f"update({sensor!r}, t = {t:.3f} s)"
        res = self._call(what, self.impl.update, sensor,
                         np.array(z, dtype=np.float64), float(t))
        if not isinstance(res, UpdateResult):
            raise self._error(what, f"returned {type(res).__name__}, expected an "
                              "UpdateResult(accepted, innovation, S, nis)")
        self._read(what)
        if res.accepted:
            if math.isfinite(res.nis):
                self.nis_sum += float(res.nis)
                self.nis_dof += len(z)
            self.n_updates += 1
        else:
            self.n_gated += 1
        return res

    def probe(self, sensor: str, z, t: float) -> UpdateResult:
        """The innovation statistics of a sample without fusing it (an isolated sensor,
        :mod:`kambara_env.fusion.health`): ``impl.probe(sensor, z, t)`` if the estimator
        has one, else ``update`` on a deep copy of it (sharing the sensor descriptions
        and the vehicle parameters), which is then dropped. Counts nothing."""
        what = f"probe({sensor!r}, t = {t:.3f} s)"
        z = np.array(z, dtype=np.float64)
        own = getattr(self.impl, "probe", None)
        if callable(own):
            res = self._call(what, own, sensor, z, float(t))
        else:
            memo = {id(o): o for o in _flatten(self.shared)}
            twin = copy.deepcopy(self.impl, memo)
            res = self._call(what, twin.update, sensor, z, float(t))
        if not isinstance(res, UpdateResult):
            raise self._error(what, f"returned {type(res).__name__}, expected an "
                              "UpdateResult(accepted, innovation, S, nis)")
        return res

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except EstimatorError:
            raise
        except Exception as exc:
            raise self._error(what, f"raised {type(exc).__name__}: {exc}") from exc

    def _error(self, what: str, problem: str) -> EstimatorError:
        return EstimatorError(f"estimator {self.kind!r}, env step {self.step}, {what}: "
                              f"{problem}")

    def _read(self, what: str, full: bool = False) -> None:
        """Check ``impl.x`` (shape, finite) after every call; with ``full`` (after
        ``reset`` and at the end of every env step) copy and check ``x`` and ``P``
        (shapes, finite, symmetric positive semi-definite) into :attr:`filter`."""
        x = self.impl.x
        if not full:
            if not np.isfinite(np.sum(x)):
                raise self._error(what, "x became non-finite (NaN/inf in state(s) "
                                  f"{np.flatnonzero(~np.isfinite(x)).tolist()})"
                                  + _bad_covariance_note(self.impl.P))
            return
        x = np.array(x, dtype=np.float64)
        P = np.array(self.impl.P, dtype=np.float64)
        n = x.shape[0] if x.ndim == 1 else -1
        if n < N_VEHICLE_STATES or P.shape != (n, n):
            raise self._error(what, f"x has shape {x.shape} and P {P.shape}; expected x "
                              f"(n,) with n >= {N_VEHICLE_STATES} and P (n, n)")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            bad = [i for i in range(n) if not (np.isfinite(x[i]) and np.isfinite(P[i]).all())]
            raise self._error(what, f"x or P became non-finite (NaN/inf in state(s) {bad})")
        problem = covariance_problem(P)
        if problem:
            raise self._error(what, problem)
        self.filter = HostedState(x, P)

    def end_step(self) -> None:
        """The full check of ``x`` and ``P`` once per env step (:func:`fuse_step`)."""
        self._read("end of step", full=True)


def _flatten(objs):
    for o in objs:
        if isinstance(o, list):
            yield o
            yield from o
        else:
            yield o


def _bad_covariance_note(P) -> str:
    """Where ``P`` is non-finite, for an error about ``x`` (P is checked only at the end
    of an env step, so a P that went bad earlier in the step may show up in ``x`` first)."""
    try:
        P = np.asarray(P, dtype=np.float64)
        bad = sorted({int(i) for i in np.argwhere(~np.isfinite(P))[:, 0]})
    except (TypeError, ValueError, IndexError):
        return ""
    if not bad:
        return ""
    return (f"; P is non-finite too, in state(s) {bad} (P is checked only at the end of "
            "each env step, x after every call: this call or an earlier one of the step "
            "set it)")


def covariance_problem(P: np.ndarray) -> str | None:
    """Why ``P`` is not a covariance (asymmetric, or an eigenvalue below rounding), or
    None. Tolerances are relative to the largest entry, so states of any scale pass."""
    scale = max(float(np.max(np.abs(P))), 1e-300)
    asym = float(np.max(np.abs(P - P.T)))
    if asym > 1e-9 * scale:
        return f"P is not symmetric (max |P - P'| = {asym:.3g}, max |P| = {scale:.3g})"
    low = float(np.linalg.eigvalsh(0.5 * (P + P.T))[0])
    if low < -1e-9 * scale:
        return (f"P is not positive semi-definite (smallest eigenvalue {low:.3g}, "
                f"max |P| = {scale:.3g})")
    return None


def fuse_step(est, step: int, t: float, dt: float, thrust, n: int, sensor_idx, times,
              values, valid, names, dims, held=None, slices=None, health=None) -> None:
    """One control step [t, t + dt) of protocol calls on ``est`` (the env's Python path
    for every estimator): ``predict(thrust, 0)``, then every valid sample of rows
    ``[:n]`` fused at its own time (``names``/``dims``: each sensor's name and
    dimension), then a predict to ``t + dt``. ``held`` (optional) receives each valid
    sample at ``slices[sensor]`` (the ``sensors`` observation). ``health`` (optional, a
    :class:`~kambara_env.fusion.health.HealthMonitor`): a sensor it isolates is only
    tested (``est.probe``: the NIS at the current estimate, nothing fused), and the
    monitor takes every sample's NIS at the end of the step."""
    if isinstance(est, HostedEstimator):
        est.step = step
    resets = est.n_resets
    iso = None if health is None else health.isolated
    if health is not None:
        snis, scode = health.scratch(n)
    t_filter = t
    est.predict(thrust, 0.0)
    for r in range(n):
        if not valid[r]:
            continue
        tr = float(times[r])
        if tr > t_filter + 1e-12:
            est.predict(thrust, tr - t_filter)
            t_filter = tr
        i = int(sensor_idx[r])
        z = values[r, :dims[i]]
        if iso is not None and iso[i]:
            res = est.probe(names[i], z, tr)
            scode[r], snis[r] = S_REJECTED, res.nis
        else:
            res = est.update(names[i], z, tr)
            if health is not None:
                scode[r], snis[r] = S_FUSED if res.accepted else S_REJECTED, res.nis
        if held is not None:
            held[slices[i]] = z
    est.predict(thrust, t + dt - t_filter)
    if isinstance(est, HostedEstimator):
        est.end_step()
    if health is not None:
        health.step(n, sensor_idx, values, snis, scode, est.n_resets - resets,
                    est.filter.P)
