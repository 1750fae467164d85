"""A user's estimator in a file of its own, used by tests/test_estimator_protocol.py as
``"my_filter:MyFilter"`` (this folder on sys.path). It knows only the protocol.

``MyFilter``: an EKF on a constant-velocity model per degree of freedom that fuses the
sensors with an analytic-enough ``jacobian`` (depth, compass, USBL, DVL) through the
descriptions' own ``h``/``jacobian``/``R`` and ignores the rest (reported not accepted).
The other classes break the protocol on purpose.
"""

from __future__ import annotations

import numpy as np

from kambara_env.fusion.protocol import UpdateResult

FUSED = ("depth", "tcm2", "dgs3", "usbl", "dvl")


class MyFilter:
    def __init__(self, sensors, params, config):
        self.sensors = {d.name: d for d in sensors}
        self.q = float(config.get("q", 1e-3))
        self.params = params
        self.calls = []  # (what, ...) when config["record"] is true
        self.record = bool(config.get("record", False))
        self.u = np.zeros(5)
        self.x, self.P = np.zeros(12), np.eye(12)

    def reset(self, x0, P0):
        self.x, self.P = np.array(x0, float), np.array(P0, float)
        if self.record:
            self.calls.append(("reset", self.x.copy(), self.P.copy()))

    def predict(self, thrust, dt):
        self.u = np.array(thrust, float)
        if self.record:
            self.calls.append(("predict", self.u.copy(), dt))
        F = np.eye(12)
        Q = np.zeros((12, 12))
        for i in range(0, 12, 2):
            F[i, i + 1] = dt
            Q[i:i + 2, i:i + 2] = self.q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def update(self, sensor, z, t):
        if self.record:
            self.calls.append(("update", sensor, np.array(z), t))
        d = self.sensors[sensor]
        y = z - d.h(self.x, self.u)
        for j in d.angle_components:
            y[j] = (y[j] + np.pi) % (2 * np.pi) - np.pi
        if d.type not in FUSED:
            return UpdateResult(False, y, d.R, float("nan"))
        H = d.jacobian(self.x, self.u)
        S = H @ self.P @ H.T + d.R
        nis = float(y @ np.linalg.solve(S, y))
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        A = np.eye(12) - K @ H
        self.P = A @ self.P @ A.T + K @ d.R @ K.T
        return UpdateResult(True, y, S, nis)


class NoUpdate:
    """Lacks update()."""

    def __init__(self, sensors, params, config):
        self.x, self.P = np.zeros(12), np.eye(12)

    def reset(self, x0, P0):
        pass

    def predict(self, thrust, dt):
        pass


class _Breaks(MyFilter):
    """MyFilter that breaks after ``config['after']`` predicts (default 30)."""

    def __init__(self, sensors, params, config):
        super().__init__(sensors, params, {k: v for k, v in config.items() if k != "after"})
        self.after = int(config.get("after", 30))
        self.n = 0

    def predict(self, thrust, dt):
        super().predict(thrust, dt)
        self.n += 1
        if self.n > self.after:
            self.breaks()


class GoesNaN(_Breaks):
    def breaks(self):
        self.x[4] = np.nan


class NotPSD(_Breaks):
    def breaks(self):
        self.P[4, 4] = -1.0


class PGoesNaN(_Breaks):
    def breaks(self):
        self.P[4, 4] = np.nan


class Raises(_Breaks):
    def breaks(self):
        raise ZeroDivisionError("my filter's own bug")


class WrongResult(MyFilter):
    def update(self, sensor, z, t):
        super().update(sensor, z, t)
        return True


def make_filter(sensors, params, config):
    """A factory function instead of a class."""
    return MyFilter(sensors, params, config)
