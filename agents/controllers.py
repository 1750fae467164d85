"""Classical controllers on the task-relative observation (PID, LQR/LQG, random, zero).

Every controller, classical or learned, has the same two methods:

* ``reset(seed=None)``: start an episode (integrators, guidance mode, random stream);
* ``act(obs, info) -> action``: a 5-vector of thruster commands in [-1, 1].

They read only the 14-entry task-relative observation of :mod:`kambara_env.envs.observation`
(the first 14 entries, so ``filtered_uncertainty`` works too), which is the same layout
for the true state and for the estimate: one controller runs on ``truth`` and on
``filtered`` alike. LQG is the LQR acting on the estimator's state: on the ``filtered``
source its observation *is* the estimate (the separation principle); on ``truth`` the
same gain sees the true state, i.e. it is the LQR with full information.

Forces and moments go through one allocation (:func:`allocate`), which inverts the
thesis' thruster geometry, gives attitude moments priority over forces when thrusters
saturate, and converts newtons into commands (inverting the deadband).
"""

from __future__ import annotations

import math

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.vehicle.linear import discretize, linear_model
from kambara_env.vehicle.params import VehicleParams

N_ACTION = 5
# indices into the task-relative observation
EX, EY, EZ, U, V, W, PHI, THETA, SIN_E, COS_E, DPHI, DTHETA, DPSI, DEPTH = range(14)


def allocation_matrix(p: VehicleParams) -> np.ndarray:
    """Wrench [Fx, F_up, M_roll, M_pitch, M_yaw] = A @ [T1..T5] (thesis section 2.1.4)."""
    return np.array([
        [1.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 1.0, 1.0],
        [0.0, 0.0, p.l1, -p.l1, 0.0],
        [-p.l5, -p.l5, p.l3, p.l3, -p.l4],
        [p.l2, -p.l2, 0.0, 0.0, 0.0],
    ])


class Allocator:
    """Wrench -> thruster commands, with saturation priorities.

    Moments (roll, pitch, yaw) are allocated first and scaled down as a group if they
    alone exceed the limits; the forces (surge, heave) are then added with the largest
    common factor in [0, 1] that keeps every thruster inside its limits.
    """

    def __init__(self, params: VehicleParams):
        self.a = allocation_matrix(params)
        self.inv = np.linalg.inv(self.a)
        self.fwd = np.asarray(params.thrust_forward_max, dtype=np.float64)
        self.rev = np.asarray(params.thrust_reverse_max, dtype=np.float64)
        self.db = np.asarray(params.thruster_deadband, dtype=np.float64)

    def _fit(self, base: np.ndarray, extra: np.ndarray) -> float:
        """Largest s in [0, 1] with -rev <= base + s extra <= fwd."""
        s = 1.0
        for b, e, hi, lo in zip(base, extra, self.fwd, -self.rev):
            if e > 1e-12:
                s = min(s, (hi - b) / e)
            elif e < -1e-12:
                s = min(s, (lo - b) / e)
        return max(0.0, s)

    def thrusts(self, wrench: np.ndarray) -> np.ndarray:
        w = np.asarray(wrench, dtype=np.float64)
        moments = self.inv @ np.array([0.0, 0.0, w[2], w[3], w[4]])
        forces = self.inv @ np.array([w[0], w[1], 0.0, 0.0, 0.0])
        moments = moments * self._fit(np.zeros(N_ACTION), moments)
        return moments + forces * self._fit(moments, forces)

    def commands(self, thrust: np.ndarray) -> np.ndarray:
        """Invert the thruster map (deadband, forward/reverse limits) into [-1, 1]."""
        t = np.asarray(thrust, dtype=np.float64)
        frac = np.where(t >= 0.0, t / self.fwd, t / self.rev)
        mag = np.abs(frac)
        cmd = np.where(mag > 1e-9, np.sign(frac) * (self.db + (1.0 - self.db) * mag), 0.0)
        return np.clip(cmd, -1.0, 1.0).astype(np.float32)

    def __call__(self, wrench: np.ndarray) -> np.ndarray:
        return self.commands(self.thrusts(wrench))


def heading_error(obs) -> float:
    return math.atan2(float(obs[SIN_E]), float(obs[COS_E]))


class Guidance:
    """Horizontal guidance for the underactuated vehicle (no sway thruster).

    A horizontal PD "force" in body axes, f = (e_x, e_y) - ``damping_s`` (u, v) [m], says
    where the vehicle should push; only surge is actuated, so far from the target
    (distance > ``approach_m``) the heading command turns the bow (or the stern,
    whichever is closer) along f and surge follows f_x scaled by cos^2 of the pointing
    error. Inside ``capture_m`` the task's heading is held and surge closes on e_x.
    Hysteresis between the two radii. Returns (surge error [m], heading error [rad]).
    """

    def __init__(self, approach_m: float = 0.3, capture_m: float = 0.1,
                 damping_s: float = 3.0):
        self.approach_m, self.capture_m, self.damping_s = approach_m, capture_m, damping_s
        self.approaching = False

    def reset(self) -> None:
        self.approaching = False

    def __call__(self, obs) -> tuple[float, float]:
        ex, ey = float(obs[EX]), float(obs[EY])
        dist = math.hypot(ex, ey)
        if dist > self.approach_m:
            self.approaching = True
        elif dist < self.capture_m:
            self.approaching = False
        if not self.approaching:
            return ex, heading_error(obs)
        fx = ex - self.damping_s * float(obs[U])
        fy = ey - self.damping_s * float(obs[V])
        bearing = math.atan2(fy, fx)          # where to push, body frame
        if abs(bearing) > math.pi / 2:        # back up instead of turning round
            bearing = wrap_angle(bearing - math.pi)
        return fx * math.cos(bearing) ** 2, bearing


class Controller:
    """The interface shared by every controller (classical and learned)."""

    name = "controller"

    def reset(self, seed: int | None = None) -> None:
        """Start an episode."""

    def act(self, obs, info=None) -> np.ndarray:
        raise NotImplementedError


class ZeroController(Controller):
    """All thrusters off: the drift baseline."""

    name = "zero"

    def act(self, obs, info=None):
        return np.zeros(N_ACTION, np.float32)


class RandomController(Controller):
    """Uniform commands in [-1, 1]^5 from a Generator seeded by ``reset(seed)``."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self, seed=None):
        if seed is not None:
            self.rng = np.random.default_rng([int(seed), 0x5EED])

    def act(self, obs, info=None):
        return self.rng.uniform(-1.0, 1.0, N_ACTION).astype(np.float32)


class PIDAxis:
    """One PID loop on an error with a measured rate (derivative on the measurement),
    integrator clamped to +-``i_limit`` (in output units) and frozen while the output
    saturates in the direction of the error or the error is outside +-``i_zone``
    (conditional integration: anti-windup)."""

    def __init__(self, kp: float, ki: float, kd: float, i_limit: float, out_limit: float,
                 i_zone: float = math.inf):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.i_limit, self.out_limit, self.i_zone = i_limit, out_limit, i_zone
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def __call__(self, error: float, rate: float, dt: float) -> float:
        unsat = self.kp * error + self.ki * self.integral - self.kd * rate
        saturated = abs(unsat) >= self.out_limit and np.sign(unsat) == np.sign(error)
        if self.ki > 0.0 and not saturated and abs(error) < self.i_zone:
            self.integral += error * dt
            lim = self.i_limit / self.ki
            self.integral = min(max(self.integral, -lim), lim)
        out = self.kp * error + self.ki * self.integral - self.kd * rate
        return min(max(out, -self.out_limit), self.out_limit)


PID_DEFAULTS = {
    # [kp, ki, kd, i_limit, out_limit, i_zone]; units N (or N m) per m (rad), m s, m/s;
    # i_limit and out_limit in N (N m), i_zone in m (rad).
    # depth: M wn^2 with wn = 1 rad/s, zeta about 0.85 (M = 110 kg, mu_z = 10)
    "depth": [110.0, 8.0, 175.0, 10.0, 45.0, 0.3],
    # heading: Izz wn^2 with wn = 1.2 rad/s (Izz = 26.1 kg m^2, mu_psi = 10)
    "heading": [38.0, 1.0, 40.0, 2.0, 18.0, 0.15],
    # surge (station keeping only; otherwise velocity damping)
    "surge": [30.0, 0.0, 60.0, 0.0, 25.0],
    # roll/pitch: the restoring moment M g l6 = 162 N m/rad is the stiffness; add damping
    "roll": [0.0, 0.0, 40.0, 0.0, 8.0],
    "pitch": [20.0, 0.0, 40.0, 0.0, 10.0],
}


class PIDController(Controller):
    """Five PID loops (depth, heading, surge, roll and pitch damping) into one allocation.

    ``position`` True (station keeping, waypoints) closes the surge loop on the body-x
    target error through :class:`Guidance`; False (depth and heading hold) only damps
    the surge velocity.
    """

    name = "pid"

    def __init__(self, params: VehicleParams, dt: float, position: bool, gains=None):
        g = {**PID_DEFAULTS, **(gains or {})}
        self.loops = {k: PIDAxis(*map(float, g[k])) for k in PID_DEFAULTS}
        self.alloc = Allocator(params)
        self.dt = float(dt)
        self.position = bool(position)
        self.guidance = Guidance()

    def reset(self, seed=None):
        for loop in self.loops.values():
            loop.reset()
        self.guidance.reset()

    def act(self, obs, info=None):
        o = np.asarray(obs, dtype=np.float64)
        L, dt = self.loops, self.dt
        if self.position:
            was = self.guidance.approaching
            e_surge, e_psi = self.guidance(o)
            if self.guidance.approaching != was:   # new heading reference: drop the memory
                L["heading"].reset()
                L["surge"].reset()
        else:
            e_surge, e_psi = 0.0, heading_error(o)
        f_down = L["depth"](o[EZ], o[W], dt)
        wrench = np.array([
            L["surge"](e_surge, o[U], dt),
            -f_down,
            L["roll"](-o[PHI], o[DPHI], dt),
            L["pitch"](-o[THETA], o[DTHETA], dt),
            L["heading"](e_psi, o[DPSI], dt),
        ])
        return self.alloc(wrench)


LQR_DEFAULTS = {
    # diagonal weights (Bryson: 1 / acceptable^2) on [x, dx, z, dz, phi, dphi, theta,
    # dtheta, psi, dpsi] and on the thrusts [N^-2]
    "q": [2.0, 1.0, 40.0, 4.0, 10.0, 1.0, 10.0, 1.0, 20.0, 1.0],
    "r": [0.02, 0.02, 0.02, 0.02, 0.02],
}
_LQR_STATES = ("x", "dx", "z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
_MODEL_ROWS = (0, 1, 4, 5, 6, 7, 8, 9, 10, 11)   # thesis state order minus y, dy


def lqr_gain(params: VehicleParams, dt: float, q, r, position: bool) -> np.ndarray:
    """Discrete LQR gain on the ZOH-discretised thesis linear model (y, dy removed: no
    sway actuator makes them uncontrollable; x removed too when ``position`` is False,
    since only its rate then matters). Returns K with u = -K e, u in newtons."""
    import scipy.linalg

    a, b, c, d = linear_model(params)
    rows = [i for i, n in zip(_MODEL_ROWS, _LQR_STATES) if position or n != "x"]
    keep = [j for j, n in enumerate(_LQR_STATES) if position or n != "x"]
    a, b = a[np.ix_(rows, rows)], b[rows]
    ad, bd, _, _ = discretize(a, b, np.zeros((1, len(rows))), np.zeros((1, N_ACTION)), dt)
    qm = np.diag(np.asarray(q, dtype=np.float64)[keep])
    rm = np.diag(np.asarray(r, dtype=np.float64))
    p = scipy.linalg.solve_discrete_are(ad, bd, qm, rm)
    return np.linalg.solve(rm + bd.T @ p @ bd, bd.T @ p @ ad)


class LQRController(Controller):
    """LQR on the discretised linear model, in the heading-aligned frame.

    The error state comes from the observation: x - x_ref = -err_body_x (through
    :class:`Guidance` when holding position), dx = u, z - z_ref = -err_body_z, dz = w,
    the attitude and rates as they are, psi - psi_ref = -heading error. The gain's
    thrusts are turned into a wrench and re-allocated with saturation priorities.
    """

    name = "lqr"

    def __init__(self, params: VehicleParams, dt: float, position: bool, weights=None):
        w = {**LQR_DEFAULTS, **(weights or {})}
        self.position = bool(position)
        self.gain = lqr_gain(params, dt, w["q"], w["r"], self.position)
        self.alloc = Allocator(params)
        self.guidance = Guidance()

    def reset(self, seed=None):
        self.guidance.reset()

    def error_state(self, o: np.ndarray) -> np.ndarray:
        if self.position:
            e_surge, e_psi = self.guidance(o)
            head = [-e_surge, o[U]]
        else:
            e_psi = heading_error(o)
            head = [o[U]]
        return np.array(head + [-o[EZ], o[W], o[PHI], o[DPHI], o[THETA], o[DTHETA],
                                -e_psi, o[DPSI]])

    def act(self, obs, info=None):
        o = np.asarray(obs, dtype=np.float64)
        thrust = -self.gain @ self.error_state(o)
        return self.alloc(self.alloc.a @ thrust)


class LQGController(LQRController):
    """LQR gain acting on the estimator's state (use it with ``observation='filtered'``)."""

    name = "lqg"
