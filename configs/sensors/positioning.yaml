# The thesis suite plus sensors beyond the thesis: a DVL and an acoustic (USBL) fix.
include: thesis
sensors:
  dvl:
    type: dvl
    rate_hz: 5
    noise_std: 0.005           # m/s
    resolution: 0.001
    range: [-5.0, 5.0]
  usbl:
    type: usbl
    rate_hz: 1
    latency_s: 0.5             # acoustic travel and processing
    noise_std: 0.1             # m
    resolution: 0.01
    spike_prob: 0.02           # outliers
    spike_magnitude: 2.0       # m
