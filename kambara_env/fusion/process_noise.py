"""The ``kf``'s process noise derived from its models (issue 11, section 3).

What the fault-free thesis plant has and the ``kf``'s model does not:

* no white acceleration: the plant is deterministic given the thrust, and the filter
  predicts with the output of its own copy of the thrusters, the plant's thrust exactly
  (the thrust lag is modelled, not noise). So the white spectral densities
  ``q_linear`` / ``q_angular`` (:func:`kambara_env.fusion.linear_kf.process_noise`) are
  the user's additive knob (default 4e-4, a margin; the ``DERIVED`` tuning of
  :mod:`kambara_env.fusion.settings` sets a numerical floor);
* one model error, the thrust direction: the ``kf`` turns the body-frame thrust into the
  ground frame with the *estimated* attitude, a_hat = R(theta_hat) T_b / M, while the
  plant turns it with the true one (T_b = (T1 + T2, 0, -(T3 + T4 + T5)),
  :func:`~kambara_env.fusion.linear_kf.body_thrust_gain`). To first order in the attitude
  error e_theta = theta - theta_hat,

      a - a_hat = J e_theta,   J[:, q] = dR/d(angle_q)(theta_hat) T_b / M    (3 x 3),

  and over an interval h with the thrust held, the state error gains
  Gamma_DDX J e_theta, Gamma_DDX = int_0^h e^{A s} ds [:, DDX] (n x 3, the tabulated
  ``gd``). With C = Gamma_DDX J (n x 3) the error propagates as e' = (F + C S) e, S the
  selection of the three angle columns, so

      P' = F P F' + Q + C (F P S')' + (F P S') C' + C P_aa C'               (linearised)

  (P_aa = S P S', the prior angle covariance). This is the exact linearisation of the
  thrust term that the EKF makes through its Jacobian (Bar-Shalom, Li and Kirubarajan,
  *Estimation with Applications to Tracking and Navigation*, 2001, chapter 10). The
  ``consider`` variant keeps only C P_aa C' (the linearisation error treated as
  independent noise of the attitude's current covariance, Schmidt's consider
  covariance); ``off`` neither (the filter before this module).

*The attitude's change over the interval.* The ``kf`` holds the thrust over each sample
interval h; the plant turns it with the attitude as it changes. Turned with the attitude
at the interval's start, the velocity gains an error of h^2 / 2 (dR/dt) T_b / M per
interval, a drift of h / 2 psi' |T_b| / M across the thrust (at 0.5 rad/s, 30 N and
h = 5 ms, 3.4e-4 m/s^2, against velocity sigmas of order 1e-3 m/s): the ``kf``'s overconfident
velocities under PID on Waypoint with the positioning suite (e^2/P of dx, dy 3.9 and
4.4). With ``thrust_direction`` not ``off`` the ``kf`` turns the thrust (and takes J) at
the midpoint attitude theta_hat + h/2 theta_hat' (:func:`midpoint_angles`), which is
second order (the plant's transition over a control step, from states of a PID
episode: RMS velocity residual 2.9e-6 -> 1.8e-9 m/s). Its dependence on the rate
error, h/2 e_rate, is left out of J (h/2 sigma_rate is below 1e-7 rad there).

*A floor while thrusting* (``q_thrusting``, :func:`thrusting_noise`, every kind): white
noise on every degree of freedom added only while some thrust is not zero, a measured
stand-in for the numerical difference between the plant's and the filter's computation
of a moving trajectory (:data:`~kambara_env.fusion.settings.Q_THRUSTING`); ``DERIVED``
now takes that difference from the models instead (:mod:`kambara_env.fusion.model_error`).

Both functions work on plain arrays, so the Python reference
(:meth:`~kambara_env.fusion.estimation.StateEstimator.predict`) and the compiled predict
(:func:`kambara_env.fusion.predict_kernels.predict`) call the same code. At zero thrust C = 0 and
nothing changes (at rest the filter is the white-noise filter bit for bit).
"""

from __future__ import annotations

import numba
import numpy as np

from kambara_env.fusion.linear_kf import body_thrust_gain, process_noise
from kambara_env.fusion.records import KERNEL_OPTIONS
from kambara_env.vehicle.dynamics import DDX_ROWS, N_STATE, N_THRUST
from kambara_env.vehicle.linear import rotation_and_partials

THRUST_DIRECTION = ("off", "consider", "linearised")
"""Values of the setting ``thrust_direction``; the index is the tables' ``tdir`` code."""
TD_OFF, TD_CONSIDER, TD_LINEARISED = range(3)
_ANG = (6, 8, 10)


@numba.njit(**KERNEL_OPTIONS)
def thrusting(thrust):
    """Whether any thruster pushes (the thrust-direction terms and the ``q_thrusting``
    floor apply only then)."""
    for j in range(N_THRUST):
        if thrust[j] != 0.0:
            return True
    return False


@numba.njit(**KERNEL_OPTIONS)
def midpoint_angles(x, h):
    """The estimated attitude half way through a predict of ``h`` seconds at the
    estimated rates, (phi, theta, psi) + h/2 (phi', theta', psi'): where the ``kf`` turns
    the held thrust into the ground frame when ``thrust_direction`` is not ``off``
    (module docstring, *the attitude's change over the interval*)."""
    return x[6] + 0.5 * h * x[7], x[8] + 0.5 * h * x[9], x[10] + 0.5 * h * x[11]


@numba.njit(**KERNEL_OPTIONS)
def thrust_direction_terms(F, gd, rot, thrust, inv_mass, P, C, FE, paa):
    """C = Gamma_DDX J (n x 3), FE = F P[:, angles] (n x 3) and P_aa (3 x 3) from the prior
    P, at the estimated attitude (``rot``: R and dR/d(phi, theta, psi), (4, 3, 3)) and
    the held ``thrust``; returns False (nothing to add) at zero thrust.
    ``F`` (n x n) and ``gd`` (n x 3) are the interval's transition and Gamma[:, DDX]."""
    if not thrusting(thrust):
        return False
    n = P.shape[0]
    for i in range(n):
        for q in range(3):
            C[i, q] = 0.0
    for q in range(3):
        for p in range(3):  # J[p, q] = (dR/d angle_q T_b)_p / M
            jpq = 0.0
            for j in range(N_THRUST):
                jpq += body_thrust_gain(rot[q + 1, p, 0], rot[q + 1, p, 2], j,
                                        inv_mass) * thrust[j]
            if jpq != 0.0:
                for i in range(n):
                    C[i, q] += gd[i, p] * jpq
    for i in range(n):
        for q in range(3):
            s = 0.0
            for c in range(n):
                f = F[i, c]
                if f != 0.0:
                    s += f * P[c, _ANG[q]]
            FE[i, q] = s
    for p in range(3):
        for q in range(3):
            paa[p, q] = P[_ANG[p], _ANG[q]]
    return True


@numba.njit(**KERNEL_OPTIONS)
def add_thrust_direction(P, C, FE, paa, linearised):
    """P += C P_aa C' (+ C FE' + FE C' if ``linearised``): the terms of the module
    docstring, upper triangle computed and mirrored so P stays exactly symmetric."""
    n = P.shape[0]
    for i in range(n):
        ci0, ci1, ci2 = C[i, 0], C[i, 1], C[i, 2]
        t0 = ci0 * paa[0, 0] + ci1 * paa[1, 0] + ci2 * paa[2, 0]
        t1 = ci0 * paa[0, 1] + ci1 * paa[1, 1] + ci2 * paa[2, 1]
        t2 = ci0 * paa[0, 2] + ci1 * paa[1, 2] + ci2 * paa[2, 2]
        for j in range(i, n):
            s = t0 * C[j, 0] + t1 * C[j, 1] + t2 * C[j, 2]
            if linearised:
                s += (ci0 * FE[j, 0] + ci1 * FE[j, 1] + ci2 * FE[j, 2]
                      + FE[i, 0] * C[j, 0] + FE[i, 1] * C[j, 1] + FE[i, 2] * C[j, 2])
            v = P[i, j] + s
            P[i, j] = v
            P[j, i] = v


def white_noise(n: int, h: float, q: float) -> np.ndarray:
    """White process noise of spectral density ``q`` over ``h`` on the 12 vehicle states
    of an ``n``-state filter (bias states get none): the ``qthr`` (``q_thrusting``) and
    ``qadd`` (the adaptive ceiling, :mod:`~kambara_env.fusion.adaptive_noise`) tables."""
    Q = np.zeros((n, n))
    Q[:N_STATE, :N_STATE] = process_noise(h, q, q)
    return Q


def thrusting_noise(est, Q: np.ndarray, h: float, thrust) -> np.ndarray:
    """The Python reference's white process noise of a predict over ``h`` (any kind):
    ``Q`` plus the ``q_thrusting`` floor on every (position, rate) pair while any thrust
    is not zero (module docstring). The compiled predicts add the same table after
    F P F' + Q (:func:`kambara_env.fusion.kernels.filter_step_predict`)."""
    q = est.settings.q_thrusting
    if q == 0.0 or not thrusting(np.asarray(thrust, dtype=np.float64)):
        return Q
    return Q + white_noise(est.n, h, q)


def kf_process_noise(est, F, gamma, Q, thrust, h) -> np.ndarray:
    """The Python ``kf``'s process noise of one interval: ``Q`` (white, tabulated) plus the
    thrust-direction terms from the prior P at the estimate (``est`` a
    :class:`~kambara_env.fusion.estimation.StateEstimator`; ``F``, ``gamma`` (n x 12)
    its augmented interval, ``h`` its length: J is taken at :func:`midpoint_angles`).
    The compiled predict adds the same terms to P after F P F' + Q
    (:func:`kambara_env.fusion.predict_kernels.predict`)."""
    mode = THRUST_DIRECTION.index(est.settings.thrust_direction)
    if mode == TD_OFF:
        return Q
    f, n = est.filter, est.n
    C, FE, paa = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3))
    rot = np.stack(rotation_and_partials(*midpoint_angles(f.x, h)))
    gd = np.ascontiguousarray(gamma[:, list(DDX_ROWS)])
    if not thrust_direction_terms(F, gd, rot, np.asarray(thrust, dtype=np.float64),
                                  est._model.inv_mass, f.P, C, FE, paa):
        return Q
    extra = np.zeros((n, n))
    add_thrust_direction(extra, C, FE, paa, mode == TD_LINEARISED)
    return Q + extra
