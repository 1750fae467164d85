# Every depth sample lost for 5 s (a burst), thesis suite.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: dropout
  target: depth
  onset_s: 15
  duration_s: 5
  probability: 1.0
