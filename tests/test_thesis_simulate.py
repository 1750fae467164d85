"""The thesis simulation command: its outputs and the glide-turn failure case."""

import math

import numpy as np
import pytest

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


def _glide_turn_heading_change_deg(p: VehicleParams) -> float:
    """The closed form of Izz psi'' = tau - mu_psi psi' for the couple tau = (3 + 3) l2
    held from 25 s to 27 s, from rest in yaw, measured from 24.9 s to 35 s: with
    a = mu_psi / Izz and the steady rate b = tau / mu_psi, the heading turns by
    b (T - (1 - e^{-aT}) / a) during the couple (T = 2 s) and by
    b (1 - e^{-aT}) (1 - e^{-8a}) / a in the 8 s of coasting after it."""
    a = p.mu_psi / p.inertia[2]
    b = 6.0 * p.l2 / p.mu_psi
    during = b * (2.0 - (1.0 - math.exp(-2.0 * a)) / a)
    after = b * (1.0 - math.exp(-2.0 * a)) * (1.0 - math.exp(-8.0 * a)) / a
    return math.degrees(during + after)


def test_glide_turn_turns_the_sketch_but_not_the_ground_frame_model():
    p = VehicleParams.thesis()
    _, summary = glide_turn_summary(simulate(p, glide_turn_inputs()))
    # The README's "about 35 degrees": 34.58 deg. The yaw axis is linear and decoupled,
    # so RK4 (ground frame) and the ZOH-exact sketch both meet the closed form.
    expected = _glide_turn_heading_change_deg(p)
    assert expected == pytest.approx(34.58, abs=0.005)
    assert summary["ground_heading_change_deg"] == pytest.approx(expected, abs=1e-6)
    assert summary["sketch_heading_change_deg"] == pytest.approx(expected, abs=1e-6)
    assert abs(summary["ground_course_change_deg"]) < 1e-6
    assert math.isclose(summary["sketch_course_change_deg"],
                        summary["sketch_heading_change_deg"], rel_tol=1e-6)


def test_simulate_command_writes_figures_and_table(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path)]) == 0
    for name in ("simulation.png", "glide_turn.png", "simulation.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert "ground-frame RK4" in (tmp_path / "simulation.md").read_text()
    assert "hydrodynamic plant RK4" in (tmp_path / "simulation.md").read_text()
    assert "wrote" in capsys.readouterr().out


def test_unknown_command_is_rejected(capsys):
    assert main(["simluate"]) == 2
    assert "unknown command 'simluate'" in capsys.readouterr().err
