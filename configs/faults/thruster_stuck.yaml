# Surge thruster T1 stuck at 10 N for 10 s, thesis suite.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: thruster_stuck
  target: T1
  onset_s: 15
  duration_s: 10
  magnitude: 10.0
