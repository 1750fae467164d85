"""Mid-episode target changes: the ``target_schedule`` (env kwarg or reset option) and
:meth:`KambaraEnv.set_target <kambara_env.envs.env.KambaraEnv.set_target>`.

A schedule is a list of entries ``{time_s, <field>: value, ...}`` in increasing
``time_s``; a field left out keeps its value. The fields of each task (SI, degrees only
in the ``*_deg`` names):

* ``StationKeeping``: ``x_m``, ``y_m``, ``depth_m``, ``heading_deg``;
* ``DepthHeading``: ``depth_m``, ``heading_deg``;
* ``Waypoint`` takes none (its target is the waypoint list of the reset option
  ``target``).

An entry with ``time_s = T`` takes effect at the end of the control step that ends at T
(to :data:`~kambara_env.vehicle.thrusters.TIME_TOL`): that step's reward and the
observation after it use the new target, so a controller acts on it from the step that
starts at T, the step a thruster failure with ``onset_s = T`` first acts on. Entries
with ``time_s = 0`` set the episode's initial target (after the reset option
``target``).

Both steps apply an entry with :func:`advance_schedule` on the task's four target
numbers in the compiled record's layout (``tpar``: StationKeeping x, y, z, heading;
DepthHeading depth, heading), so the compiled and the Python step change the target
at the same step to the same bits. A checked schedule is an (n, 5) array: ``time_s``,
then the four numbers, NaN where the entry keeps the value.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.angles import wrap_angle
from kambara_env._config import is_real
from kambara_env.vehicle.thrusters import TIME_TOL

MAX_CHANGES = 16
"""Entries a schedule may hold (the compiled record has room for this many)."""
FIELDS = {"StationKeeping": ("x_m", "y_m", "depth_m", "heading_deg"),
          "DepthHeading": ("depth_m", "heading_deg")}
"""The target fields of each task, in the order of its ``tpar`` columns."""
WIDTH = 5
"""Columns of a checked schedule: time, then the four target numbers."""
MAX_POSITION_M = 1e3
"""|x_m|, |y_m|, ``depth_m`` bound (the reset option ``target``'s)."""
MAX_HEADING_DEG = 360.0


@numba.njit(cache=True)
def advance_schedule(schedule, n, index, t, tpar):
    """Apply the entries ``index`` .. of ``schedule`` (n, 5) due by time ``t`` [s] to the
    target numbers ``tpar`` (NaN columns keep their value); return the next index."""
    while index < n and schedule[index, 0] <= t + TIME_TOL:
        for j in range(WIDTH - 1):
            value = schedule[index, 1 + j]
            if not math.isnan(value):
                tpar[j] = value
        index += 1
    return index


def _fields(task: str, source: str) -> tuple[str, ...]:
    if task not in FIELDS:
        raise ValueError(f"{source}: task {task!r} takes no target change (its target is "
                         "the waypoint list of the reset option 'target'); expected task "
                         f"one of {sorted(FIELDS)}")
    return FIELDS[task]


def target_row(entry, task: str, source: str, timed: bool = True) -> np.ndarray:
    """One entry checked: the (5,) row (time, then the task's numbers in SI, NaN for the
    fields it leaves out). ``timed`` False: no ``time_s`` (``set_target``; time NaN)."""
    fields = _fields(task, source)
    keys = (("time_s",) if timed else ()) + fields
    if not isinstance(entry, dict) or not entry:
        raise ValueError(f"{source}: entry {entry!r}; expected a mapping of "
                         f"{list(keys)}")
    bad = sorted(set(entry) - set(keys), key=str)
    if bad:
        raise ValueError(f"{source}: entry {entry!r} has unknown key(s) {bad}; valid for "
                         f"{task}: {list(keys)}")
    if timed and "time_s" not in entry:
        raise ValueError(f"{source}: entry {entry!r} has no 'time_s'; expected the time [s] "
                         "the change takes effect")
    if len(set(entry) & set(fields)) == 0:
        raise ValueError(f"{source}: entry {entry!r} changes nothing; expected at least one "
                         f"of {list(fields)}")
    row = np.full(WIDTH, np.nan)
    for key, value in entry.items():
        if not (is_real(value) and math.isfinite(value)):
            raise ValueError(f"{source}: '{key}' = {value!r}; expected a finite number")
        value = float(value)
        if key == "time_s":
            if value < 0.0:
                raise ValueError(f"{source}: 'time_s' = {value!r}; expected a time >= 0 s")
            row[0] = value
            continue
        if key == "heading_deg":
            if abs(value) > MAX_HEADING_DEG:
                raise ValueError(f"{source}: 'heading_deg' = {value!r}; expected |heading| "
                                 f"<= {MAX_HEADING_DEG:g} deg")
            value = float(wrap_angle(math.radians(value)))
        elif key == "depth_m" and not 0.0 <= value <= MAX_POSITION_M:
            raise ValueError(f"{source}: 'depth_m' = {value!r}; expected a depth in "
                             f"[0, {MAX_POSITION_M:g}] m")
        elif abs(value) > MAX_POSITION_M:
            raise ValueError(f"{source}: '{key}' = {value!r}; expected |{key}| <= "
                             f"{MAX_POSITION_M:g} m")
        row[1 + _COLUMN[task][key]] = value
    return row


_COLUMN = {"StationKeeping": {"x_m": 0, "y_m": 1, "depth_m": 2, "heading_deg": 3},
           "DepthHeading": {"depth_m": 0, "heading_deg": 1}}
"""Each field's ``tpar`` column."""


def check_schedule(value, task: str, source: str) -> np.ndarray:
    """A ``target_schedule`` checked: the (n, 5) array of the module docstring (n = 0
    for None or an empty list)."""
    if value is None or (isinstance(value, (list, tuple)) and not value):
        return np.zeros((0, WIDTH))
    name = f"{source}: 'target_schedule'"
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name} = {value!r}; expected a list of entries "
                         "{time_s, <target field>: value}")
    if len(value) > MAX_CHANGES:
        raise ValueError(f"{name} has {len(value)} entries; expected at most {MAX_CHANGES}")
    rows = np.array([target_row(e, task, f"{name} entry {k}") for k, e in enumerate(value)])
    times = rows[:, 0]
    if np.any(np.diff(times) <= 0.0):
        raise ValueError(f"{name}: time_s = {times.tolist()}; expected strictly increasing "
                         "times")
    return rows


__all__ = ["FIELDS", "MAX_CHANGES", "WIDTH", "advance_schedule", "check_schedule",
           "target_row"]
