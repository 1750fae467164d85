"""Process noise from what the filters' models get wrong while the vehicle manoeuvres
(issue 11, section 3): the plant integrator's local truncation error, and the ``kf``'s
linear model against the nonlinear one. Both are computed at the estimate, each predict,
by :func:`model_error_vector`, which every kind calls (the Python reference,
:meth:`~kambara_env.fusion.estimation.StateEstimator.predict`, and the compiled
predicts through :func:`kambara_env.fusion.kernels.filter_step_predict`).

*The plant's RK4.* The env integrates the vehicle with classical RK4 at the step
h_p = ``control_period / substeps`` (0.025 s by default), thrust held. For a linear
system x' = A x + b RK4 reproduces the Taylor series of the exact step through h^4, so
its local error is h^5 / 5! x^(5) + O(h^6), x^(5) = A^4 (A x + b); for a nonlinear f the
order-5 error is a sum over the elementary differentials of order 5 (Hairer, Norsett and
Wanner, *Solving Ordinary Differential Equations I*, 2nd ed. 1993, section II.3): the
one of the linearised flow, f'^4 f, has the coefficient 1/120 exactly (b' A^4 1 = 0 for
four explicit stages), the others involve f'' (the restoring moments' curvature, the
thrust turned by the attitude) and are left out here. So the plant's error per step at
the estimate is

    e = -h_p^5 / 120 J^4 f(x_hat, u),       J = df/dx at (x_hat, u)

(RK4's step minus the exact one),

from :func:`~kambara_env.vehicle.dynamics.derivative_kernel` and
:func:`~kambara_env.vehicle.dynamics.jacobian_kernel`. The ``ekf`` and ``ukf`` predict
with RK4 themselves, over the sample interval h: their own error over h is h^5 / 120
x^(5), the plant's over the same time h / h_p of its steps, so their prediction differs
from the plant's by (h / 120) (h_p^4 - h^4) x^(5), i.e. e (1 - (h / h_p)^4) per plant step;
the ``kf`` predicts with the exact exponential of its linear model, so e itself.
At rest at the equilibrium f = 0 and e = 0 (at an estimate off it by eps, |e| is of
order (|lambda| h_p)^5 / 120 eps, 1e-7 eps: nothing against P ~ eps^2).

*The ``kf``'s linear model.* Its rotational rows are the small-angle ones: the restoring
moments M g l6 phi and M g l6 theta where the plant has M g l6 sin(phi) cos(theta) and
M g l6 cos(phi) sin(theta) (its translational rows turn the thrust with the attitude
like the plant, :mod:`kambara_env.fusion.process_noise`; the heading row is linear in
both). The angular-acceleration error at the estimate,

    d = f(x_hat, u)[rates] - (A x_hat + B u)[rates]         (third order in the angles),

held over a plant step moves each (angle, rate) pair by (h_p^2 / 2 d, h_p d).

*As process noise.* Both errors are deterministic functions of the true state, which the
filter does not know; it knows their size at its estimate. Each plant step's error
w = e (+ the ``kf``'s linear-model term) is taken as an independent zero-mean error of
that size and direction (the treatment of model error as process noise of Bar-Shalom,
Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001,
sections 6.2 and 11.6): over a predict of h, h / h_p of them,

    Q_model = (h / h_p) w w'          (on the 12 vehicle states; bias states get none),

which depends on the interval only through h, like white noise, and is zero at rest.

*Coherence.* The errors are not independent from step to step: they follow the
manoeuvre, and a mode accumulates a coherent error over its memory. For an error
sequence with correlation rho = exp(-h_p / tau) per step (correlation time tau) driving
a first-order mode of decay rate a (phi = exp(-a h_p) per step), the mode's stationary
variance is (1 + rho phi) / (1 - rho phi) times that of independent steps (the
variance of an AR(1) response to AR(1) input; about 2 tau / (h_p (1 + a tau)) for
tau >> h_p, 1 for tau = 0). So each entry of w is scaled by the square root of that
factor for its degree of freedom (:func:`coherence_factors`; a from the linear model,
the real part of the eigenvalues for roll and pitch). tau is a property of the
manoeuvre, measured from the plant's own error series (``scripts/model_error_coherence.py``:
the error accumulated through the linear model's transition against the white model's,
per state, along PID episodes) and set by ``model_error_time_s``.
"""

from __future__ import annotations

import numba
import numpy as np

from kambara_env.fusion.records import KERNEL_OPTIONS
from kambara_env.vehicle.dynamics import N_STATE, N_THRUST, derivative_kernel, jacobian_kernel

_RATE_ROWS = (7, 9, 11)


@numba.njit(**KERNEL_OPTIONS)
def model_error_vector(x, thrust, c, aang, bang, h_plant, h, own_rk4, linear, fac, work,
                       jac, jb, rot):
    """Each plant step's model error at the estimate into ``work[3]`` (12; module
    docstring): the plant's RK4 truncation -h_p^5 / 120 J^4 f (its step minus the
    exact one), times 1 - (h / h_p)^4 if
    the filter predicts with RK4 itself (``own_rk4``), plus, if ``linear``, the ``kf``'s
    linear-model error (h_p^2 / 2 d, h_p d) on each (angle, rate) pair, each entry times
    its mode's ``fac`` (:func:`coherence_factors`). Returns h / h_p,
    the number of plant steps in the predict (0 when ``h_plant`` is 0: nothing to add).

    ``x`` the estimate (>= 12 entries), ``c`` the believed vehicle's kernel constants,
    ``aang``/``bang`` the linear model's angular-acceleration rows (3 x 12, 3 x 5);
    scratch: ``work`` (4, 12), ``jac`` (12, 12), ``jb`` (12, 5), ``rot`` (4, 3, 3)."""
    if h_plant <= 0.0:
        return 0.0
    f, v, t, w = work[0], work[1], work[2], work[3]
    derivative_kernel(x, thrust, c, f)
    jacobian_kernel(x, thrust, c, rot, jac, jb)
    for i in range(N_STATE):
        v[i] = f[i]
    for _ in range(4):  # v = J^4 f
        for i in range(N_STATE):
            s = 0.0
            for j in range(N_STATE):
                a = jac[i, j]
                if a != 0.0:
                    s += a * v[j]
            t[i] = s
        for i in range(N_STATE):
            v[i] = t[i]
    scale = -h_plant**5 / 120.0  # RK4 minus the exact step: the Taylor terms it drops
    if own_rk4:
        r = h / h_plant
        scale *= 1.0 - r**4
    for i in range(N_STATE):
        w[i] = scale * v[i]
    if linear:
        for q in range(3):
            row = _RATE_ROWS[q]
            lin = 0.0
            for j in range(N_STATE):
                lin += aang[q, j] * x[j]
            for j in range(N_THRUST):
                lin += bang[q, j] * thrust[j]
            d = f[row] - lin
            w[row - 1] += 0.5 * h_plant * h_plant * d
            w[row] += h_plant * d
    for i in range(N_STATE):
        w[i] *= fac[i]
    return h / h_plant


@numba.njit(**KERNEL_OPTIONS)
def add_model_error(P, w, steps):
    """P[:12, :12] += steps w w' (:func:`model_error_vector`), each entry computed once
    and mirrored so P stays exactly symmetric."""
    for i in range(N_STATE):
        wi = w[i]
        if wi == 0.0:
            continue
        for j in range(i, N_STATE):
            s = steps * (wi * w[j])
            P[i, j] += s
            if j != i:
                P[j, i] += s


def coherence_factors(a: np.ndarray, h_plant: float, tau) -> np.ndarray:
    """The factor on each entry of the per-step error for an error of correlation time
    ``tau`` (module docstring, *coherence*): sqrt((1 + rho phi) / (1 - rho phi)),
    rho = exp(-h_p / tau), phi = exp(-a h_p), with a the decay rate of the entry's mode in
    the linear model ``a`` (12 x 12): -A[r, r] for a
    first-order rate r (velocities, heading rate), -A[r, r] / 2, the real part of the
    eigenvalues, for a rate with a restoring term (roll, pitch); the angle or position
    of a pair takes its rate's. ``tau``: one number or one per degree of freedom (x, y,
    z, roll, pitch, heading); 0: a factor 1 (each plant step's error independent)."""
    fac = np.ones(N_STATE)
    taus = np.broadcast_to(np.asarray(tau, dtype=np.float64), (N_STATE // 2,))
    if h_plant <= 0.0:
        return fac
    for r in range(1, N_STATE, 2):
        t = taus[r // 2]
        if t > 0.0:
            decay = -a[r, r] / (2.0 if a[r, r - 1] != 0.0 else 1.0)
            rf = np.exp(-h_plant / t - decay * h_plant)
            fac[r - 1] = fac[r] = np.sqrt((1.0 + rf) / (1.0 - rf))
    return fac


def model_error_covariance(x, thrust, c, a, b, h_plant: float, h: float, own_rk4: bool,
                           linear: bool, fac: np.ndarray, n: int) -> np.ndarray:
    """Q_model (n x n, zero beyond the 12 vehicle states) of a predict over ``h`` from
    the estimate ``x`` (>= 12 entries) with the believed model's kernel constants ``c``
    and linear model ``a``, ``b`` (12 x 12, 12 x 5): :func:`model_error_vector` and
    :func:`add_model_error`, for the filters that run in Python (the ``kf``/``ekf``/``ukf``
    reference, :func:`model_error_noise`, and the ``complementary``)."""
    work = np.zeros((4, N_STATE))
    steps = model_error_vector(
        np.ascontiguousarray(x[:N_STATE], dtype=np.float64),
        np.asarray(thrust, dtype=np.float64), c, np.ascontiguousarray(a[list(_RATE_ROWS)]),
        np.ascontiguousarray(b[list(_RATE_ROWS)]), h_plant, h, own_rk4, linear, fac, work,
        np.zeros((N_STATE, N_STATE)), np.zeros((N_STATE, N_THRUST)), np.zeros((4, 3, 3)))
    Q = np.zeros((n, n))
    add_model_error(Q, work[3], steps)
    return Q


def model_error_noise(est, h: float, thrust) -> np.ndarray | None:
    """The Python reference's Q_model of a predict over ``h`` (an n x n array), or None
    when the setting ``plant_step_s`` is 0 (``est`` a
    :class:`~kambara_env.fusion.estimation.StateEstimator`; its prior estimate)."""
    hp = est.settings.plant_step_s
    if hp == 0.0:
        return None
    m = est._model
    return model_error_covariance(
        est.filter.x, thrust, est._c, m.a, m.b, hp, h, est.kind != "kf",
        est.kind == "kf" and est.settings.linear_error == "on",
        coherence_factors(m.a, hp, est.settings.model_error_time_s), est.n)
