# Kambara-DepthHeading-v0 on the thesis' sensors with its linear Kalman filter: the
# default of `kambara compare`. Keys are KambaraEnv's kwargs; explicit kwargs override.
task: DepthHeading
observation: filtered
estimator: kf
sensors: thesis
vehicle: thesis
control_period: 0.05     # s, the thesis' 20 Hz filter rate
substeps: 2              # RK4 steps per control period
max_depth: 3.0           # m, the depth transmitter saturates at about 3.4 m
attitude_limit_deg: 60.0
randomize:
  noise_scale: [0.8, 1.2]
  mass_scale: [0.95, 1.05]
  inertia_scale: [0.9, 1.1]
