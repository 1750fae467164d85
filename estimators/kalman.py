"""Linear discrete-time Kalman filter with a compiled core.

Model (Kalman 1960; notation of Simon, *Optimal State Estimation*, 2006, ch. 5)::

    x[k+1] = F x[k] + B u[k] + G w[k],      w ~ N(0, Q)
    z[k]   = H x[k] + D u[k] + v[k],        v ~ N(0, R)

Time update::

    x <- F x + B u
    P <- F P F' + G Q G'

Measurement update::

    y = z - H x - D u               (innovation)
    S = H P H' + R                  (innovation covariance)
    K = P H' S^-1                   (gain)
    x <- x + K y
    P <- (I - K H) P (I - K H)' + K R K'      (Joseph form, Bucy & Joseph 1968)
    NIS = y' S^-1 y

The Joseph form keeps ``P`` symmetric positive semi-definite even when ``K`` is
not exactly optimal (rounding, gated or suboptimal gains); ``joseph=False``
uses the cheaper ``P <- (I - K H) P``.
"""

from __future__ import annotations

import numpy as np

from . import kernels as _k
from ._common import FilterBookkeeping
from ._validation import as_covariance, as_matrix, as_square, as_vector
from .quantised import apply_quantum

__all__ = ["KalmanFilter"]

_X0 = "the length of x0"


class KalmanFilter(FilterBookkeeping):
    """Linear Kalman filter; validated Python API over :mod:`estimators.kernels`.

    Parameters
    ----------
    F : (n, n) array_like
        State transition matrix.
    B : (n, m) array_like or None
        Input matrix; ``None`` means no input (``m = 0``).
    H : (l, n) array_like
        Default measurement matrix.
    Q : (q, q) array_like
        Process noise covariance of ``w`` (``q = n`` when ``G`` is omitted).
    R : (l, l) array_like
        Default measurement noise covariance (symmetric PSD; a 1-D array is a diagonal).
    x0 : (n,) array_like
        Initial state estimate; fixes ``n``.
    P0 : (n, n) array_like
        Initial covariance (symmetric PSD).
    D : (l, m) array_like, optional
        Input feedthrough of the measurement (accelerometers see thrust directly).
    G : (n, q) array_like, optional
        Noise input matrix; defaults to the identity.
    joseph : bool
        Joseph-form covariance update (default) or the simple form.
    symmetrize : bool
        Replace ``P`` by ``(P + P')/2`` after each update (default True).
    gate_probability : float or None
        If given (e.g. 0.99), reject a measurement whose NIS exceeds the chi-square
        quantile for its dimension: ``x``/``P`` stay unchanged, ``n_gated`` grows and
        :meth:`update` returns False.
    P0_reset : (n, n) array_like, optional
        Covariance used when the filter diverges (default ``P0``).
    on_divergence : {"reset", "raise"}
        On a non-finite state, non-finite or non-PSD covariance: re-initialise around
        the last good estimate with ``P0_reset`` (counted in ``n_resets``, recorded in
        ``resets``) or raise :class:`~estimators.FilterDivergedError`.

    Attributes
    ----------
    x, P : ndarray
        Current estimate and covariance (updated in place; copy to keep history).
    y, S, K : ndarray
        Innovation, its covariance and the gain of the last update.
    nis : float
        Normalised innovation squared ``y' S^-1 y`` of the last update (also set when
        the update was gated).
    GQGt : ndarray
        The precomputed ``G Q G'`` used by :meth:`predict`.
    """

    def __init__(
        self,
        F,
        B,
        H,
        Q,
        R,
        x0,
        P0,
        D=None,
        G=None,
        *,
        joseph: bool = True,
        symmetrize: bool = True,
        gate_probability: float | None = None,
        P0_reset=None,
        on_divergence: str = "reset",
    ):
        self.x = as_vector("x0", x0).copy()
        n = self.x.shape[0]
        self.n = n
        self.F = as_square("F", F)
        if self.F.shape[0] != n:
            raise ValueError(f"F has shape {self.F.shape}, expected ({n}, {n}) ({_X0})")
        if B is None:
            self.B = np.zeros((n, 0))
        else:
            self.B = as_matrix("B", B, rows=n, rows_what=_X0)
        self.m = self.B.shape[1]
        self.H = as_matrix("H", H, cols=n, cols_what=_X0)
        l = self.H.shape[0]
        self.R = as_covariance("R", R, l, "the number of rows of H")
        self.D = self._check_D(D, l)
        if G is None:
            self.G = np.eye(n)
        else:
            self.G = as_matrix("G", G, rows=n, rows_what=_X0)
        q = self.G.shape[1]
        self.Q = as_covariance("Q", Q, q, "the number of columns of G" if G is not None else _X0)
        self.GQGt = np.ascontiguousarray(self.G @ self.Q @ self.G.T)
        self.GQGt = 0.5 * (self.GQGt + self.GQGt.T)
        self.P = as_covariance("P0", P0, n, _X0).copy()
        self.joseph = bool(joseph)
        self.symmetrize = bool(symmetrize)
        self._u0 = np.zeros(self.m)
        self._bufs: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.work = _k.make_work(n, l)
        self.y, self.S, self.K = self._buffers(l)
        self._init_bookkeeping(P0_reset, gate_probability, on_divergence, n)

    # -- helpers -----------------------------------------------------------------
    def _check_D(self, D, l):
        if D is None:
            return np.zeros((l, self.m))
        return as_matrix(
            "D", D, rows=l, cols=self.m, rows_what="the number of rows of H",
            cols_what="the number of columns of B",
        )

    def _buffers(self, l):
        b = self._bufs.get(l)
        if b is None:
            b = (np.zeros(l), np.zeros((l, l)), np.zeros((self.n, l)))
            self._bufs[l] = b
            if l > self.work.shape[1]:
                self.work = _k.make_work(self.n, l)
        return b

    def _input(self, u):
        if u is None:
            return self._u0
        if self.m == 0:
            raise ValueError("u was given but the filter has no input (B is None)")
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (self.m,):
            u = as_vector("u", u, self.m, "the number of columns of B")
        if not u.flags.c_contiguous:  # one compiled specialisation only
            u = np.ascontiguousarray(u)
        return u

    # -- filter steps ----------------------------------------------------------------
    def predict(self, u=None) -> None:
        """Time update ``x <- F x + B u``, ``P <- F P F' + G Q G'``.

        Parameters
        ----------
        u : (m,) array_like, optional
            Input; zero when omitted.
        """
        u = self._input(u)
        self._remember_good()
        status = _k.kf_predict(self.x, self.P, self.F, self.B, u, self.GQGt, self.work)
        if status != _k.STATUS_OK:
            self._handle("predict", status, u)

    def update(self, z, u=None, H=None, R=None, D=None, quantum=None) -> bool:
        """Measurement update with ``z`` (optionally a subset with its own ``H``, ``R``, ``D``).

        Sequential updates with different ``H``/``R`` fuse multi-rate sensors; when
        the noise of the subsets is uncorrelated the result equals one stacked update.

        Parameters
        ----------
        z : (l,) array_like
            Measurement.
        u : (m,) array_like, optional
            Input for the feedthrough ``D u``; zero when omitted.
        H : (l, n) array_like, optional
            Measurement matrix for this call (default the constructor's ``H``).
        R : (l, l) array_like, optional
            Measurement noise covariance for this call (required when ``H`` is given
            with a different number of rows).
        D : (l, m) array_like, optional
            Feedthrough for this call (default the constructor's ``D`` if ``H`` is the
            default one, else zero).
        quantum : (delta, noise_var), two (l,) arrays, optional
            Quantised channels (``delta > 0``, their step) read with the interval model
            of :mod:`estimators.quantised` (``noise_var`` their white noise without the
            quantisation's delta^2/12, which ``R`` includes); default: the white model.

        Returns
        -------
        bool
            True if the measurement was incorporated; False if it was gated or the
            filter had to be reset.
        """
        if H is None:
            H_, R_, D_ = self.H, self.R, self.D
            if R is not None:
                R_ = as_covariance("R", R, H_.shape[0], "the number of rows of H")
            if D is not None:
                D_ = self._check_D(D, H_.shape[0])
        else:
            H_ = as_matrix("H", H, cols=self.n, cols_what=_X0)
            l = H_.shape[0]
            if R is None:
                if l != self.R.shape[0]:
                    raise ValueError(
                        f"H has {l} rows but no R was given and the default R is "
                        f"{self.R.shape}; pass R of shape ({l}, {l})"
                    )
                R_ = self.R
            else:
                R_ = as_covariance("R", R, l, "the number of rows of H")
            D_ = self._check_D(D, l)
        l = H_.shape[0]
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (l,):
            z = as_vector("z", z, l, "the number of rows of H")
        if not z.flags.c_contiguous:
            z = np.ascontiguousarray(z)
        u = self._input(u)
        corr = 0.0
        if quantum is not None:
            z, R_, corr = self._interval(z, u, H_, R_, D_, quantum, l)
        y, S, K = self._buffers(l)
        self.y, self.S, self.K = y, S, K
        self._remember_good()
        nis, status = _k.kf_update(
            self.x, self.P, z, H_, D_, u, R_, y, S, K, self.work,
            self._gate(l) - corr, self.joseph, self.symmetrize,
        )
        self.nis = nis + corr
        self.n_steps += 1
        if status == _k.STATUS_OK:
            return True
        if status == _k.STATUS_GATED:
            self.n_gated += 1
            return False
        self._handle("update", status, u, z)
        return False

    def _interval(self, z, u, H, R, D, quantum, l):
        """The interval model as a pseudo-measurement: (z', R', NIS correction) such that
        the white update of z' with R' is :func:`~estimators.quantised.apply_quantum`'s
        (y' = z' - H x - D u, S' = H P H' + R')."""
        y = z - H @ self.x - D @ u
        HPHt = H @ self.P @ H.T
        S = 0.5 * (HPHt + HPHt.T) + 0.5 * (R + R.T)
        y_new, _, R_new, corr = apply_quantum(quantum, y, S, R, l)
        return z + (y_new - y), R_new, corr

    def _handle(self, step, status, u, z=None):
        if status == _k.STATUS_U_NONFINITE:
            as_vector("u", u)  # raises, naming the bad entries
        if status == _k.STATUS_Z_NONFINITE:
            as_vector("z", z)
        if status == _k.STATUS_S_NOT_PD:
            self._diverged(step, _k.STATUS_TEXT[status], self.S.copy(), "S")
            return
        P = self.P.copy() if status == _k.STATUS_P_NOT_PSD else None
        self._diverged(step, _k.STATUS_TEXT[status], not_pd_matrix=P)

    def predict_update(self, z, u=None) -> bool:
        """:meth:`predict` with ``u`` then :meth:`update` with ``z`` (default ``H``/``R``)."""
        self.predict(u)
        return self.update(z, u)

    def __repr__(self) -> str:
        return (
            f"KalmanFilter(n={self.n}, m={self.m}, l={self.H.shape[0]}, joseph={self.joseph}, "
            f"gate_probability={self.gate_probability}, n_gated={self.n_gated}, "
            f"n_resets={self.n_resets})"
        )
