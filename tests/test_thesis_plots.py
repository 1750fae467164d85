"""The thesis figures: every axis label carries a unit in brackets, one angle unit per
figure, and the sketch's frames {K} and {0} explained in words."""

import re

import pytest

from kambara_env.thesis.filter import filter_figure, run_filter_experiment
from kambara_env.thesis.simulate import (
    glide_turn_figure,
    glide_turn_inputs,
    simulate,
    simulation_figure,
    thesis_inputs,
)
from kambara_env.vehicle.params import VehicleParams

pytest.importorskip("matplotlib")
UNIT = re.compile(r"\[([^\]]+)\]")


def _labels(ax):
    out = [ax.get_xlabel(), ax.get_ylabel()]
    if hasattr(ax, "get_zlabel"):
        out.append(ax.get_zlabel())
    return out


def _figures():
    params = VehicleParams.thesis()
    yield "simulation", simulation_figure(simulate(params, thesis_inputs()))
    yield "glide turn", glide_turn_figure(simulate(params, glide_turn_inputs()))
    yield "filter", filter_figure(run_filter_experiment(params, n_samples=60))


def test_every_axis_has_a_unit_and_one_angle_unit_per_figure():
    import matplotlib.pyplot as plt

    for name, fig in _figures():
        angle_units = set()
        for ax in fig.axes:
            if not ax.axison:                       # a legend-only panel
                continue
            for label in _labels(ax):
                units = UNIT.findall(label)
                assert units, f"{name}: axis label {label!r} has no [unit]"
                angle_units |= {u.split("/")[0] for u in units} & {"deg", "rad"}
        assert len(angle_units) <= 1, f"{name}: angles in {angle_units}"
        plt.close(fig)


def test_the_sketch_frames_are_explained_in_words():
    import matplotlib.pyplot as plt

    fig = simulation_figure(simulate(VehicleParams.thesis(), thesis_inputs()))
    legends = [t.get_text() for ax in fig.axes if ax.get_legend()
               for t in ax.get_legend().get_texts()]
    framed = [t for t in legends if "{K}" in t or "{0}" in t]
    assert framed
    for text in framed:
        assert ("body frame {K}" in text) or ("ground frame {0}" in text), text
    note = " ".join(t.get_text() for t in fig.texts)
    assert "body frame {K}" in note and "earth-fixed frame {0}" in note
    plt.close(fig)
