# Vertical thruster T3 dead for 10 s, thesis suite, with a 1 m dive commanded at the
# onset so that T3 is loaded while it is dead (held at 1.0 m before, 2.0 m from 15 s).
# kambara faults scenario (agents/fault_scenarios.py documents every key).
env: Kambara-DepthHeading-v0
sensors: thesis
controller: pid
observation: truth        # every estimator sees the same trajectory and sensor draws
episode_s: 40
seeds: 10
target_schedule:
  - {time_s: 0, depth_m: 1.0}
  - {time_s: 15, depth_m: 2.0}
fault:
  type: thruster_dead
  target: T3
  onset_s: 15
  duration_s: 10
