# Depth sensor reads 0.3 m deep for 10 s (a pressure-port offset), thesis suite.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: bias_step
  target: depth
  onset_s: 15
  duration_s: 10
  magnitude: 0.3
