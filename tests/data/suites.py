"""Sensor suites shared by the recorded fixtures and the tests that replay them."""

FAULTY_POSITIONING = {"include": "positioning", "sensors": {
    "accelerometer": {"dropout_prob": 0.1, "spike_prob": 0.05, "spike_magnitude": 2.0},
    "depth": {"dropout_prob": 0.05, "spike_prob": 0.02, "spike_magnitude": 0.5},
    "compass": {"dropout_prob": 0.1}}}
"""The positioning suite with dropouts and spikes on three sensors: exercises the gate,
the dropout bookkeeping and the divergence checks (recorded in ``step_episodes.npz`` and
``fusion_episodes.npz``)."""
