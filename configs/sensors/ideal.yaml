# Noise-free thesis suite for tests: no noise, drift, bias or faults, no hard iron.
# Quantisation remains (A/D LSB of the analog sensors, 0.2 deg of the TCM2), and so does
# saturation: the ideal samples equal the true values within half an LSB.
noise_scale: 1.0
sensors:
  depth:
    type: depth
    rate_hz: 200
    noise_std: 0.0
    bias_walk: 0.0
  accelerometer:
    type: accelerometer
    rate_hz: 100
    position_m: [0.20, 0.0, -0.10]
    noise_std: 0.0
    bias_walk: 0.0
  compass:
    type: tcm2
    rate_hz: 20
    noise_std_deg: 0.0
    hard_iron_per_amp_ut: 0.0
