"""Sensor models of Kambara (thesis chapter 3) and the multi-rate SensorSuite.

See :mod:`kambara_env.sensors.suite` for the clock, the interpolation and the fast array
API, :mod:`kambara_env.sensors.base` for the config keys common to every sensor and the
measurement model (h, jacobian, linearize, R), and
:mod:`kambara_env.sensors.instruments` for each instrument. Sensor models use the Euler
rates (dphi, dtheta, dpsi) as body angular velocity, as the thesis model does.
"""

from kambara_env.sensors._kernels import MAX_DIM
from kambara_env.sensors.base import Sensor
from kambara_env.sensors.instruments import (
    DGS3,
    DVL,
    SENSOR_TYPES,
    TCM2,
    USBL,
    Accelerometer,
    DepthSensor,
    MotionPak,
)
from kambara_env.sensors.suite import SensorSample, SensorSuite, resolve_config

__all__ = [
    "DGS3", "DVL", "MAX_DIM", "SENSOR_TYPES", "TCM2", "USBL", "Accelerometer", "DepthSensor",
    "MotionPak", "Sensor", "SensorSample", "SensorSuite", "resolve_config",
]
