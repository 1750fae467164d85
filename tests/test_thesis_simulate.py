"""The thesis simulation command: its outputs and the glide-turn failure case."""

import math

import numpy as np

from kambara_env.thesis.__main__ import main
from kambara_env.thesis.simulate import (
    glide_turn_inputs,
    glide_turn_summary,
    simulate,
    thesis_inputs,
)
from kambara_env.vehicle.params import VehicleParams


def test_thesis_input_profile():
    u = thesis_inputs()
    assert u.shape == (1301, 5)
    assert np.all(u[:600, :2] == [1, 3]) and np.all(u[600:800, :2] == [4, 1])
    assert np.all(u[800:, :2] == 0) and u[:5, 2:].sum() == 15 and u[5:, 2:].sum() == 0


def test_glide_turn_turns_the_sketch_but_not_the_ground_frame_model():
    _, summary = glide_turn_summary(simulate(VehicleParams.thesis(), glide_turn_inputs()))
    assert summary["ground_heading_change_deg"] > 20
    assert abs(summary["ground_course_change_deg"]) < 1e-6
    assert math.isclose(summary["sketch_course_change_deg"],
                        summary["sketch_heading_change_deg"], rel_tol=1e-6)


def test_simulate_command_writes_figures_and_table(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path)]) == 0
    for name in ("simulation.png", "glide_turn.png", "simulation.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert "ground-frame RK4" in (tmp_path / "simulation.md").read_text()
    assert "wrote" in capsys.readouterr().out


def test_unknown_command_is_rejected(capsys):
    assert main(["simluate"]) == 2
    assert "unknown command 'simluate'" in capsys.readouterr().err
