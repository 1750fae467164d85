"""The estimator inside the env. :mod:`.protocol` defines what any estimator implements
and what the env hands it; :mod:`.hosted` resolves ``estimator=`` (a built-in, an import
path or a class/factory) and checks what comes back; :class:`.estimation.StateEstimator`
is the built-in Kalman filters (``kf``, ``ekf``, ``ukf``) and :mod:`.complementary` the
non-Kalman baseline. Every sensor sample is fused at its own time stamp. The ``kf``'s
default path is compiled: :mod:`.compiled` packs the filter and the suite into flat tables
and :mod:`.kernels` runs one control step of predicts and updates in numba. Imports the
vehicle and sensor stages, never the envs."""
