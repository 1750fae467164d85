"""One vehicle's record as named views, and the single env's compiled step on them.

:class:`BoundStep` is what :meth:`StepRows.rebind
<kambara_env.envs.step_buffers.StepRows.rebind>` gives every env (``env._views``): the
fields of its vehicle record (:func:`~kambara_env.envs.step_buffers.vehicle_dtype`) and of
its fusion state row that the Python side reads after a step, as views (array fields as
they are, scalar fields as 1-element views, read with ``.item()``), the command row, and
the arguments of :func:`~kambara_env.envs.step_kernel.step_serial` for this one vehicle.
The single env's step (:meth:`KambaraEnv._step_compiled
<kambara_env.envs.env.KambaraEnv._step_compiled>`) writes the checked command with
:meth:`BoundStep.set_command` and runs :meth:`BoundStep.run`.
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env.envs.step_kernel import step_serial
from kambara_env.vehicle.dynamics import N_THRUST
from kambara_env.vehicle.thrusters import check_command

RECORD_FIELDS = ("t", "state", "thrust_p", "code", "n_out", "reward", "terminated",
                 "within", "nis", "nis_dof", "obs", "est_x", "est_std", "est_err",
                 "counters", "tpar", "sidx", "widx", "wlast", "wpos", "wdone")
"""The vehicle record's fields a :class:`BoundStep` holds views of (same names)."""
_ONE = np.ones(1, np.bool_)
_SHAPE = (N_THRUST,)


def compiled_entry(dispatcher, args: tuple):
    """The compiled function of numba ``dispatcher`` for the types of ``args`` (loaded
    from numba's cache or compiled, as a call would): calling it skips the dispatcher's
    per-call typing of the arguments, which for structured (record) arrays goes through
    Python. Only valid for arguments of exactly these types."""
    return dispatcher.compile(tuple(dispatcher.typeof_pyval(a) for a in args))


class BoundStep:
    """Record ``i`` of ``rows`` (a :class:`~kambara_env.envs.step_buffers.StepRows`) as
    views, with ``health_state`` the vehicle's health row; the attributes named in
    :data:`RECORD_FIELDS`, plus ``fu_out``, ``fu_nis``, ``events`` (its fusion state's
    step counts, NIS and reset events) and ``cmd`` (the (1, 5) command of the step)."""

    def __init__(self, rows, i: int, health_state: np.ndarray):
        r, fs = rows.rec, rows.fstate
        for name in RECORD_FIELDS:
            setattr(self, name, r[name][i] if r.dtype[name].shape else r[name][i:i + 1])
        self.fu_out, self.fu_nis, self.events = fs["out"][i], fs["nis"][i], fs["events"][i]
        self.cmd = np.zeros((1, N_THRUST))
        self._cmd_row = self.cmd[0]
        self.args = (r[i:i + 1], rows.setup, rows.tables, fs[i:i + 1], rows.htables,
                     health_state, rows.hydro[i:i + 1], self.cmd, _ONE)
        self._kernel = None  # resolved on the first run

    def set_command(self, action) -> None:
        """Write ``action`` into ``cmd`` as float64, refusing what
        :func:`~kambara_env.vehicle.thrusters.check_command` refuses, with its errors (a
        real ndarray of shape (5,) is cast in place; anything else goes through it)."""
        row = self._cmd_row
        if type(action) is np.ndarray and action.shape == _SHAPE and action.dtype.kind in "biuf":
            row[:] = action
        else:
            row[:] = check_command(action, "action")
        if not math.isfinite(sum(row.tolist())):  # a NaN or inf entry, or an overflow
            check_command(action, "action")  # raises naming the entries (passes an overflow)

    def run(self) -> None:
        """:func:`~kambara_env.envs.step_kernel.step_serial` of this one vehicle."""
        kernel = self._kernel
        if kernel is None:
            kernel = self._kernel = compiled_entry(step_serial, self.args)
        kernel(*self.args)
