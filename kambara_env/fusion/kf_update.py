"""The ``kf`` kind's measurement update of one sample, in Python: the readable reference of
the compiled :func:`kambara_env.fusion.update_kernels.compensate` (equal to 1e-10)."""

from __future__ import annotations

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.fusion.linear_kf import add_lever_arm, skew
from kambara_env.sensors._kernels import P_R
from kambara_env.vehicle.dynamics import ANGLES, DDX_ROWS, N_STATE, N_THRUST, RATES
from kambara_env.vehicle.linear import rotation_and_partials


def model_specific_force(rot, H_a, x, gravity):
    """R_hat' (a_hat - g) without the thrust's share, a_hat = H_a x_hat (``H_a`` the
    accelerometer's rows of H on the 12 vehicle states): where the accelerometer's
    attitude coupling is linearised (``accel_coupling: model``).

    The thrust leaves the specific force in body axes whatever the attitude
    (R' R T_b / M = T_b / M), so it carries no attitude information; the linear model
    puts it in the ground frame as B(x_hat) u, and to first order the coupling of that
    share, dR/d(angle) T_b / M, cancels the thrust-direction error of a = B(x) u
    (:mod:`~kambara_env.fusion.process_noise`'s J). What is left reads the attitude:
    gravity and the friction's share of a_hat."""
    return rot.T @ (H_a @ x[:N_STATE] - gravity)


def kf_update(est, index, sensor, z, R, thrust) -> bool:
    """Bring the sample into the linear model's frame with the estimated attitude.

    A vector sensor reads a body-frame vector v_b; y = R(x_hat) v_b is the ground-frame
    quantity the linear model predicts. To first order in the attitude error e,
    y = R(x) v_b - M e with M[:, k] = dR/d(angle_k) v_b, so the update uses
    z' = y - M angles_hat and H' = H - M on the angle columns: the attitude error the
    compensation brings in (g times a milliradian is 1e-2 m/s^2) is then modelled.

    For the accelerometer, v_b in M is the model's specific force without the thrust
    (:func:`model_specific_force`), not the measured one: the measured one carries the
    true tilt, so its horizontal part is g times the tilt error, and M[:, psi] =
    e_z x (R_hat f) would read a tilt error as heading information (README,
    *Consistency*). The innovation at the estimate is the same either way.
    """
    x = est.filter.x
    typ = est._types[index]
    quantum = est._quantum[index]  # the interval model's channels (None: all white)
    H = np.zeros((sensor.dim, est.n))
    H[:, :N_STATE] = est._kf_H[index]
    bias_cols, channels = est.bias_states[index], est._bias_channels[index]
    H[channels, bias_cols] = 1.0
    D = None
    zk = np.array(z, dtype=np.float64) - sensor.filter_bias
    if typ in ("tcm2", "dgs3"):
        for j, idx in enumerate(ANGLES):
            zk[j] = x[idx] + wrap_angle(zk[j] - x[idx])
        return est.filter.update(zk, thrust, H=H, R=R, quantum=quantum)
    rot, *partials = rotation_and_partials(x[6], x[8], x[10])
    r = sensor.sp[P_R:P_R + 3]  # mount point in body axes
    if typ == "depth":  # z + (R r)_z: the port sits at r
        coupling = np.array([dr[2] @ r for dr in partials])
        H[0, list(ANGLES)] += coupling
        zk[0] += coupling @ x[list(ANGLES)] - rot[2] @ r
        return est.filter.update(zk, thrust, H=H, R=R, quantum=quantum)
    w = x[list(RATES)]
    a = 3 if typ == "motionpak" else 0
    model = est._model
    if typ in ("accelerometer", "motionpak"):
        # f = R^T (a - g) + alpha x r + w x (w x r) (section 2.2.4); alpha from the
        # filter's own model at the estimate.
        alpha = model.angular_acceleration(x[:N_STATE], thrust)
        body = zk[a:a + 3] - np.cross(alpha, r) - np.cross(w, np.cross(w, r))
        offset, sign = model.gravity, -1.0
        D = np.zeros((sensor.dim, N_THRUST))
        D[a:a + 3] = model.rotate_input(rot)[list(DDX_ROWS)]
        at = body if est.settings.accel_coupling == "measured" else model_specific_force(
            rot, H[a:a + 3, :N_STATE], x, model.gravity)
    elif typ == "dvl":
        body, offset, sign = zk - skew(w) @ r, 0.0, -1.0
        at = body
    else:  # usbl: z = p + R r, so y = z - R_hat r = p + M e with M = dR/d(angle) r
        body, offset, sign = r, None, 1.0
        at = body
    coupling = np.stack([dr @ at for dr in partials], axis=1)
    if offset is None:
        zk = zk - rot @ r
    else:
        zk[a:a + 3] = rot @ body + offset
        R = R.copy()
        R[a:a + 3, a:a + 3] = rot @ R[a:a + 3, a:a + 3] @ rot.T
    H[a:a + 3, list(ANGLES)] += sign * coupling
    zk[a:a + 3] += sign * coupling @ x[list(ANGLES)]
    if D is not None:  # accelerometer: alpha x r and w x (w x r) in H (add_lever_arm)
        add_lever_arm(rot, model.a[list(RATES)], r, x, H, zk, a)
    if offset is not None:
        # a body-frame drift reaches the compensated sample as R_hat b
        vec = [c for c in range(len(channels)) if a <= channels[c] < a + 3]
        for c in vec:
            H[a:a + 3, bias_cols[c]] = rot[:, channels[c] - a]
    if quantum is not None and offset is not None:  # rows a..a+2 read R_hat b
        quantum = (*quantum, (a, rot))
    return est.filter.update(zk, thrust, H=H, R=R, D=D, quantum=quantum)
