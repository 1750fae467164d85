"""Bad sensor configs raise ValueError naming the file, the sensor, the key and the value."""

import numpy as np
import pytest
import yaml

from kambara_env.sensors import SensorSuite


def suite_from_file(tmp_path, sensors, **top):
    path = tmp_path / "bad_sensors.yaml"
    path.write_text(yaml.safe_dump({"sensors": sensors, **top}))
    return path


@pytest.mark.parametrize("cfg, key, value", [
    ({"type": "sonar"}, "type", "sonar"),
    ({"type": "depth", "rate_hzz": 10}, "rate_hzz", "10"),
    ({"type": "depth", "rate_hz": 0}, "rate_hz", "0"),
    ({"type": "accelerometer", "rate_hz": -5.0}, "rate_hz", "-5.0"),
    ({"type": "dvl", "range": [1.0, 1.0]}, "range", "[1.0, 1.0]"),
    ({"type": "tcm2", "range_deg": [[-50, 50], [20, -20], [-180, 180]]}, "range_deg", "20"),
    ({"type": "depth", "adc_range_v": [5.0, 0.0]}, "adc_range_v", "[5.0, 0.0]"),
    ({"type": "depth", "dropout_prob": 1.5}, "dropout_prob", "1.5"),
    ({"type": "usbl", "spike_prob": -0.1}, "spike_prob", "-0.1"),
    ({"type": "tcm2", "rate_hz": 40}, "rate_hz", "40"),
    ({"type": "tcm2", "rate_hz": 0.5}, "rate_hz", "0.5"),
    ({"type": "motionpak", "gyro_range_deg_s": 1000}, "gyro_range_deg_s", "1000"),
    ({"type": "motionpak", "accel_range_g": 0.5}, "accel_range_g", "0.5"),
    ({"type": "dgs3", "noise_std_deg": -0.1}, "noise_std_deg", "-0.1"),
    ({"type": "dgs3", "noise_std_deg": [0.1, 0.2]}, "noise_std_deg", "[0.1, 0.2]"),
    ({"type": "depth", "latency_s": -1}, "latency_s", "-1"),
    ({"type": "depth", "noise_std": "loud"}, "noise_std", "loud"),
    ({"type": "depth", "filter_model": {"noise_scal": 2}}, "noise_scal", "2"),
])
def test_bad_sensor_input_names_file_sensor_key_value(tmp_path, cfg, key, value):
    path = suite_from_file(tmp_path, {"my_sensor": cfg})
    with pytest.raises(ValueError) as info:
        SensorSuite.from_yaml(path)
    msg = str(info.value)
    assert str(path) in msg and "my_sensor" in msg and f"'{key}'" in msg and value in msg


def test_bad_suite_level_input(tmp_path):
    with pytest.raises(ValueError, match=r"bad_sensors.yaml.*'noise_scal'"):
        SensorSuite.from_yaml(suite_from_file(tmp_path, {}, noise_scal=1.0))
    with pytest.raises(ValueError, match=r"bad_sensors.yaml.*'noise_scale' = -1"):
        SensorSuite.from_yaml(suite_from_file(tmp_path, {}, noise_scale=-1))
    with pytest.raises(ValueError, match="no nope.yaml"):
        SensorSuite("nope")
    with pytest.raises(ValueError, match=r"src.*'s'.*expected a mapping"):
        SensorSuite({"sensors": {"s": 3}}, source="src")


def test_good_config_passes_and_disabled_sensor_is_dropped():
    suite = SensorSuite({"sensors": {"a": {"type": "depth"},
                                     "b": {"type": "dvl", "enabled": False}}})
    assert suite.names == ("a",)


def test_bad_step_input():
    suite = SensorSuite("thesis")
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="node_states"):
        suite.step(0.0, 0.05, np.zeros((3, 11)), np.zeros((3, 11)), np.zeros(5), rng)
    with pytest.raises(ValueError, match="dt"):
        suite.step(0.0, 0.0, np.zeros((3, 12)), np.zeros((3, 12)), np.zeros(5), rng)
