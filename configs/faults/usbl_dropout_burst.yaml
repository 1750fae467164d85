# No USBL fix for 10 s (acoustic shadow), positioning suite, station keeping.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-StationKeeping-v0
sensors: positioning
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: dropout
  target: usbl
  onset_s: 15
  duration_s: 10
  probability: 1.0
