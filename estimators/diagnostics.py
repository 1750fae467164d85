"""Filter consistency diagnostics: NEES, NIS, chi-square bounds and gating.

For a consistent filter (Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, sec. 5.4):

* NEES ``e' P^-1 e`` with ``e = x_true - x`` is chi-square with ``n`` dof;
* NIS ``y' S^-1 y`` is chi-square with ``l`` dof (and white in time);
* the mean of ``N`` independent such values, times ``N``, is chi-square with
  ``N * dof`` dof, which gives the two-sided acceptance interval of
  :func:`chi2_bounds`.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ._common import gate_threshold

__all__ = ["nees", "nis", "chi2_bounds", "gate_threshold", "in_bounds"]


def _quadratic_form(e, C, name):
    e = np.asarray(e, dtype=float).reshape(-1)
    C = np.asarray(C, dtype=float)
    if C.shape != (e.shape[0], e.shape[0]):
        raise ValueError(f"{name} has shape {C.shape}, expected ({e.shape[0]}, {e.shape[0]})")
    try:
        L = np.linalg.cholesky(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} is not positive definite") from None
    w = np.linalg.solve(L, e)
    return float(w @ w)


def nees(x_true, x, P) -> float:
    """Normalised estimation error squared ``(x_true - x)' P^-1 (x_true - x)``."""
    x_true = np.asarray(x_true, dtype=float).reshape(-1)
    x = np.asarray(x, dtype=float).reshape(-1)
    if x_true.shape != x.shape:
        raise ValueError(f"x_true has shape {x_true.shape} but x has shape {x.shape}")
    return _quadratic_form(x_true - x, P, "P")


def nis(y, S) -> float:
    """Normalised innovation squared ``y' S^-1 y``."""
    return _quadratic_form(y, S, "S")


def chi2_bounds(dof: int, n_samples: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided interval for the mean of ``n_samples`` independent chi2(``dof``) values.

    ``N * mean ~ chi2(N * dof)``, so the bounds are
    ``chi2.ppf([(1 - c)/2, (1 + c)/2], N dof) / N``.

    Parameters
    ----------
    dof : int
        Degrees of freedom of one value (``n`` for NEES, ``l`` for NIS).
    n_samples : int
        Number of values averaged (Monte Carlo runs, or time steps for the NIS,
        which is white).
    confidence : float
        Probability mass inside the interval.
    """
    if dof < 1 or n_samples < 1:
        raise ValueError(f"dof and n_samples must be >= 1, got {dof}, {n_samples}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    k = dof * n_samples
    lo, hi = stats.chi2.ppf([(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0], k)
    return float(lo) / n_samples, float(hi) / n_samples


def in_bounds(values, dof: int, confidence: float = 0.95) -> bool:
    """True when the mean of ``values`` lies inside :func:`chi2_bounds`."""
    values = np.asarray(values, dtype=float).reshape(-1)
    lo, hi = chi2_bounds(dof, values.size, confidence)
    return bool(lo <= values.mean() <= hi)
