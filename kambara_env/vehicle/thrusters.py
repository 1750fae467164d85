"""Kambara's five thrusters: normalised command in [-1, 1]^5 -> thrust in newtons.

The chain, per thruster i::

    command c -> clip to [-1, 1] (counted) -> deadband -> target thrust
    (forward_max[i] or reverse_max[i] times the rescaled command) -> failure
    (dead / stuck / scaled) -> saturation -> first-order lag  tau T' = T_target - T

The lag is integrated exactly over a step h with the target held:
T <- T_target + (T - T_target) exp(-h / tau). An instantaneous thrust step
destabilises integration in peer simulators; the lag gives the plant a continuous
input. Limits, deadband and time constants default to :class:`VehicleParams`'.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from kambara_env._config import is_integer, is_real
from kambara_env.vehicle.dynamics import N_THRUST, THRUSTER_NAMES
from kambara_env.vehicle.params import VehicleParams

FAILURE_MODES = ("ok", "dead", "stuck", "scaled")
TIME_TOL = 1e-9
"""Tolerance [s] of the failure window against the step's start time (a sum of control
periods, so 5.0 s may arrive as 4.999999999999998)."""


@numba.njit(cache=True)
def thrust_target_kernel(command, t, forward_max, reverse_max, deadband, scale, stuck,
                         stuck_value, fail_on, fail_off, out):
    """Write each thruster's target thrust [N] at time ``t`` [s] into ``out``; return
    how many of the five commands were outside [-1, 1] (and clipped). Thruster i's failure
    (``scale``, ``stuck``) acts while ``fail_on[i] <= t < fail_off[i]`` (to ``TIME_TOL``)."""
    n_clipped = 0
    for i in range(command.shape[0]):
        c = command[i]
        if c > 1.0:
            c = 1.0
            n_clipped += 1
        elif c < -1.0:
            c = -1.0
            n_clipped += 1
        mag = abs(c)
        if mag <= deadband[i]:
            f = 0.0
        else:
            frac = (mag - deadband[i]) / (1.0 - deadband[i])
            f = frac * forward_max[i] if c > 0 else -frac * reverse_max[i]
        if fail_on[i] <= t + TIME_TOL < fail_off[i]:
            f *= scale[i]
            if stuck[i]:
                f = stuck_value[i]
        if f > forward_max[i]:
            f = forward_max[i]
        elif f < -reverse_max[i]:
            f = -reverse_max[i]
        out[i] = f
    return n_clipped


@numba.njit(cache=True)
def thrust_lag_kernel(thrust, target, decay):
    """thrust <- target + (thrust - target) * decay, in place; decay = exp(-h / tau)."""
    for i in range(thrust.shape[0]):
        thrust[i] = target[i] + (thrust[i] - target[i]) * decay[i]


class Thrusters:
    """Command-to-thrust model with per-thruster limits, deadband, lag and failures.

    Parameters
    ----------
    params
        Source of the default limits (``thrust_forward_max``, ``thrust_reverse_max``
        [N]), ``thruster_deadband`` (fraction) and ``thruster_time_constant`` [s].

    Attributes
    ----------
    thrust : ndarray, shape (5,)
        The thrust the thrusters deliver now [N].
    n_clipped : int
        Command entries outside [-1, 1] seen since :meth:`reset`.
    """

    def __init__(self, params: VehicleParams | None = None):
        params = params or VehicleParams.thesis()
        self.forward_max = np.array(params.thrust_forward_max, dtype=np.float64)
        self.reverse_max = np.array(params.thrust_reverse_max, dtype=np.float64)
        self.deadband = np.array(params.thruster_deadband, dtype=np.float64)
        self.time_constant = np.array(params.thruster_time_constant, dtype=np.float64)
        self.scale = np.ones(N_THRUST)
        self.stuck = np.zeros(N_THRUST, dtype=np.bool_)
        self.stuck_value = np.zeros(N_THRUST)
        self.fail_on = np.zeros(N_THRUST)
        self.fail_off = np.full(N_THRUST, np.inf)
        self.thrust = np.zeros(N_THRUST)
        self.target = np.zeros(N_THRUST)
        self.n_clipped = 0
        self._decay_cache: tuple[float, np.ndarray] | None = None

    # ---- failures -----------------------------------------------------------------
    def set_failure(self, thruster: int, mode: str, value: float | None = None,
                    onset_s: float = 0.0, duration_s: float | None = None) -> None:
        """Inject a failure on thruster index ``thruster`` (0 = T1 ... 4 = T5).

        ``mode`` is ``"dead"`` (no thrust), ``"stuck"`` (delivers ``value`` newtons
        whatever the command), ``"scaled"`` (thrust times ``value``, e.g. 0.5 for a
        fouled propeller) or ``"ok"`` (clears the failure). The failure acts on the
        control steps that start in [``onset_s``, ``onset_s + duration_s``) (``duration_s``
        None: to the end); the thruster is healthy outside.
        """
        if not (is_integer(thruster) and 0 <= thruster < N_THRUST):
            raise ValueError(f"thruster = {thruster!r}; expected an index 0..4 "
                             f"({', '.join(THRUSTER_NAMES)})")
        if not isinstance(mode, str) or mode not in FAILURE_MODES:
            raise ValueError(f"failure mode = {mode!r}; expected one of {FAILURE_MODES}")
        needs_value = mode in ("stuck", "scaled")
        if needs_value and not (is_real(value) and math.isfinite(value)):
            raise ValueError(f"failure mode {mode!r} on {THRUSTER_NAMES[thruster]} needs a "
                             f"finite value (a number), got value = {value!r}")
        if not needs_value and value is not None:
            raise ValueError(f"failure mode {mode!r} on {THRUSTER_NAMES[thruster]}: value = "
                             f"{value!r}; this mode takes no value")
        if mode == "scaled" and value < 0:
            raise ValueError(f"scaled failure on {THRUSTER_NAMES[thruster]}: value = {value!r}; "
                             "expected a factor >= 0")
        name = THRUSTER_NAMES[thruster]
        if not (is_real(onset_s) and 0.0 <= onset_s < math.inf):
            raise ValueError(f"failure on {name}: onset_s = {onset_s!r}; expected a time "
                             ">= 0 s")
        if duration_s is not None and not (is_real(duration_s) and 0.0 < duration_s < math.inf):
            raise ValueError(f"failure on {name}: duration_s = {duration_s!r}; expected a "
                             "positive finite time in s, or null (to the end)")
        self.fail_on[thruster] = onset_s
        self.fail_off[thruster] = math.inf if duration_s is None else onset_s + duration_s
        self.stuck[thruster] = mode == "stuck"
        self.stuck_value[thruster] = value if mode == "stuck" else 0.0
        self.scale[thruster] = 0.0 if mode == "dead" else (value if mode == "scaled" else 1.0)

    def clear_failures(self) -> None:
        """Every thruster back to healthy."""
        self.scale[:] = 1.0
        self.stuck[:] = False
        self.stuck_value[:] = 0.0
        self.fail_on[:] = 0.0
        self.fail_off[:] = np.inf

    # ---- dynamics -----------------------------------------------------------------
    def reset(self, thrust=None) -> None:
        """Zero the counters and set the delivered thrust (default 0 N)."""
        self.thrust[:] = 0.0 if thrust is None else check_command(thrust, "thrust")
        self.target[:] = self.thrust
        self.n_clipped = 0

    def set_command(self, command, t: float = 0.0) -> np.ndarray:
        """Compute and store the target thrust for ``command`` at time ``t`` [s] (the
        failure windows); returns the target [N].

        Raises ``ValueError`` on a wrong shape or non-finite entry (out-of-range finite
        entries are clipped and counted in :attr:`n_clipped`).
        """
        self.set_checked_command(check_command(command, "command"), t)
        return self.target

    def set_checked_command(self, cmd: np.ndarray, t: float = 0.0) -> int:
        """:meth:`set_command` for a ``cmd`` already through :func:`check_command` (float64,
        shape (5,), finite); returns how many of its entries were clipped."""
        n = thrust_target_kernel(cmd, t, self.forward_max, self.reverse_max, self.deadband,
                                 self.scale, self.stuck, self.stuck_value, self.fail_on,
                                 self.fail_off, self.target)
        self.n_clipped += n
        return n

    def decay(self, h: float) -> np.ndarray:
        """exp(-h / tau) per thruster, cached for the last h (the env's substep)."""
        if self._decay_cache is None or self._decay_cache[0] != h:
            self._decay_cache = (h, np.exp(-h / self.time_constant))
        return self._decay_cache[1]

    def advance(self, h: float) -> np.ndarray:
        """Let the delivered thrust approach the target for ``h`` seconds; returns it."""
        thrust_lag_kernel(self.thrust, self.target, self.decay(h))
        return self.thrust

    def step(self, command, dt: float, t: float = 0.0) -> np.ndarray:
        """``set_command`` at ``t`` then ``advance(dt)``; returns a copy of the delivered
        thrust."""
        self.set_command(command, t)
        return self.advance(dt).copy()


def check_command(command, name: str) -> np.ndarray:
    """Validate a 5-vector: shape (5,) and finite; ``ValueError`` names the entries."""
    arr = np.asarray(command)
    if arr.dtype != np.float64:
        if arr.dtype.kind not in "biuf":  # complex, strings, objects
            raise ValueError(f"{name} = {command!r}; expected {N_THRUST} real numbers, got "
                             f"dtype {arr.dtype}")
        arr = arr.astype(np.float64)
    if arr.shape != (N_THRUST,):
        raise ValueError(f"{name} has shape {arr.shape}, expected ({N_THRUST},) "
                         f"(one entry per thruster {', '.join(THRUSTER_NAMES)})")
    if math.isfinite(arr.dot(arr)):  # cheap: finite (an overflow to inf checks below)
        return arr
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        entries = ", ".join(f"{THRUSTER_NAMES[i]}={float(arr[i])!r}" for i in bad)
        raise ValueError(f"{name} has non-finite entries: {entries}")
    return arr
