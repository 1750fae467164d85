"""Unscented Kalman filter with scaled (van der Merwe) sigma points.

Sigma points and weights (Julier 2002, "The scaled unscented transformation";
van der Merwe, PhD thesis 2004, sec. 3.2), ``lambda = alpha^2 (n + kappa) - n``,
``L L' = (n + lambda) P`` (Cholesky)::

    X_0 = x,   X_i = x + L[:, i],   X_{n+i} = x - L[:, i],   i = 1..n
    Wm_0 = lambda / (n + lambda)
    Wc_0 = Wm_0 + 1 - alpha^2 + beta
    Wm_i = Wc_i = 1 / (2 (n + lambda))

Predict: ``Y_i = f(X_i, u)``, ``x = mean_x(Y, Wm)``,
``P = sum_i Wc_i r(Y_i, x) r(Y_i, x)' + Q`` with ``r = residual_x``.

Update (sigma points redrawn from the predicted ``x, P``): ``Z_i = h(X_i, u)``,
``zhat = mean_z(Z, Wm)``, ``S = sum Wc_i dz_i dz_i' + R``,
``Pxz = sum Wc_i dx_i dz_i'``, ``K = Pxz S^-1``, ``y = residual_z(z, zhat)``,
``x <- x + K y``, ``P <- P - K S K'``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._common import CovarianceNotPositiveDefinite, FilterBookkeeping
from ._validation import as_covariance, as_vector
from .quantised import apply_quantum

__all__ = ["UnscentedKalmanFilter", "merwe_weights", "circular_mean"]


def merwe_weights(n: int, alpha: float, beta: float, kappa: float):
    """Return ``(Wm, Wc, lam)`` of the scaled unscented transform (see module docstring)."""
    lam = alpha * alpha * (n + kappa) - n
    if n + lam <= 0:
        raise ValueError(f"n + lambda = {n + lam:.3g} must be positive (alpha={alpha}, "
                         f"kappa={kappa}, n={n})")
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = Wm[0] + 1.0 - alpha * alpha + beta
    return Wm, Wc, lam


def circular_mean(indices: Sequence[int]):
    """Build a weighted mean ``mean(points, W)`` treating entries ``indices`` as angles.

    Linear entries: ``sum_i W_i p_i``. Angular entries (radians):
    ``atan2(sum_i W_i sin p_i, sum_i W_i cos p_i)``, so that the mean of 359 deg
    and 1 deg is 0 deg and not 180 deg. Use as ``mean_x``/``mean_z`` of
    :class:`UnscentedKalmanFilter`.
    """
    return _CircularMean(indices)


class _CircularMean:
    """Picklable weighted mean with angular entries (see circular_mean)."""

    def __init__(self, indices: Sequence[int]):
        self.angle_indices = np.asarray(list(indices), dtype=np.intp)

    def __call__(self, points, W):
        points = np.asarray(points, dtype=float)
        m = W @ points
        a = points[:, self.angle_indices]
        m[self.angle_indices] = np.arctan2(W @ np.sin(a), W @ np.cos(a))
        return m


def _sub(a, b):
    return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


def _wmean(points, W):
    return W @ points


class UnscentedKalmanFilter(FilterBookkeeping):
    """Unscented Kalman filter for discrete nonlinear models.

    Parameters
    ----------
    f, h : callable
        ``f(x, u) -> x_next``, ``h(x, u) -> z`` (``u`` is None when not given).
    Q, R : array_like
        Process and default measurement noise covariances.
    x0, P0 : array_like
        Initial estimate and covariance.
    alpha, beta, kappa : float
        Sigma point spread, prior knowledge (2 is optimal for Gaussians) and
        secondary scaling.
    residual_x, residual_z : callable, optional
        ``r(a, b) -> a - b`` on states / measurements (stacks of shape ``(k, dim)``
        minus a vector must work); see :func:`~estimators.wrap_angles`.
    mean_x, mean_z : callable, optional
        ``mean(points (k, dim), W (k,)) -> (dim,)``; see :func:`circular_mean`.
    gate_probability, P0_reset, on_divergence
        As for :class:`~estimators.KalmanFilter`. With ``on_divergence="raise"`` a
        covariance that cannot be Cholesky-factorised raises
        :class:`~estimators.CovarianceNotPositiveDefinite` naming the step and the
        smallest eigenvalue; with ``"reset"`` (default) that message is recorded as
        the reason of the reset.
    """

    def __init__(
        self,
        f,
        h,
        Q,
        R,
        x0,
        P0,
        alpha: float = 1e-3,
        beta: float = 2.0,
        kappa: float = 0.0,
        residual_x=None,
        residual_z=None,
        mean_x=None,
        mean_z=None,
        *,
        gate_probability: float | None = None,
        P0_reset=None,
        on_divergence: str = "reset",
    ):
        n = self._init_model(f, h, Q, R, x0, P0)
        self.Wm, self.Wc, self.lam = merwe_weights(n, alpha, beta, kappa)
        self.residual_x = residual_x or _sub
        self.residual_z = residual_z or _sub
        self.mean_x = mean_x or _wmean
        self.mean_z = mean_z or _wmean
        l = self.R.shape[0]
        self.y, self.S, self.K = np.zeros(l), np.zeros((l, l)), np.zeros((n, l))
        self._init_bookkeeping(P0_reset, gate_probability, on_divergence, n)

    def sigma_points(self, x=None, P=None, step: str = "sigma points") -> np.ndarray:
        """Return the ``(2n+1, n)`` sigma points of ``N(x, P)`` (default the current ones).

        Raises
        ------
        CovarianceNotPositiveDefinite
            If ``(n + lambda) P`` has no Cholesky factor.
        """
        x = self.x if x is None else x
        P = self.P if P is None else P
        try:
            if not np.all(np.isfinite(P)):
                raise np.linalg.LinAlgError
            L = np.linalg.cholesky((self.n + self.lam) * P)
        except np.linalg.LinAlgError:
            raise CovarianceNotPositiveDefinite(type(self).__name__, step, "P", P) from None
        return np.vstack([x, x + L.T, x - L.T])

    def _sigmas_or_reset(self, step):
        try:
            return self.sigma_points(step=step)
        except CovarianceNotPositiveDefinite as e:
            if self.on_divergence == "raise":
                raise
            self._diverged(step, str(e))
            return self.sigma_points(step=step)

    def predict(self, u=None) -> None:
        """Unscented time update through ``f`` (see module docstring)."""
        if u is not None:
            u = np.asarray(u, dtype=float)
            if not np.all(np.isfinite(u)):
                as_vector("u", u)
        self._remember_good()
        X = self._sigmas_or_reset("predict")
        Y = np.array([np.asarray(self.f(s, u), dtype=float).reshape(-1) for s in X])
        if Y.shape != X.shape:
            raise ValueError(f"f(x, u) returned shape {Y.shape[1:]}, expected ({self.n},)")
        xm = np.asarray(self.mean_x(Y, self.Wm), dtype=float)
        dY = self.residual_x(Y, xm)
        P = (dY.T * self.Wc) @ dY + self.Q
        self._commit("predict", xm, 0.5 * (P + P.T))

    def update(self, z, u=None, h=None, R=None, residual_z=None, mean_z=None,
               quantum=None) -> bool:
        """Unscented measurement update; ``h``/``R``/``residual_z``/``mean_z`` per call;
        ``quantum`` = (delta, noise_var) reads the channels with ``delta > 0`` with the
        interval model (:mod:`estimators.quantised`, as :meth:`KalmanFilter.update`).

        Returns True when incorporated, False when gated or reset.
        """
        h_ = self.h if h is None else h
        rz = self.residual_z if residual_z is None else residual_z
        mz = self.mean_z if mean_z is None else mean_z
        self._remember_good()
        X = self._sigmas_or_reset("update")
        Z = np.array([np.asarray(h_(s, u), dtype=float).reshape(-1) for s in X])
        l = Z.shape[1]
        z = as_vector("z", z, l, "the length of h(x, u)")
        R_ = self.R if R is None else as_covariance("R", R, l, "the length of h(x, u)")
        if R_.shape[0] != l:
            raise ValueError(f"R has shape {R_.shape} but h(x, u) has length {l}; pass R")
        zm = np.asarray(mz(Z, self.Wm), dtype=float)
        dZ = rz(Z, zm)
        dX = self.residual_x(X, self.x)
        S = (dZ.T * self.Wc) @ dZ + R_
        S = 0.5 * (S + S.T)
        Pxz = (dX.T * self.Wc) @ dZ
        y = np.asarray(rz(z, zm), dtype=float).reshape(-1)
        y, S, _, corr = apply_quantum(quantum, y, S, R_, l)
        self.y, self.S = y, S
        self.n_steps += 1
        K = self._gain_or_gate(S, y, Pxz, l, corr)
        if K is None:
            return False
        P = self.P - K @ S @ K.T
        return self._commit("update", self.x + K @ y, 0.5 * (P + P.T), check_psd=False)
