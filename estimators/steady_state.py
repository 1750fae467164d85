"""Steady-state Kalman gain (DARE) and observability analysis.

The a-priori steady-state covariance ``P`` of the filter for
``x+ = F x + G w``, ``z = H x + v`` (``w ~ N(0, Q)``, ``v ~ N(0, R)``) solves the
discrete algebraic Riccati equation (the dual of the LQR one)::

    P = F P F' - F P H' (H P H' + R)^-1 H P F' + G Q G'

It has a unique stabilising solution iff ``(F, H)`` is detectable and
``(F, G Q^1/2)`` has no uncontrollable mode on the unit circle (Anderson &
Moore, *Optimal Filtering*, 1979, ch. 4). Detectability is checked first with
the Popov-Belevitch-Hautus test: an eigenvalue ``lambda`` of ``F`` with
``|lambda| >= 1`` is undetectable iff ``rank [lambda I - F; H] < n``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg

from ._common import NoSteadyStateError
from ._validation import as_covariance, as_matrix, as_square

__all__ = [
    "steady_state_gain",
    "SteadyState",
    "observability",
    "ObservabilityResult",
    "undetectable_modes",
    "describe_direction",
]


def _names(names, n):
    if names is None:
        return [f"x[{i}]" for i in range(n)]
    names = [str(s) for s in names]
    if len(names) != n:
        raise ValueError(f"names has {len(names)} entries, expected n={n}")
    return names


def describe_direction(v: np.ndarray, names, tol: float = 1e-6) -> str:
    """Readable form of a direction in state space, e.g. ``"0.707*x - 0.707*y"``.

    The vector is normalised to unit length with its first non-negligible entry
    positive; a single non-negligible entry returns just the state name.
    """
    v = np.asarray(v, dtype=float)
    v = v / np.linalg.norm(v)
    k = int(np.flatnonzero(np.abs(v) > tol)[0])
    v = v * np.sign(v[k])
    terms = [(i, c) for i, c in enumerate(v) if abs(c) > tol]
    if len(terms) == 1:
        return names[terms[0][0]]
    out = ""
    for i, c in terms:
        if not out:
            out = f"{'-' if c < 0 else ''}{abs(c):.3g}*{names[i]}"
        else:
            out += f" {'-' if c < 0 else '+'} {abs(c):.3g}*{names[i]}"
    return out


def _span_names(N: np.ndarray, names, tol: float = 1e-6) -> list[str]:
    """Describe the subspace spanned by the orthonormal columns of ``N``.

    States whose unit vector lies in the subspace are named individually; the
    remainder (orthogonal to those unit vectors) is described by combinations.
    """
    if N.shape[1] == 0:
        return []
    proj = np.einsum("ij,ij->i", N, N)  # ||N' e_i||^2 = diag(N N')
    pure = [i for i in range(N.shape[0]) if proj[i] > 1.0 - tol]
    out = [names[i] for i in pure]
    if len(pure) < N.shape[1]:
        # remove the pure directions, describe what is left
        E = np.eye(N.shape[0])[:, pure]
        rest = N - E @ (E.T @ N)
        U, s, _ = np.linalg.svd(rest, full_matrices=False)
        for j in range(N.shape[1] - len(pure)):
            out.append(describe_direction(U[:, j], names, tol))
    return out


def undetectable_modes(F, H, tol: float = 1e-9, names=None):
    """PBH test: the eigenvalues of ``F`` on/outside the unit circle not seen by ``H``.

    Returns
    -------
    list of (complex, list of str)
        Each undetectable eigenvalue with the states spanning its unobservable
        eigenspace ``null([lambda I - F; H])``.
    """
    F = np.asarray(F, dtype=float)
    H = np.asarray(H, dtype=float)
    n = F.shape[0]
    names = _names(names, n)
    out = []
    seen: list[complex] = []
    for lam in np.linalg.eigvals(F):
        if abs(lam) < 1.0 - 1e-9 or any(abs(lam - s) < 1e-6 for s in seen):
            continue
        seen.append(lam)
        M = np.vstack([lam * np.eye(n) - F, H.astype(complex)])
        _, s, Vh = np.linalg.svd(M)
        rank = int(np.sum(s > tol * max(1.0, s[0])))
        if rank < n:
            V = Vh[rank:].conj().T  # null space basis, complex
            N = scipy.linalg.orth(np.hstack([V.real, V.imag]))
            out.append((complex(lam), _span_names(N, names)))
    return out


class SteadyState(NamedTuple):
    """Result of :func:`steady_state_gain`, unpackable as MATLAB's ``[M, P, Z]``."""

    M: np.ndarray
    """Gain ``P H' (H P H' + R)^-1`` (innovation to a-posteriori estimate)."""
    P: np.ndarray
    """A-priori steady-state covariance (solution of the DARE)."""
    Z: np.ndarray
    """A-posteriori steady-state covariance ``(I - M H) P``."""


def steady_state_gain(F, H, Q, R, G=None, names=None) -> SteadyState:
    """Steady-state Kalman gain, like MATLAB's ``[M, P, Z] = dlqe(F, G, H, Q, R)``.

    Parameters
    ----------
    F : (n, n) array_like
    H : (l, n) array_like
    Q : (q, q) array_like
        Process noise covariance (``q = n`` without ``G``).
    R : (l, l) array_like
    G : (n, q) array_like, optional
        Noise input matrix, default identity.
    names : sequence of str, optional
        State names used in error messages.

    Returns
    -------
    SteadyState
        ``(M, P, Z)``. Note: python-control's ``dlqe`` returns ``F M`` as its gain,
        this function returns ``M`` as MATLAB does.

    Raises
    ------
    NoSteadyStateError
        When ``(F, H)`` is not detectable (checked before solving: the message names
        the undetectable states), or when the solver finds no finite solution.
    """
    F = as_square("F", F)
    n = F.shape[0]
    H = as_matrix("H", H, cols=n, cols_what="the size of F")
    l = H.shape[0]
    R = as_covariance("R", R, l, "the number of rows of H")
    G = np.eye(n) if G is None else as_matrix("G", G, rows=n, rows_what="the size of F")
    Q = as_covariance("Q", Q, G.shape[1], "the number of columns of G")
    nm = _names(names, n)
    bad = undetectable_modes(F, H, names=nm)
    if bad:
        states = sorted({s for _, ss in bad for s in ss}, key=lambda s: nm.index(s)
                        if s in nm else n)
        eigs = ", ".join(f"{lam.real:.6g}{lam.imag:+.3g}j" for lam, _ in bad)
        raise NoSteadyStateError(
            f"no steady-state Kalman gain: (F, H) is not detectable; the states "
            f"{', '.join(states)} are unobservable with eigenvalues {eigs} on or outside "
            f"the unit circle, so their error covariance grows without bound",
            undetectable=states,
            eigenvalues=[lam for lam, _ in bad],
        )
    GQGt = G @ Q @ G.T
    try:
        P = scipy.linalg.solve_discrete_are(F.T, H.T, 0.5 * (GQGt + GQGt.T), R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise NoSteadyStateError(
            f"no steady-state Kalman gain: the Riccati solver failed ({e}); check that "
            f"(F, G Q^1/2) has no uncontrollable modes on the unit circle and R > 0"
        ) from e
    P = 0.5 * (P + P.T)
    S = H @ P @ H.T + R
    M = np.linalg.solve(S, H @ P).T
    Z = (np.eye(n) - M @ H) @ P
    return SteadyState(M, P, 0.5 * (Z + Z.T))


@dataclass
class ObservabilityResult:
    """Result of :func:`observability`."""

    rank: int
    n: int
    singular_values: np.ndarray
    unobservable_basis: np.ndarray
    """``(n, n - rank)`` orthonormal basis of the unobservable subspace."""
    unobservable: list[str] = field(default_factory=list)
    """Unobservable directions by state name (``["x", "y"]`` or combinations)."""
    names: list[str] = field(default_factory=list)
    tol: float = 0.0

    @property
    def observable(self) -> bool:
        return self.rank == self.n

    def report(self) -> str:
        """Human readable summary."""
        lines = [f"observability matrix rank {self.rank} of {self.n} "
                 f"(SVD, tolerance {self.tol:.3g})"]
        if self.observable:
            lines.append("the system is observable")
        else:
            lines.append(
                f"unobservable subspace (dimension {self.n - self.rank}) spanned by: "
                + ", ".join(self.unobservable)
            )
            lines.append(
                "no measurement depends on these directions, so their estimate is driven "
                "only by the model and its error grows with the process noise"
            )
        return "\n".join(lines)


def observability(F, H, names=None, tol: float | None = None) -> ObservabilityResult:
    """Observability of ``(F, H)`` from the SVD of ``O = [H; H F; ...; H F^(n-1)]``.

    Each block row is scaled to unit norm-2 before the SVD (this does not change
    the null space) so that fast-decaying powers of ``F`` do not hide behind the
    rank tolerance. The rank is the number of singular values above
    ``tol`` (default ``max(O.shape) * eps * s_max * 1e3``); the right singular
    vectors of the others span the unobservable subspace ``null(O)``.
    """
    F = as_square("F", F)
    n = F.shape[0]
    H = as_matrix("H", H, cols=n, cols_what="the size of F")
    nm = _names(names, n)
    blocks = []
    Hk = H.copy()
    for _ in range(n):
        s = np.linalg.norm(Hk, 2)
        blocks.append(Hk / s if s > 0 else Hk)
        Hk = Hk @ F
    O = np.vstack(blocks)
    _, s, Vh = np.linalg.svd(O)
    if tol is None:
        tol = max(O.shape) * np.finfo(float).eps * (s[0] if s.size else 1.0) * 1e3
    rank = int(np.sum(s > tol))
    N = Vh[rank:].T
    return ObservabilityResult(rank, n, s, N, _span_names(N, nm), nm, float(tol))
