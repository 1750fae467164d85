"""Input checks shared by the filters.

Every check raises :class:`ValueError` naming the offending argument and the
shapes or values involved, so that a mistake such as passing a 7x11 ``H`` to a
12-state filter reads ``"H has 11 columns, expected n=12 (the length of x0)"``
instead of surfacing as a broadcasting error deep inside a matrix product.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_vector",
    "as_matrix",
    "as_square",
    "as_covariance",
    "check_finite",
]


def check_finite(name: str, a: np.ndarray) -> None:
    """Raise ``ValueError`` if ``a`` contains NaN or infinity."""
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(np.ravel(a)))
        raise ValueError(
            f"{name} contains non-finite values at flat indices {bad.tolist()}: "
            f"{np.ravel(a)[bad].tolist()}"
        )


def as_vector(name: str, v, length: int | None = None, what: str = "") -> np.ndarray:
    """Return ``v`` as a contiguous float64 1-D array, checking its length.

    Column vectors of shape ``(k, 1)`` and row vectors ``(1, k)`` are accepted
    and flattened, as are scalars when ``length`` is 1.
    """
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        a = a.reshape(1)
    elif a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    elif a.ndim != 1:
        raise ValueError(f"{name} must be a vector, got an array of shape {a.shape}")
    if length is not None and a.shape[0] != length:
        extra = f" ({what})" if what else ""
        raise ValueError(f"{name} has length {a.shape[0]}, expected {length}{extra}")
    check_finite(name, a)
    return np.ascontiguousarray(a)


def as_matrix(
    name: str,
    M,
    rows: int | None = None,
    cols: int | None = None,
    rows_what: str = "",
    cols_what: str = "",
) -> np.ndarray:
    """Return ``M`` as a contiguous float64 2-D array with the expected shape.

    ``rows``/``cols`` of ``None`` are not checked. ``rows_what``/``cols_what``
    explain where the expected size comes from and are quoted in the error.
    """
    a = np.asarray(M, dtype=np.float64)
    if a.ndim == 1 and rows == 1:
        a = a.reshape(1, -1)
    elif a.ndim == 1 and cols == 1:
        a = a.reshape(-1, 1)
    elif a.ndim == 0 and rows == 1 and cols == 1:
        a = a.reshape(1, 1)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got an array of shape {a.shape}")
    if rows is not None and a.shape[0] != rows:
        extra = f" ({rows_what})" if rows_what else ""
        raise ValueError(
            f"{name} has {a.shape[0]} rows, expected {rows}{extra}; {name}.shape={a.shape}"
        )
    if cols is not None and a.shape[1] != cols:
        extra = f" ({cols_what})" if cols_what else ""
        label = "n=" if cols_what.startswith("the length of x0") else ""
        raise ValueError(
            f"{name} has {a.shape[1]} columns, expected {label}{cols}{extra}; "
            f"{name}.shape={a.shape}"
        )
    check_finite(name, a)
    return np.ascontiguousarray(a)


def as_square(name: str, M, n: int | None = None, what: str = "") -> np.ndarray:
    """Return ``M`` as a square float64 matrix (of size ``n`` when given)."""
    a = as_matrix(name, M)
    if a.shape[0] != a.shape[1]:
        raise ValueError(f"{name} must be square, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        extra = f" ({what})" if what else ""
        raise ValueError(f"{name} has shape {a.shape}, expected ({n}, {n}){extra}")
    return a


def as_covariance(
    name: str, M, n: int | None = None, what: str = "", rtol: float = 1e-9
) -> np.ndarray:
    """Return ``M`` as a symmetric positive semi-definite float64 matrix.

    A scalar or a 1-D array is accepted as a diagonal (``R=0.1`` for one
    sensor, ``R=[1.5, 1.5, 0.1]`` for three). Symmetry is checked to a relative
    tolerance ``rtol`` of the largest entry and the smallest eigenvalue must be
    ``>= -rtol * max|eig|``.
    """
    a = np.asarray(M, dtype=np.float64)
    if a.ndim == 0:
        a = a.reshape(1, 1) if n in (None, 1) else np.eye(n) * float(a)
    elif a.ndim == 1:
        a = np.diag(a)
    a = as_square(name, a, n, what)
    scale = max(float(np.max(np.abs(a))), 1e-300)
    asym = float(np.max(np.abs(a - a.T)))
    if asym > rtol * scale:
        raise ValueError(
            f"{name} must be symmetric; max |{name} - {name}.T| = {asym:.3g} "
            f"(largest entry {scale:.3g})"
        )
    eig = np.linalg.eigvalsh(0.5 * (a + a.T))
    if eig[0] < -rtol * max(float(np.max(np.abs(eig))), 1e-300):
        raise ValueError(
            f"{name} must be positive semi-definite; its smallest eigenvalue is {eig[0]:.6g}"
        )
    return np.ascontiguousarray(0.5 * (a + a.T))
