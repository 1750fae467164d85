"""The estimator inside the env: :class:`.estimation.StateEstimator` picks the filter
(``kf``, ``ekf``, ``ukf``) and fuses every sensor sample at its own time stamp. The env's
default path is the compiled one: :mod:`.compiled` packs the filter and the suite into
flat tables and :mod:`.kernels` runs one control step of predicts and updates in numba.
Imports the vehicle and sensor stages, never the envs."""
