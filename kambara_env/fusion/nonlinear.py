"""The compiled control step of the ``ekf`` and ``ukf`` estimators: their records.

:meth:`StateEstimator.fuse_compiled <kambara_env.fusion.estimation.StateEstimator.fuse_compiled>`
runs a whole control step of predicts and updates in one call of the ``kf``'s
:func:`~kambara_env.fusion.kernels.fuse_kernel` on the records built here: every valid
sample at its own time (predict to it, update), then a predict to the end of the step;
the kernel picks, from the record type, the predict and update of
:mod:`kambara_env.fusion.nonlinear_kernels` (EKF) and
:mod:`kambara_env.fusion.unscented_kernels` (UKF). The result equals the Python reference
(:class:`estimators.ExtendedKalmanFilter` / :class:`estimators.UnscentedKalmanFilter` on
the estimator's callables) to rounding, with the same gating, NIS sums and resets.

The records are the ``kf``'s (:mod:`kambara_env.fusion.records`) with the nonlinear
model's fields appended: in the tables the believed vehicle constants, each sensor's
type parameters and angle outputs, and the UKF weights; in the state the scratch of
the Jacobians, RK4 and the sigma points. The tabulated F of the ``kf`` tables gives the
bias states' decay, its Q the process noise of each grid interval (the estimator's own
``_augmented_interval``); RK4 and the EKF's Jacobian use the exact interval. The
envs run it inside their one compiled step (:mod:`kambara_env.envs.step_kernel`, the
single env and every vehicle of the vector env), like the ``kf``; the Python step path
(``_compiled_why`` set) calls it through :meth:`fuse_compiled`.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np

from kambara_env.fusion.compiled import CompiledFusion, build_tables
from kambara_env.fusion.records import MAX_DIM, state_dtype
from kambara_env.sensors import _kernels as SK
from kambara_env.sensors import model_kernels as MK
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST

KINDS = {"ekf": 0, "ukf": 1}


# The records here extend the kf's with fields after all of the kf's, at the same offsets
# (_extended), so numba may run a kernel compiled for the kf record on them; it says so
# with this warning, which is expected and only about these records.
warnings.filterwarnings("ignore", message=r"Record\(.*has been considered a subtype of Record",
                        category=numba.NumbaExperimentalFeatureWarning)


def _extended(base: np.dtype, extra: list) -> np.dtype:
    """``base``'s named fields followed by ``extra`` (aligned)."""
    fields = [(name, base.fields[name][0]) for name in base.names]
    return np.dtype(fields + extra, align=True)


def nonlinear_tables_dtype(base: np.dtype, n: int, n_sensors: int) -> np.dtype:
    """The ``kf`` tables record plus the nonlinear model's constants."""
    f8, i8 = np.float64, np.int64
    return _extended(base, [
        ("sp", f8, (n_sensors, SK.N_SP)),  # the sensors' constants
        ("angle", i8, (n_sensors, MAX_DIM)),  # 1: an angle output (residuals wrapped)
        ("kind", i8), ("ukf", f8, (1,)),  # KINDS; UKF n + lambda
        ("wm", f8, (2 * n + 1,)), ("wc", f8, (2 * n + 1,)),  # UKF weights
        # a sensor delivered L s late reads h(e^{-A L} x) (StateEstimator._measured_state)
        ("delayed", i8, (n_sensors,)), ("delay", f8, (n_sensors, N_STATE, N_STATE)),
    ])


def nonlinear_state_dtype(n: int, cap: int, n_sensors: int) -> np.dtype:
    """The ``kf`` state record plus the nonlinear filters' scratch."""
    f8, i8 = np.float64, np.int64
    return _extended(state_dtype(n, cap, n_sensors), [
        ("A", f8, (N_STATE, N_STATE)), ("Bj", f8, (N_STATE, N_THRUST)),  # df/ds, df/du
        ("jrot", f8, (4, 3, 3)), ("rk", f8, (5, N_STATE)),  # R and partials; RK4 stages
        ("F", f8, (n, n)), ("fnz", i8, (n, n + 1)),  # EKF transition Jacobian, nonzeros
        ("sig", f8, (2 * n + 1, n)), ("sigz", f8, (2 * n + 1, MAX_DIM)),  # sigma points
        ("zp", f8, (MAX_DIM,)), ("mw", f8, (MK.N_JWORK,)),  # predicted z; h's scratch
        ("sd", f8, (N_STATE,)), ("hrow", f8, (N_STATE,)),  # delayed state; a row of H
    ])


def build_nonlinear_tables(est, delta: float, k: int) -> np.ndarray:
    """The ``kf`` tables of ``est`` on the grid (:func:`build_tables`) plus its kind, the
    believed vehicle constants, the sensors' constants and the UKF weights."""
    base = build_tables(est, delta, k)
    sensors = est.suite.sensors
    tab = np.zeros(1, nonlinear_tables_dtype(base.dtype, est.n, len(sensors)))
    for name in base.dtype.names:
        tab[name] = base[name]
    tab["kind"][0] = KINDS[est.kind]
    for i, sensor in enumerate(sensors):
        tab["sp"][0, i] = sensor.sp
        tab["angle"][0, i, list(sensor.angle_components)] = 1
        delay = est._delay[i]
        if delay is not None:
            tab["delayed"][0, i], tab["delay"][0, i] = 1, delay
    if est.kind == "ukf":
        f = est.filter
        tab["ukf"][0, 0] = f.n + f.lam
        tab["wm"][0], tab["wc"][0] = f.Wm, f.Wc
    return tab


class NonlinearFusion(CompiledFusion):
    """:class:`~kambara_env.fusion.compiled.CompiledFusion` for an ``ekf``/``ukf``
    estimator: its tables and state records (the kernel is the ``kf``'s
    :func:`~kambara_env.fusion.kernels.fuse_kernel`, which dispatches on them)."""

    _build_tables = staticmethod(build_nonlinear_tables)

    @staticmethod
    def _new_state(N: int, n: int, cap: int, n_sensors: int) -> np.ndarray:
        st = np.zeros(N, nonlinear_state_dtype(n, cap, n_sensors))
        st["n"] = n
        st["rot_at"] = np.nan
        return st

    @classmethod
    def build(cls, est, dt: float) -> NonlinearFusion | None:
        """The tables for ``est`` at control period ``dt``, or None (no grid, not
        ekf/ukf)."""
        if est.kind not in KINDS:
            return None
        return cls._on_time_grid(est, dt)
