"""Exceptions, divergence bookkeeping and gating shared by all filters."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import stats

__all__ = [
    "FilterDivergedError",
    "CovarianceNotPositiveDefinite",
    "NoSteadyStateError",
    "ResetEvent",
    "gate_threshold",
    "FilterBookkeeping",
]


class FilterDivergedError(ValueError):
    """The filter state or covariance became unusable (``on_divergence='raise'``)."""


class CovarianceNotPositiveDefinite(FilterDivergedError):
    """A covariance that must be positive definite is not.

    Attributes
    ----------
    filter : str
        Class name of the filter.
    step : str
        Filter step that found it (``"predict"``, ``"update"``, ``"sigma points"``).
    min_eigenvalue : float
        Smallest eigenvalue of the offending (symmetrised) matrix.
    """

    def __init__(self, filter_name: str, step: str, matrix_name: str, M: np.ndarray):
        M = np.asarray(M, dtype=float)
        if np.all(np.isfinite(M)):
            min_eig = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0])
        else:
            min_eig = float("nan")
        self.filter = filter_name
        self.step = step
        self.min_eigenvalue = min_eig
        super().__init__(
            f"{filter_name}.{step}: covariance {matrix_name} is not positive definite "
            f"(smallest eigenvalue {min_eig:.6g}, shape {M.shape})"
        )


class NoSteadyStateError(ValueError):
    """The discrete algebraic Riccati equation has no finite stabilising solution.

    Attributes
    ----------
    undetectable : list of str
        Names of the states that span the undetectable modes.
    eigenvalues : list of complex
        The undetectable eigenvalues of ``F`` (on or outside the unit circle).
    """

    def __init__(self, message: str, undetectable=(), eigenvalues=()):
        super().__init__(message)
        self.undetectable = list(undetectable)
        self.eigenvalues = list(eigenvalues)


@dataclass(frozen=True)
class ResetEvent:
    """One divergence recovery: when, where and why the filter was re-initialised."""

    count: int
    """Number of updates made (including gated ones) before the event."""
    step: str
    """``"predict"`` or ``"update"``."""
    reason: str
    """Human readable cause, e.g. ``"covariance is not finite"``."""


@lru_cache(maxsize=256)
def gate_threshold(dof: int, probability: float) -> float:
    """Chi-square gate: the ``probability`` quantile of chi2 with ``dof`` degrees of freedom.

    An innovation with ``NIS = y' S^-1 y`` above this value is rejected: under
    the filter's own model this happens with probability ``1 - probability``.
    """
    if not 0.0 < probability < 1.0:
        raise ValueError(f"gate_probability must be in (0, 1), got {probability}")
    return float(stats.chi2.ppf(probability, int(dof)))


def _is_psd(P: np.ndarray) -> bool:
    """Cholesky of P plus a jitter of 1e-9 of its largest diagonal succeeds."""
    d = max(float(np.max(np.abs(np.diag(P)))), 1e-300)
    try:
        np.linalg.cholesky(P + 1e-9 * d * np.eye(P.shape[0]))
    except np.linalg.LinAlgError:
        return False
    return True


class FilterBookkeeping:
    """Gating, divergence counting and resets common to the filters.

    Subclasses set ``self.x``, ``self.P`` and call :meth:`_init_bookkeeping`.
    """

    x: np.ndarray
    P: np.ndarray

    def _init_model(self, f, h, Q, R, x0, P0) -> int:
        """Validate and store the user model of the nonlinear filters; returns n."""
        from ._validation import as_covariance, as_vector

        self.x = as_vector("x0", x0).copy()
        n = self.n = self.x.shape[0]
        self.P = as_covariance("P0", P0, n, "the length of x0").copy()
        self.Q = as_covariance("Q", Q, n, "the length of x0")
        self.R = as_covariance("R", R)
        self.f, self.h = f, h
        return n

    def _init_bookkeeping(self, P0_reset, gate_probability, on_divergence, n):
        from ._validation import as_covariance

        if on_divergence not in ("reset", "raise"):
            raise ValueError(f"on_divergence must be 'reset' or 'raise', got {on_divergence!r}")
        self.on_divergence = on_divergence
        if P0_reset is None:
            self.P0_reset = self.P.copy()
        else:
            self.P0_reset = as_covariance("P0_reset", P0_reset, n, "n, the length of x0")
        if gate_probability is not None:
            gate_threshold(1, gate_probability)  # validates the probability
        self.gate_probability = gate_probability
        self.n_gated = 0
        self.n_resets = 0
        self.n_steps = 0
        self.resets: list[ResetEvent] = []
        self.nis = float("nan")
        self._x_good = self.x.copy()
        self._x_initial = self.x.copy()

    @property
    def last_reset(self) -> ResetEvent | None:
        """The most recent :class:`ResetEvent`, or ``None``."""
        return self.resets[-1] if self.resets else None

    def _gate(self, dof: int) -> float:
        if self.gate_probability is None:
            return np.inf
        return gate_threshold(dof, self.gate_probability)

    def _remember_good(self) -> None:
        np.copyto(self._x_good, self.x)

    def _commit(self, step, xn, P, check_psd: bool = True) -> bool:
        """Store ``xn``/``P`` if healthy (True), otherwise handle the divergence (False).

        ``check_psd=False`` skips the Cholesky test (the UKF factorises P for its next
        sigma points anyway and reports a failure there)."""
        if not np.all(np.isfinite(xn)):
            self._diverged(step, "state estimate is not finite")
            return False
        if not np.all(np.isfinite(P)):
            self._diverged(step, "covariance is not finite")
            return False
        if check_psd and not _is_psd(P):
            self._diverged(step, "covariance is not positive semi-definite", P)
            return False
        np.copyto(self.x, xn)
        np.copyto(self.P, P)
        return True

    def _gain_or_gate(self, S: np.ndarray, y: np.ndarray, cross: np.ndarray, l: int,
                      nis_offset: float = 0.0):
        """Kalman gain ``K = cross S^-1`` (``cross`` = P H' or the UKF's Pxz), or None when
        the update must not be applied: S not positive definite (handled as a divergence)
        or NIS (``y' S^-1 y + nis_offset``) above the gate (counted in ``n_gated``). Sets
        ``nis`` and ``K``."""
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            self._diverged("update", "innovation covariance S is not positive definite", S, "S")
            return None
        w = np.linalg.solve(L, y)
        self.nis = float(w @ w) + nis_offset
        if self.nis > self._gate(l):
            self.n_gated += 1
            return None
        self.K = np.linalg.solve(L.T, np.linalg.solve(L, cross.T)).T
        return self.K

    def _diverged(self, step: str, reason: str, not_pd_matrix=None, matrix_name="P") -> None:
        """Handle a divergence: raise, or reset around the last good estimate."""
        name = type(self).__name__
        if self.on_divergence == "raise":
            if not_pd_matrix is not None:
                raise CovarianceNotPositiveDefinite(name, step, matrix_name, not_pd_matrix)
            raise FilterDivergedError(f"{name}.{step}: {reason}")
        # the estimate before the failing step; entries that were already
        # non-finite (state poisoned from outside) fall back to x0
        from .kernels import kf_reset

        kf_reset(self.x, self.P, self._x_good, self._x_initial, self.P0_reset)
        self.n_resets += 1
        self.resets.append(ResetEvent(self.n_steps, step, reason))
