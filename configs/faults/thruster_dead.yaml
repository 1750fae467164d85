# Vertical thruster T3 dead for 10 s, thesis suite.
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
fault:
  type: thruster_dead
  target: T3
  onset_s: 15
  duration_s: 10
