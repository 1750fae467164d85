"""Extended Kalman filter, finite-difference Jacobians and angle residuals.

Model (discrete, user functions)::

    x[k+1] = f(x[k], u[k]) + w[k],   w ~ N(0, Q)
    z[k]   = h(x[k], u[k]) + v[k],   v ~ N(0, R)

EKF (Simon 2006, sec. 13.2), with ``F = df/dx`` and ``H = dh/dx`` evaluated at
the current estimate::

    predict:  F = df/dx(x, u);  x <- f(x, u);  P <- F P F' + Q
    update:   y = residual(z, h(x, u));  S = H P H' + R;  K = P H' S^-1
              x <- x + K y;  P <- (I-KH) P (I-KH)' + K R K'
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ._common import FilterBookkeeping
from ._validation import as_covariance, as_matrix, as_vector
from .angles import wrap_to_pi
from .quantised import apply_quantum

__all__ = ["ExtendedKalmanFilter", "numerical_jacobian", "wrap_angles", "wrap_to_pi"]


def wrap_angles(indices: Sequence[int]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Build a residual ``r(a, b) = a - b`` whose entries ``indices`` are angles.

    The angular entries of the difference are wrapped to ``[-pi, pi)`` so that a
    heading measurement of 1 deg against a prediction of 359 deg gives an
    innovation of +2 deg rather than -358 deg.

    Parameters
    ----------
    indices : sequence of int
        Positions (in the measurement or state vector) that hold angles in radians.

    Returns
    -------
    callable
        ``residual(a, b) -> ndarray``, usable as the ``residual`` of
        :class:`ExtendedKalmanFilter` or ``residual_x``/``residual_z`` of
        :class:`~estimators.UnscentedKalmanFilter` (it also accepts a stack of
        vectors ``a`` of shape ``(k, dim)``).
    """
    return _AngleResidual(indices)


class _AngleResidual:
    """Picklable ``a - b`` with the entries ``angle_indices`` wrapped (see wrap_angles)."""

    def __init__(self, indices: Sequence[int]):
        self.angle_indices = np.asarray(list(indices), dtype=np.intp)

    def __call__(self, a, b):
        d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
        d[..., self.angle_indices] = wrap_to_pi(d[..., self.angle_indices])
        return d


def numerical_jacobian(func, x, *args, step=None) -> np.ndarray:
    """Central-difference Jacobian ``J[i, j] = d func_i / d x_j``.

    ``J[:, j] = (func(x + h_j e_j) - func(x - h_j e_j)) / (2 h_j)`` with
    ``h_j = eps^(1/3) max(1, |x_j|)``, which balances the O(h^2) truncation
    error against the O(eps/h) rounding error (Nocedal & Wright, *Numerical
    Optimization*, 2nd ed., sec. 8.1).

    Parameters
    ----------
    func : callable
        ``func(x, *args) -> (k,) array``.
    x : (n,) array_like
        Point of linearisation.
    *args
        Extra arguments passed to ``func`` (e.g. the input ``u``).
    step : float or (n,) array_like, optional
        Override the step sizes ``h``.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if step is None:
        h = np.cbrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(x))
    else:
        h = np.broadcast_to(np.asarray(step, dtype=float), (n,))
    cols = []
    for j in range(n):
        xp = x.copy()
        xm = x.copy()
        xp[j] += h[j]
        xm[j] -= h[j]
        cols.append((np.asarray(func(xp, *args), float) - np.asarray(func(xm, *args), float))
                    / (2.0 * h[j]))
    return np.stack(cols, axis=-1).reshape(-1, n)


def _subtract(a, b):
    return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


class ExtendedKalmanFilter(FilterBookkeeping):
    """Extended Kalman filter for discrete nonlinear models.

    Parameters
    ----------
    f : callable
        ``f(x, u) -> x_next`` (discrete transition; ``u`` is None when no input is given).
    h : callable
        ``h(x, u) -> z`` (default measurement function).
    Q : (n, n) array_like
        Process noise covariance.
    R : (l, l) array_like
        Default measurement noise covariance.
    x0, P0 : array_like
        Initial estimate and covariance; ``x0`` fixes ``n``.
    F_jac : callable, optional
        ``F_jac(x, u) -> (n, n)``; central differences of ``f`` when omitted.
    H_jac : callable, optional
        ``H_jac(x, u) -> (l, n)``; central differences of ``h`` when omitted.
    residual : callable, optional
        ``residual(z, z_pred) -> y``; e.g. :func:`wrap_angles` for heading sensors.
    joseph, gate_probability, P0_reset, on_divergence
        As for :class:`~estimators.KalmanFilter`.

    Attributes
    ----------
    x, P, y, S, K, nis, n_gated, n_resets, resets
        As for :class:`~estimators.KalmanFilter`.
    """

    def __init__(
        self,
        f,
        h,
        Q,
        R,
        x0,
        P0,
        F_jac=None,
        H_jac=None,
        residual=None,
        *,
        joseph: bool = True,
        gate_probability: float | None = None,
        P0_reset=None,
        on_divergence: str = "reset",
    ):
        n = self._init_model(f, h, Q, R, x0, P0)
        self.F_jac, self.H_jac = F_jac, H_jac
        self.residual = residual if residual is not None else _subtract
        self.joseph = bool(joseph)
        l = self.R.shape[0]
        self.y, self.S, self.K = np.zeros(l), np.zeros((l, l)), np.zeros((n, l))
        self._init_bookkeeping(P0_reset, gate_probability, on_divergence, n)

    def _u(self, u):
        if u is None:
            return None
        u = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(u)):
            as_vector("u", u)
        return u

    def predict(self, u=None) -> None:
        """Time update ``x <- f(x, u)``, ``P <- F P F' + Q`` with ``F = df/dx(x, u)``."""
        u = self._u(u)
        self._remember_good()
        F = self.F_jac(self.x, u) if self.F_jac is not None else numerical_jacobian(
            self.f, self.x, u)
        F = as_matrix("F_jac(x, u)", F, self.n, self.n, "n", "the length of x0")
        xn = np.asarray(self.f(self.x, u), dtype=float).reshape(-1)
        if xn.shape != (self.n,):
            raise ValueError(f"f(x, u) returned shape {xn.shape}, expected ({self.n},)")
        P = F @ self.P @ F.T + self.Q
        self._commit("predict", xn, 0.5 * (P + P.T))

    def update(self, z, u=None, h=None, H_jac=None, R=None, residual=None,
               quantum=None) -> bool:
        """Measurement update; ``h``/``H_jac``/``R``/``residual`` override the defaults;
        ``quantum`` = (delta, noise_var) reads the channels with ``delta > 0`` with the
        interval model (:mod:`estimators.quantised`, as :meth:`KalmanFilter.update`).

        Returns True when the measurement was incorporated, False when it was gated
        (``x``/``P`` unchanged, ``n_gated`` incremented) or the filter was reset.
        """
        h_ = self.h if h is None else h
        if h is not None and H_jac is None:
            Hj = None
        else:
            Hj = self.H_jac if H_jac is None else H_jac
        res = self.residual if residual is None else residual
        u = self._u(u)
        self._remember_good()
        zp = np.asarray(h_(self.x, u), dtype=float).reshape(-1)
        l = zp.shape[0]
        z = as_vector("z", z, l, "the length of h(x, u)")
        R_ = self.R if R is None else as_covariance("R", R, l, "the length of h(x, u)")
        if R_.shape[0] != l:
            raise ValueError(f"R has shape {R_.shape} but h(x, u) has length {l}; pass R")
        H = Hj(self.x, u) if Hj is not None else numerical_jacobian(h_, self.x, u)
        H = as_matrix("H_jac(x, u)", H, l, self.n, "the length of h(x, u)", "the length of x0")
        y = np.asarray(res(z, zp), dtype=float).reshape(-1)
        PHt = self.P @ H.T
        S = H @ PHt + R_
        S = 0.5 * (S + S.T)
        y, S, R_, corr = apply_quantum(quantum, y, S, R_, l)
        self.y, self.S = y, S
        self.n_steps += 1
        K = self._gain_or_gate(S, y, PHt, l, corr)
        if K is None:
            return False
        xn = self.x + K @ y
        IKH = np.eye(self.n) - K @ H
        if self.joseph:
            P = IKH @ self.P @ IKH.T + K @ R_ @ K.T
        else:
            P = IKH @ self.P
        return self._commit("update", xn, 0.5 * (P + P.T))
