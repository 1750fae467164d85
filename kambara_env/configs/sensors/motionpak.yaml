# The thesis suite plus the Systron Donner MotionPak it planned to add (section 3.3.5).
include: thesis
sensors:
  motionpak:
    type: motionpak
    rate_hz: 100
    gyro_range_deg_s: 50       # options 50-500 deg/s
    accel_range_g: 2           # options 1-10 g
    gyro_bandwidth_hz: 60      # thesis: rate bandwidth > 60 Hz (first-order low-pass)
    accel_bandwidth_hz: 100
    gyro_noise_std_deg_s: 0.02
    gyro_bias_walk_deg_s: 0.002
    accel_noise_std: 0.005
    accel_bias_walk: 5.0e-4
