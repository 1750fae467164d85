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

Both functions work on plain arrays, so the Python reference
(:meth:`~kambara_env.fusion.estimation.StateEstimator.predict`) and the compiled predict
(:func:`kambara_env.fusion.kernels.predict`) call the same code. At zero thrust C = 0 and
nothing changes (at rest the filter is the white-noise filter bit for bit).
"""

from __future__ import annotations

import numba
import numpy as np

from kambara_env.fusion.linear_kf import body_thrust_gain
from kambara_env.fusion.records import KERNEL_OPTIONS
from kambara_env.vehicle.dynamics import DDX_ROWS, N_THRUST
from kambara_env.vehicle.linear import rotation_and_partials

THRUST_DIRECTION = ("off", "consider", "linearised")
"""Values of the setting ``thrust_direction``; the index is the tables' ``tdir`` code."""
TD_OFF, TD_CONSIDER, TD_LINEARISED = range(3)
_ANG = (6, 8, 10)


@numba.njit(**KERNEL_OPTIONS)
def thrust_direction_terms(F, gd, rot, thrust, inv_mass, P, C, FE, paa):
    """C = Gamma_DDX J (n x 3), FE = F P[:, angles] (n x 3) and P_aa (3 x 3) from the prior
    P, at the estimated attitude (``rot``: R and dR/d(phi, theta, psi), (4, 3, 3)) and
    the held ``thrust``; returns False (nothing to add) at zero thrust.
    ``F`` (n x n) and ``gd`` (n x 3) are the interval's transition and Gamma[:, DDX]."""
    moving = False
    for j in range(N_THRUST):
        if thrust[j] != 0.0:
            moving = True
    if not moving:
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


def kf_process_noise(est, F, gamma, Q, thrust) -> np.ndarray:
    """The Python ``kf``'s process noise of one interval: ``Q`` (white, tabulated) plus the
    thrust-direction terms from the prior P at the estimate (``est`` a
    :class:`~kambara_env.fusion.estimation.StateEstimator`; ``F``, ``gamma`` (n x 12)
    its augmented interval). The compiled predict adds the same terms to P after
    F P F' + Q (:func:`kambara_env.fusion.kernels.predict`)."""
    mode = THRUST_DIRECTION.index(est.settings.thrust_direction)
    if mode == TD_OFF:
        return Q
    f, n = est.filter, est.n
    C, FE, paa = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3))
    rot = np.stack(rotation_and_partials(f.x[6], f.x[8], f.x[10]))
    gd = np.ascontiguousarray(gamma[:, list(DDX_ROWS)])
    if not thrust_direction_terms(F, gd, rot, np.asarray(thrust, dtype=np.float64),
                                  est._model.inv_mass, f.P, C, FE, paa):
        return Q
    extra = np.zeros((n, n))
    add_thrust_direction(extra, C, FE, paa, mode == TD_LINEARISED)
    return Q + extra
