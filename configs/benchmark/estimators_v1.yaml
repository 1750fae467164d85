# The frozen estimator benchmark, version 1: `kambara record --benchmark estimators_v1`
# regenerates its dataset byte-for-byte (README: Record and replay, with the checksum);
# `kambara replay results/benchmark/estimators_v1 --estimator kf ekf ukf complementary`
# scores estimators on it. The controllers see the truth, so the data do not depend on
# the estimator that ran online (kf). Changing anything here makes a new version.
name: estimators_v1
scenarios:
  - name: depth_heading_thesis          # the thesis suite, PID depth and heading hold
    env: Kambara-DepthHeading-v0
    controller: pid
    seeds: [0, 1]
    max_steps: 300                      # 15 s
    env_kwargs: {sensors: thesis}
  - name: station_keeping_positioning   # USBL + DVL + compass, PID station keeping
    env: Kambara-StationKeeping-v0
    controller: pid
    seeds: [0, 1]
    max_steps: 300
    env_kwargs: {sensors: positioning}
  - name: depth_heading_faults          # dropouts, spikes and a half-strength T1
    env: Kambara-DepthHeading-v0
    controller: pid
    seeds: [0, 1]
    max_steps: 300
    env_kwargs:
      sensors:
        include: thesis
        sensors:
          depth: {dropout_prob: 0.1, spike_prob: 0.02, spike_magnitude: 0.5}
          accelerometer: {dropout_prob: 0.1, spike_prob: 0.02, spike_magnitude: 2.0}
          compass: {dropout_prob: 0.1, spike_prob: 0.02, spike_magnitude_deg: 10.0}
      thruster_failures: [{thruster: 0, mode: scaled, value: 0.5}]
