"""The quantisation-aware ("interval") measurement update of quantised scalar channels.

A channel reads u = h(x) + n, n ~ N(0, sigma^2), on a grid of step Delta:
z = Delta round(u / Delta). The white model treats z - u as noise of variance
Delta^2 / 12, which holds when sigma >~ Delta / 2 (Widrow and Kollar 2008, *Quantization
Noise*, ch. 4-5); below that, a slowly moving u stays on one grid point and the
reading's error is a fixed function of the state, not white noise.

The interval model instead reads z as "u lies in [z - Delta/2, z + Delta/2]". With the
prior N(x_hat, P), u - mu (mu = h(x_hat)) is N(0, s), s = H P H' + sigma^2, and given
the reading it is that normal truncated to [y - Delta/2, y + Delta/2] (y = z - mu the
white innovation), with mean m and variance v (:func:`truncated_moments`). The
moment-matched update (Curry 1970, *Estimation under quantized measurements*; exact in
its first two moments for linear H and a Gaussian prior) is

    x+ = x_hat + K m,   P+ = P - K s K' + K v K',   K = P H' / s.

It is the ordinary Kalman update with the innovation y' = m s / (s - v) and the
innovation variance s' = s^2 / (s - v) (then K' y' = K m and K' s' K'' = K (s - v) K'
with K' = P H' / s'), which is how :func:`interval_innovation` applies it: it rewrites y
and the diagonal of S in place, and every filter's own gain, update and Joseph form run
unchanged on them.

Several channels of one sample (a diagonal R) are handled together, each with its moments
from the common prior. That equals sequential scalar updates, and the exact moment match
of the joint posterior, when the channels' predicted values are uncorrelated under the
prior (H P H' diagonal): then the first update changes neither the mean nor the variance
of the second channel's prediction. With correlated channels it approximates them (each
channel's truncation is taken on its marginal).

NIS. The filter's y'^2 / s' = m^2 / (s - v) does not have mean 1 under the model (0.3-0.97
in a Monte Carlo with sigma = Delta / 4 to Delta / 2). What does is the conditional
expectation of the white NIS given the reading,

    NIS = E[(u - mu)^2 | z] / s = (m^2 + v) / s,

whose mean over the readings is E[(u - mu)^2] / s = 1 exactly (the tower property), for
any position of mu on the grid. Its variance is at most chi-square(1)'s 2, so a
chi-square window or gate on it keeps (or lowers) its false-alarm rate.
:func:`interval_innovation` returns the correction that turns the whitened y'^2 / s' of
each channel into it; the caller adds it to the NIS it computes and gates on.

Where the interval model carries no information beyond the white one it is not applied
(the channel keeps the white y and S): an interval narrower than 1e-3 sqrt(s) (the white
model is exact there), one lying entirely beyond 8 sqrt(s) (an outlier: the white NIS
gates it as before), or one whose truncated variance is within 1e-9 of s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._validation import as_vector
from .kernels import _FM

_SQRT_HALF = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
NARROW = 1.0e-3
"""Intervals narrower than this many predicted standard deviations keep the white model."""
TAIL = 8.0
"""Intervals entirely beyond this many predicted standard deviations keep the white model."""


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def truncated_moments(a, b):
    """(mean, variance, ok) of a standard normal truncated to [a, b], a < b (either may be
    infinite). ``ok`` is False where the interval model is not applied (module docstring:
    narrower than :data:`NARROW`, beyond :data:`TAIL`, or no finite positive variance).

    An interval on the positive side is mirrored to the negative one, where
    Phi(b) - Phi(a) = (erfc(-b / sqrt 2) - erfc(-a / sqrt 2)) / 2 has no cancellation."""
    if not (b - a >= NARROW):
        return 0.0, 0.0, False
    sign = 1.0
    if a > 0.0:
        a, b, sign = -b, -a, -1.0
    if b < -TAIL:
        return 0.0, 0.0, False
    mass = 0.5 * (math.erfc(-b * _SQRT_HALF) - math.erfc(-a * _SQRT_HALF))
    pa = _INV_SQRT_2PI * math.exp(-0.5 * a * a) if math.isfinite(a) else 0.0
    pb = _INV_SQRT_2PI * math.exp(-0.5 * b * b) if math.isfinite(b) else 0.0
    apa = a * pa if math.isfinite(a) else 0.0
    bpb = b * pb if math.isfinite(b) else 0.0
    if not mass > 0.0:
        return 0.0, 0.0, False
    m = (pa - pb) / mass
    v = 1.0 + (apa - bpb) / mass - m * m
    if not (v > 0.0 and 1.0 - v > 1.0e-9):
        return 0.0, 0.0, False
    return sign * m, v, True


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def _channel(y, S, R, p, d, noise_var):
    """Channel ``p`` of :func:`interval_innovation` (step ``d``); its NIS correction."""
    s = S[p, p] - R[p, p] + noise_var
    if not (d > 0.0 and s > 0.0):
        return 0.0
    sd = math.sqrt(s)
    m, v, ok = truncated_moments((y[p] - 0.5 * d) / sd, (y[p] + 0.5 * d) / sd)
    if not ok:
        return 0.0
    keep = 1.0 - v  # (s - v_abs) / s
    y[p] = sd * m / keep
    S[p, p] = s / keep
    return m * m + v - m * m / keep


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def interval_innovation(y, S, R, delta, noise_var, l):
    """Apply the interval model (module docstring) to the first ``l`` channels in place:
    ``y`` (innovation z - mu), ``S`` (H P H' + R) and ``R`` (the white noise covariance S
    was built with: noise plus delta^2/12; read only). A channel with ``delta > 0`` gets
    the predictive variance s = S - R + noise_var, y <- m s / (s - v) and
    S <- s^2 / (s - v); other channels are left as they are. Returns the NIS correction:
    the sum over the changed channels of (m^2 + v) / s - m^2 / (s - v), to be added to
    the NIS y' S^-1 y computed on the rewritten y and S."""
    corr = 0.0
    for p in range(l):
        corr += _channel(y, S, R, p, delta[p], noise_var[p])
    return corr


@numba.njit(cache=True, fastmath=_FM, error_model="numpy")
def interval_innovation_rotated(y, S, R, delta, noise_var, l, a, T):
    """:func:`interval_innovation` where rows ``a..a+2`` read T u of three quantised
    channels u (T orthogonal 3 x 3: a body-frame vector turned into another frame,
    ``delta``/``noise_var`` entries a..a+2 are u's): those rows are taken into u's
    frame (y_u = T' y, S_u = T' S T, R_u = T' R T), read there, and S gets
    T (S_u' - S_u) T' back; the other rows as in :func:`interval_innovation`. A linear
    change of measurement coordinates changes no Kalman update, so this is the interval
    model of u. ``a < 0``: :func:`interval_innovation`."""
    if a < 0:
        return interval_innovation(y, S, R, delta, noise_var, l)
    corr = 0.0
    for p in range(l):
        if p < a or p >= a + 3:
            corr += _channel(y, S, R, p, delta[p], noise_var[p])
    yu, Su, Ru = np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            yu[i] += T[j, i] * y[a + j]
            for k in range(3):
                for m in range(3):
                    Su[i, j] += T[k, i] * S[a + k, a + m] * T[m, j]
                    Ru[i, j] += T[k, i] * R[a + k, a + m] * T[m, j]
    ds = np.zeros(3)
    for i in range(3):
        before = Su[i, i]
        corr += _channel(yu, Su, Ru, i, delta[a + i], noise_var[a + i])
        ds[i] = Su[i, i] - before
    for i in range(3):
        v = 0.0
        for j in range(3):
            v += T[i, j] * yu[j]
            for k in range(3):
                S[a + i, a + j] += T[i, k] * ds[k] * T[j, k]
        y[a + i] = v
    return corr


def apply_quantum(quantum, y, S, R, l):
    """The interval model (module docstring) on a filter's innovation y and its S:
    (y, S, R and the NIS correction) with y and S rewritten, R' = R + (S' - S) (so a
    Joseph form sees the same S); unchanged where ``quantum`` is None. ``quantum`` is
    (delta, noise_var) or (delta, noise_var, (a, T)): rows a..a+2 read T u
    (:func:`interval_innovation_rotated`)."""
    if quantum is None:
        return y, S, R, 0.0
    delta, noise_var = (as_vector(name, q, l, "the length of h(x, u)")
                        for name, q in zip(("quantum delta", "quantum noise_var"), quantum[:2],
                                           strict=True))
    a, T = quantum[2] if len(quantum) > 2 else (-1, np.eye(3))
    y_new, S_new = y.copy(), S.copy()
    corr = interval_innovation_rotated(y_new, S_new, R, delta, noise_var, l, int(a),
                                       np.ascontiguousarray(T, dtype=np.float64))
    return y_new, S_new, R + (S_new - S), corr


def interval_nis_per_output(y, S, R, delta, noise_var) -> np.ndarray:
    """(l,) each output's NIS on its own, a diagnostic (the filters gate on the joint
    NIS): y_p^2 / S_pp, and for an output with ``delta[p] > 0`` its interval NIS
    (m^2 + v) / s (module docstring) where the interval model applies. ``y`` (l,) the white
    innovation, ``S`` (l, l) its H P H' + R, ``R`` the white R; only S's diagonal
    enters, so a sample's joint NIS is not the sum of these when S has cross terms."""
    y = as_vector("y", y)
    delta, noise_var = (as_vector(name, q, len(y), "the length of y")
                        for name, q in (("delta", delta), ("noise_var", noise_var)))
    out = y**2 / np.diag(S)
    for p in np.flatnonzero(delta > 0):
        y_p, S_p = y.copy(), np.array(S, dtype=np.float64)
        corr = _channel(y_p, S_p, np.asarray(R, dtype=np.float64), int(p), float(delta[p]),
                        float(noise_var[p]))
        out[p] = y_p[p] ** 2 / S_p[p, p] + corr
    return out
