"""VehicleParams: the thesis' numbers and every bad-config case."""

from pathlib import Path

import pytest
import yaml

from kambara_env.vehicle.params import VehicleParams

# Absolute, so the tests do not depend on the directory pytest is started from.
THESIS_YAML = Path(__file__).resolve().parent.parent / "configs" / "vehicle" / "kambara.yaml"


def test_inertia_matches_the_thesis_script_numbers():
    # docs/thesis.md: Ixx = 9.9294, Iyy = 10.4955, Izz = 26.1265 kg m^2, re-derived from
    # the script; VehicleParams computes them from the geometry.
    ixx, iyy, izz = VehicleParams.thesis().inertia
    assert (round(ixx, 4), round(iyy, 4), round(izz, 4)) == (9.9294, 10.4955, 26.1265)
    assert VehicleParams.thesis().mass == 110.0


def test_inertia_follows_the_geometry():
    heavier = VehicleParams(m_motor=8.0)
    assert all(a > b for a, b in zip(heavier.inertia, VehicleParams().inertia, strict=True))


def test_yaml_gives_the_thesis_vehicle():
    assert VehicleParams.from_yaml(THESIS_YAML) == VehicleParams.thesis()


def test_to_dict_round_trips():
    p = VehicleParams.thesis()
    assert VehicleParams.from_dict(p.to_dict()) == p


def _write(tmp_path, data):
    path = tmp_path / "vehicle.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def thesis_dict():
    with open(THESIS_YAML) as fh:
        return yaml.safe_load(fh)


def test_unknown_key_names_file_and_key(tmp_path, thesis_dict):
    thesis_dict["mass_total"] = 110
    path = _write(tmp_path, thesis_dict)
    with pytest.raises(ValueError, match=r"vehicle\.yaml.*unknown.*mass_total"):
        VehicleParams.from_yaml(path)


def test_missing_key_names_file_and_key(tmp_path, thesis_dict):
    del thesis_dict["l6"]
    path = _write(tmp_path, thesis_dict)
    with pytest.raises(ValueError, match=r"vehicle\.yaml.*missing.*'l6'"):
        VehicleParams.from_yaml(path)


def test_non_numeric_value_names_key_and_value(tmp_path, thesis_dict):
    thesis_dict["m_top"] = "heavy"
    path = _write(tmp_path, thesis_dict)
    with pytest.raises(ValueError, match=r"vehicle\.yaml.*'m_top' = 'heavy'.*not a number"):
        VehicleParams.from_yaml(path)


@pytest.mark.parametrize("key", ["m_bottom", "r_motor", "len_top", "g", "mu_psi"])
@pytest.mark.parametrize("value", [0.0, -1.5])
def test_non_positive_value_is_rejected(tmp_path, thesis_dict, key, value):
    thesis_dict[key] = value
    path = _write(tmp_path, thesis_dict)
    with pytest.raises(ValueError, match=rf"vehicle\.yaml.*'{key}' = {value}.*positive"):
        VehicleParams.from_yaml(path)


def test_signed_offsets_may_be_negative(thesis_dict):
    # Appendix A gives l10 = -10 mm and l12 = -100 mm: a sign, not an error.
    assert VehicleParams.from_dict(thesis_dict).l12 == -0.10


def test_per_thruster_list_of_wrong_length(tmp_path, thesis_dict):
    thesis_dict["thrust_forward_max"] = [20.0, 20.0]
    path = _write(tmp_path, thesis_dict)
    with pytest.raises(ValueError, match=r"vehicle\.yaml.*thrust_forward_max.*2 entries"):
        VehicleParams.from_yaml(path)


def test_top_level_not_a_mapping(tmp_path):
    path = tmp_path / "vehicle.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match=r"vehicle\.yaml.*mapping"):
        VehicleParams.from_yaml(path)


def test_params_are_frozen():
    p = VehicleParams.thesis()
    with pytest.raises(AttributeError):
        p.l1 = 1.0
