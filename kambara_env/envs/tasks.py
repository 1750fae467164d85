"""The three tasks: what the vehicle is asked to do, how it is scored, when it ends.

A task owns the target, the starting state, the reward and the success tolerance. All
of it is judged on the *true* state: evaluation always scores on truth, whatever the
controller observes. Every draw comes from the Generator passed in (the env's
``np_random``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from estimators.angles import wrap_angle
from kambara_env.envs.target_schedule import WIDTH, advance_schedule
from kambara_env.vehicle.dynamics import DPHI, DPSI, DTHETA, N_STATE, PHI, PSI, THETA, X, Y, Z

SK_TOL_PSI = math.radians(10.0)
DH_TOL_PSI = math.radians(5.0)
WAYPOINT_RADIUS = 0.5


# ---- the scores, compiled: the Python tasks below and the env's step kernel call these --
@numba.njit(cache=True)
def action_cost(command):
    """0.02 mean(a^2) of the command clipped into [-1, 1] (the applied command)."""
    total = 0.0
    for j in range(command.shape[0]):
        c = min(max(command[j], -1.0), 1.0)
        total += c * c
    return 0.02 * (total / command.shape[0])


@numba.njit(cache=True)
def distance_to(s, point):
    """|(x, y, z) - point| [m] of the state ``s``."""
    ex, ey, ez = s[X] - point[0], s[Y] - point[1], s[Z] - point[2]
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@numba.njit(cache=True)
def station_keeping_score(s, position, heading, cost):
    """(reward, within tolerance) of :class:`StationKeeping`."""
    d = distance_to(s, position)
    e_psi = wrap_angle(heading - s[PSI])
    r = 0.6 * math.exp(-((d / 0.5) ** 2)) + 0.4 * math.exp(-((e_psi / 0.35) ** 2)) - cost
    return r, d < 0.25 and abs(e_psi) < SK_TOL_PSI


@numba.njit(cache=True)
def depth_heading_score(s, depth, heading, cost):
    """(reward, within tolerance) of :class:`DepthHeading`."""
    e_z = depth - s[Z]
    e_psi = wrap_angle(heading - s[PSI])
    rates = s[DPHI] ** 2 + s[DTHETA] ** 2 + s[DPSI] ** 2
    r = (0.6 * math.exp(-((e_z / 0.3) ** 2)) + 0.4 * math.exp(-((e_psi / 0.35) ** 2))
         - 0.01 * rates - cost)
    return r, abs(e_z) < 0.1 and abs(e_psi) < DH_TOL_PSI


@numba.njit(cache=True)
def waypoint_score(s, waypoints, index, last_distance, cost):
    """One step of :class:`Waypoint`: (reward, new index, distance to the (new) current
    waypoint, success, within tolerance). ``last_distance`` NaN: the first step (the
    progress is counted from the present distance)."""
    d = distance_to(s, waypoints[index])
    if math.isnan(last_distance):
        last_distance = d
    r = (last_distance - d) - cost
    done = False
    if d < WAYPOINT_RADIUS:
        r += 5.0
        index += 1
        if index >= waypoints.shape[0]:
            index = waypoints.shape[0] - 1
            done = True
        d = distance_to(s, waypoints[index])
    return r, index, d, done, d < WAYPOINT_RADIUS


@numba.njit(cache=True)
def out_of_bounds(s, max_depth, attitude_limit):
    """The episode's failure end: above the surface, below ``max_depth`` [m], or roll or
    pitch past ``attitude_limit`` [rad]."""
    return (s[Z] < 0.0 or s[Z] > max_depth or abs(s[PHI]) > attitude_limit
            or abs(s[THETA]) > attitude_limit)


@dataclass
class Reference:
    """What the controller should track now: a position and a heading in the ground frame.

    ``horizontal`` False means the task does not care about x and y (depth and heading
    hold); the observation then carries zero horizontal error.
    """

    position: np.ndarray
    heading: float
    horizontal: bool = True


class Task:
    """Base class. Subclasses set ``name``, ``max_episode_steps`` and the methods."""

    name = "task"
    max_episode_steps = 600

    def __init__(self, initial_position_m: float = 0.5, initial_heading_deg: float = 30.0):
        self.initial_position_m = float(initial_position_m)
        self.initial_heading = math.radians(initial_heading_deg)
        self.done_success = False
        self.schedule = np.zeros((0, WIDTH))  # target changes (envs.target_schedule)
        self.schedule_index = 0

    # ---- target changes (kambara_env.envs.target_schedule) -------------------------
    def target_params(self) -> np.ndarray:
        """The target as the compiled record's four numbers (``tpar``)."""
        raise ValueError(f"{self.name}: its target cannot change during an episode")

    def set_target_params(self, tpar: np.ndarray) -> None:
        """Set the target from the four numbers of :meth:`target_params`."""
        raise ValueError(f"{self.name}: its target cannot change during an episode")

    def start_schedule(self, schedule: np.ndarray) -> None:
        """The episode's checked schedule (after :meth:`reset`); applies its entries at
        time 0."""
        self.schedule, self.schedule_index = schedule, 0
        self.advance_schedule(0.0)

    def advance_schedule(self, t: float) -> None:
        """Apply the schedule's entries due by time ``t`` [s] (the end of a step)."""
        if self.schedule_index < len(self.schedule):
            tpar = self.target_params()
            self.schedule_index = advance_schedule(self.schedule, len(self.schedule),
                                                   self.schedule_index, t, tpar)
            self.set_target_params(tpar)

    def change_target(self, row: np.ndarray) -> None:
        """Apply one checked entry (``target_schedule.target_row``) now."""
        tpar, now = self.target_params(), row.copy()[None, :]
        now[0, 0] = 0.0  # (due at any time)
        advance_schedule(now, 1, 0, math.inf, tpar)
        self.set_target_params(tpar)

    # ---- episode -------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, target=None) -> None:
        """Draw (or pin, with ``target``) the episode's target."""
        raise NotImplementedError

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def reference(self) -> Reference:
        raise NotImplementedError

    def update(self, true_state: np.ndarray) -> None:
        """Advance internal progress (waypoints) from the true state."""

    def reward(self, true_state: np.ndarray, action: np.ndarray) -> float:
        raise NotImplementedError

    def within_tolerance(self, true_state: np.ndarray) -> bool:
        raise NotImplementedError

    def target_vector(self) -> np.ndarray:
        """The current reference as [x, y, z, sin(psi), cos(psi)] (for the sensors view)."""
        ref = self.reference()
        return np.array([*ref.position, math.sin(ref.heading), math.cos(ref.heading)])

    @staticmethod
    def _action_cost(action: np.ndarray) -> float:
        return action_cost(np.asarray(action, dtype=np.float64))


def _pose_target(target, source: str) -> tuple[np.ndarray, float]:
    arr = np.asarray(target, dtype=np.float64)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{source}: target = {target!r}; expected 4 finite numbers "
                         "[x_m, y_m, z_m, heading_rad]")
    return arr[:3].copy(), float(arr[3])


class StationKeeping(Task):
    """Hold a pose (x, y, z, heading) from a nearby start.

    Reward: 0.6 exp(-(d / 0.5 m)^2) + 0.4 exp(-(e_psi / 0.35 rad)^2) - 0.02 mean(a^2), with
    d the true distance to the target position and e_psi the heading error. Tolerance:
    d < 0.25 m and |e_psi| < 10 deg.
    """

    name = "StationKeeping"
    max_episode_steps = 600

    def reset(self, rng, target=None):
        if target is None:
            self.position = np.array([0.0, 0.0, rng.uniform(1.0, 2.0)])
            self.heading = rng.uniform(-math.pi, math.pi)
        else:
            self.position, self.heading = _pose_target(target, "StationKeeping")

    def initial_state(self, rng):
        s = np.zeros(N_STATE)
        r = self.initial_position_m
        s[X], s[Y] = self.position[:2] + rng.uniform(-r, r, size=2)
        s[Z] = self.position[2] + rng.uniform(-0.6 * r, 0.6 * r)
        s[PSI] = wrap_angle(self.heading + rng.uniform(-self.initial_heading, self.initial_heading))
        return s

    def reference(self):
        return Reference(self.position, self.heading, True)

    def target_params(self):
        return np.array([*self.position, self.heading])

    def set_target_params(self, tpar):
        self.position, self.heading = np.array(tpar[:3], dtype=np.float64), float(tpar[3])

    def reward(self, s, action):
        return station_keeping_score(s, self.position, self.heading,
                                     self._action_cost(action))[0]

    def within_tolerance(self, s):
        return station_keeping_score(s, self.position, self.heading, 0.0)[1]


class DepthHeading(Task):
    """Reach and hold a commanded depth and heading; x and y are free.

    Reward: 0.6 exp(-(e_z / 0.3 m)^2) + 0.4 exp(-(e_psi / 0.35 rad)^2) - 0.01 |w|^2
    - 0.02 mean(a^2), with w the angular rates (damping). Tolerance: |e_z| < 0.1 m and
    |e_psi| < 5 deg.
    """

    name = "DepthHeading"
    max_episode_steps = 600

    def reset(self, rng, target=None):
        if target is None:
            self.depth = rng.uniform(0.5, 2.5)
            self.heading = rng.uniform(-math.pi, math.pi)
        else:
            arr = np.asarray(target, dtype=np.float64)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"DepthHeading: target = {target!r}; expected 2 finite "
                                 "numbers [depth_m, heading_rad]")
            self.depth, self.heading = float(arr[0]), float(arr[1])
        self._xy = np.zeros(2)

    def initial_state(self, rng):
        s = np.zeros(N_STATE)
        s[Z] = rng.uniform(0.5, 2.5)
        s[PSI] = rng.uniform(-math.pi, math.pi)
        return s

    def update(self, true_state):
        # The reference follows the vehicle horizontally: only depth and heading count.
        self._xy = true_state[X:Y + 1:2].copy()

    def reference(self):
        return Reference(np.array([self._xy[0], self._xy[1], self.depth]), self.heading, False)

    def target_params(self):
        return np.array([self.depth, self.heading, *self._xy])

    def set_target_params(self, tpar):
        self.depth, self.heading = float(tpar[0]), float(tpar[1])

    def reward(self, s, action):
        return depth_heading_score(s, self.depth, self.heading, self._action_cost(action))[0]

    def within_tolerance(self, s):
        return depth_heading_score(s, self.depth, self.heading, 0.0)[1]


class Waypoint(Task):
    """Visit a sequence of 3-D waypoints in order; heading is free (the reference heading
    points at the next waypoint).

    Reward: the true progress towards the current waypoint [m] per step, +5 on reaching
    it (within ``radius`` = 0.5 m), - 0.02 mean(a^2). The episode terminates with success
    when the last waypoint is reached. Tolerance: within ``radius`` of the current one.
    """

    name = "Waypoint"
    max_episode_steps = 1800
    radius = WAYPOINT_RADIUS
    n_waypoints = 3

    def reset(self, rng, target=None):
        if target is None:
            xy = rng.uniform(-5.0, 5.0, size=(self.n_waypoints, 2))
            z = rng.uniform(0.5, 2.5, size=(self.n_waypoints, 1))
            self.waypoints = np.hstack([xy, z])
        else:
            arr = np.asarray(target, dtype=np.float64)
            if (arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] != 3
                    or not np.all(np.isfinite(arr))):
                raise ValueError(f"Waypoint: target has shape {arr.shape}; expected (n, 3) "
                                 "finite waypoints [x_m, y_m, z_m] with n >= 1")
            self.waypoints = arr.copy()
        self.index = 0
        self.done_success = False
        self._last_distance = None
        self._pos = np.zeros(3)

    def initial_state(self, rng):
        s = np.zeros(N_STATE)
        s[Z] = 1.5
        s[PSI] = rng.uniform(-math.pi, math.pi)
        return s

    def _distance(self, s):
        return distance_to(s, self.waypoints[self.index])

    def update(self, true_state):
        self._pos = true_state[X:Z + 1:2].copy()
        if self._last_distance is None:
            self._last_distance = self._distance(true_state)

    def reference(self):
        wp = self.waypoints[min(self.index, len(self.waypoints) - 1)]
        delta = wp - self._pos
        return Reference(wp, math.atan2(delta[1], delta[0]), True)

    def reward(self, s, action):
        last = math.nan if self._last_distance is None else self._last_distance
        r, self.index, self._last_distance, done, _ = waypoint_score(
            s, self.waypoints, self.index, last, self._action_cost(action))
        self.done_success = self.done_success or done
        return r

    def within_tolerance(self, s):
        return self._distance(s) < self.radius


TASKS = {cls.name: cls for cls in (StationKeeping, DepthHeading, Waypoint)}


def make_task(name: str, **kwargs) -> Task:
    if name not in TASKS:
        raise ValueError(f"task = {name!r}; expected one of {sorted(TASKS)}")
    return TASKS[name](**kwargs)
