# TCM2 magnetometer field out of range for 10 s: every compass sample invalid, thesis suite.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: out_of_range
  target: compass
  onset_s: 15
  duration_s: 10
