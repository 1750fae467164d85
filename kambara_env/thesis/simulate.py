"""The thesis' simulation (section 4.2.2.1, Appendix C), with the ground-frame model beside it.

Two models run the thesis' input profile (docs/thesis.md): T1 = 1, T2 = 3 N for samples
1..600, then T1 = 4, T2 = 1 N for 601..800; T3 = T4 = T5 = 1 N for samples 1..5;
t = 0:0.05:65 s.

* *Body-frame sketch*: the script's procedure. The discretised linear model advances a
  state whose velocities live in the body frame {K}; each sample the velocities are
  turned into the ground frame {0} with the current angles and integrated (Euler) into
  positions.
* *Ground-frame model*: :func:`kambara_env.vehicle.dynamics.rk4_step` on the nonlinear model.
* *Hydrodynamic plant*: :func:`kambara_env.vehicle.hydro.hydro_rk4_step` with
  ``configs/vehicle/kambara_hydro.yaml`` (added mass, Coriolis, quadratic damping; no
  current): the env's ``plant="hydrodynamic"`` truth on the same inputs.

The second figure is the thesis' own failure case: during a glide a pure yaw moment
turns the body; in the sketch the velocity turns with it (wrong), in the ground-frame
model the vehicle keeps its course while friction slows it.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kambara_env._io import atomic_savefig, atomic_write_text
from kambara_env.vehicle.dynamics import (
    DX,
    DY,
    DZ,
    PHI,
    PSI,
    THETA,
    X,
    Y,
    Z,
    rk4_step,
    rotation_matrix,
)
from kambara_env.vehicle.hydro import hydro_rk4_step
from kambara_env.vehicle.hydro_plant import load_hydro
from kambara_env.vehicle.linear import discretize, linear_model
from kambara_env.vehicle.params import VehicleParams

TS = 0.05
DURATION = 65.0


def thesis_inputs(n_samples: int = int(round(DURATION / TS)) + 1) -> np.ndarray:
    """The thesis' thrust profile, shape (n_samples, 5) [N] (MATLAB indices 1-based)."""
    thrust = np.zeros((n_samples, 5))
    thrust[0:600, 0], thrust[0:600, 1] = 1.0, 3.0
    thrust[600:800, 0], thrust[600:800, 1] = 4.0, 1.0
    thrust[0:5, 2:5] = 1.0
    return thrust


def glide_turn_inputs(n_samples: int = 1201) -> np.ndarray:
    """Surge for 20 s, coast, and a pure yaw couple (T1 = -T2 = 3 N) from 25 to 27 s."""
    t = np.arange(n_samples) * TS
    thrust = np.zeros((n_samples, 5))
    thrust[t < 20.0, 0:2] = 5.0
    couple = (t >= 25.0) & (t < 27.0)
    thrust[couple, 0], thrust[couple, 1] = 3.0, -3.0
    return thrust


@dataclass
class Trajectories:
    t: np.ndarray
    thrust: np.ndarray
    body: np.ndarray
    """Sketch state with body-frame velocities, (n, 12)."""
    sketch: np.ndarray
    """Sketch state with ground-frame velocities and integrated positions, (n, 12)."""
    ground: np.ndarray
    """Ground-frame nonlinear model, (n, 12)."""
    hydro: np.ndarray
    """Hydrodynamic plant, (n, 12)."""


def body_frame_sketch(params: VehicleParams, thrust: np.ndarray, script_compat: bool = True):
    """The script's simulation loop: returns (body-frame states, ground-frame states)."""
    ad, bd, _, _ = discretize(*linear_model(params, script_compat=script_compat), TS)
    n = thrust.shape[0]
    body = np.zeros((n, 12))
    ground = np.zeros((n, 12))
    for k in range(n - 1):
        body[k + 1] = ad @ body[k] + bd @ thrust[k]
        rot = rotation_matrix(body[k + 1, PHI], body[k + 1, THETA], body[k + 1, PSI])
        ground[k + 1, [DX, DY, DZ]] = rot @ body[k + 1, [DX, DY, DZ]]
        ground[k + 1, [X, Y, Z]] = ground[k, [X, Y, Z]] + TS * ground[k + 1, [DX, DY, DZ]]
        ground[k + 1, 6:] = body[k + 1, 6:]
    return body, ground


def ground_frame_run(params: VehicleParams, thrust: np.ndarray, substeps: int = 4) -> np.ndarray:
    """RK4 on the nonlinear ground-frame model, thrust held over each sample."""
    states = np.zeros((thrust.shape[0], 12))
    for k in range(thrust.shape[0] - 1):
        states[k + 1] = rk4_step(states[k], thrust[k], params, TS, substeps)
    return states


def hydrodynamic_run(params: VehicleParams, thrust: np.ndarray, hydro=None,
                     substeps: int = 4) -> np.ndarray:
    """RK4 on the hydrodynamic plant (``hydro``: as the env's ``hydro`` kwarg), no current."""
    hp = load_hydro(hydro)
    states = np.zeros((thrust.shape[0], 12))
    for k in range(thrust.shape[0] - 1):
        states[k + 1] = hydro_rk4_step(states[k], thrust[k], params, hp, TS, substeps)
    return states


def simulate(params: VehicleParams, thrust: np.ndarray, script_compat: bool = True,
             hydro=None):
    body, sketch = body_frame_sketch(params, thrust, script_compat)
    ground = ground_frame_run(params, thrust)
    t = np.arange(thrust.shape[0]) * TS
    return Trajectories(t=t, thrust=thrust, body=body, sketch=sketch, ground=ground,
                        hydro=hydrodynamic_run(params, thrust, hydro))


def course_deg(states: np.ndarray) -> np.ndarray:
    """Direction of the horizontal ground velocity [deg], unwrapped."""
    return np.degrees(np.unwrap(np.arctan2(states[:, DY], states[:, DX])))


def final_positions_table(run: Trajectories) -> str:
    rows = [
        "| model | x [m] | y [m] | z [m] | yaw [deg] |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, s in (("body-frame sketch (script)", run.sketch), ("ground-frame RK4", run.ground),
                    ("hydrodynamic plant RK4", run.hydro)):
        end = s[-1]
        rows.append(f"| {name} | {end[X]:.3f} | {end[Y]:.3f} | {end[Z]:.3f} | "
                    f"{math.degrees(end[PSI]):.1f} |")
    return "\n".join(rows)


def glide_turn_summary(turn: Trajectories) -> tuple[str, dict[str, float]]:
    """Heading and course change across the yaw couple, for both models."""
    before = np.searchsorted(turn.t, 24.9)
    after = np.searchsorted(turn.t, 35.0)
    out = {}
    for name, s in (("sketch", turn.sketch), ("ground", turn.ground)):
        course = course_deg(s)
        out[f"{name}_heading_change_deg"] = math.degrees(s[after, PSI] - s[before, PSI])
        out[f"{name}_course_change_deg"] = float(course[after] - course[before])
    text = (
        "Glide turn (pure yaw couple T1 = -T2 = 3 N for 2 s while coasting):\n"
        f"  heading change     sketch {out['sketch_heading_change_deg']:7.2f} deg, "
        f"ground-frame {out['ground_heading_change_deg']:7.2f} deg\n"
        f"  course change      sketch {out['sketch_course_change_deg']:7.2f} deg, "
        f"ground-frame {out['ground_course_change_deg']:7.2f} deg\n"
        "  The sketch turns the velocity with the body (the thesis' failure case); the\n"
        "  ground-frame model keeps the course."
    )
    return text, out


SKETCH_K = "sketch, body frame {K}"
SKETCH_0 = "sketch, turned into ground frame {0}"
GROUND = "ground-frame model (RK4)"
HYDRO = "hydrodynamic plant (RK4)"
FRAMES_NOTE = (
    "sketch, body frame {K}: the script's linear model, its velocities in the vehicle's "
    "body frame {K}.   sketch, turned into ground frame {0}: those velocities rotated into "
    "the earth-fixed frame {0}\nwith the current angles and integrated into positions (the "
    "script's procedure).   ground-frame model (RK4): the nonlinear model integrated in "
    "{0}.   hydrodynamic plant: Fossen's form with added mass\nand quadratic damping "
    "(kambara_hydro.yaml). Angles in degrees; depth z points down.")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _time_axis(ax, ylabel: str) -> None:
    ax.set_xlabel("time [s]", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)


def simulation_figure(run: Trajectories):
    """Figures 19-20 lookalike: position in 3-D, thrust, attitude, velocities and
    displacements of the sketch (both frames) and of the ground-frame model."""
    plt = _pyplot()
    fig = plt.figure(figsize=(14, 12))
    ax3d = fig.add_subplot(4, 3, 1, projection="3d")
    ax3d.plot(run.sketch[:, X], run.sketch[:, Y], run.sketch[:, Z], "r", label=SKETCH_0)
    ax3d.plot(run.ground[:, X], run.ground[:, Y], run.ground[:, Z], "b", label=GROUND)
    ax3d.plot(run.hydro[:, X], run.hydro[:, Y], run.hydro[:, Z], "m", label=HYDRO)
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("depth z [m]")
    ax3d.invert_zaxis()
    ax3d.set_title("Kambara's position (Fig. 19)", fontsize=9)
    ax3d.legend(fontsize=6)
    ax = fig.add_subplot(4, 3, 2)
    ax.plot(run.t, run.thrust[:, 0], "g", label="T1")
    ax.plot(run.t, run.thrust[:, 1], "r", label="T2")
    ax.plot(run.t, run.thrust[:, 2], "k", label="T3..T5")
    _time_axis(ax, "thrust [N]")
    ax.legend(fontsize=7)
    for slot, (idx, name) in zip((3, 6, 9), ((PSI, "yaw"), (THETA, "pitch"), (PHI, "roll")),
                                 strict=True):
        ax = fig.add_subplot(4, 3, slot)
        ax.plot(run.t, np.degrees(run.body[:, idx]), "g", label="sketch (both frames)")
        ax.plot(run.t, np.degrees(run.ground[:, idx]), "b--", label=GROUND)
        ax.plot(run.t, np.degrees(run.hydro[:, idx]), "m:", label=HYDRO)
        _time_axis(ax, f"{name} [deg]")
        if slot == 3:
            ax.legend(fontsize=6)
    panels = [("x", DX, X), ("y", DY, Y), ("z", DZ, Z)]
    for row, (name, vel, pos) in enumerate(panels, start=1):
        for col, (idx, kind) in enumerate(((vel, "velocity [m/s]"), (pos, "displacement [m]"))):
            ax = fig.add_subplot(4, 3, 3 * row + col + 1)
            ax.plot(run.t, run.body[:, idx], "g", label=SKETCH_K)
            ax.plot(run.t, run.sketch[:, idx], "r", label=SKETCH_0)
            ax.plot(run.t, run.ground[:, idx], "b--", label=GROUND)
            ax.plot(run.t, run.hydro[:, idx], "m:", label=HYDRO)
            _time_axis(ax, f"{name} {kind}")
    key = fig.add_subplot(4, 3, 12)
    key.axis("off")
    key.legend(*ax.get_legend_handles_labels(), loc="center", fontsize=9)
    fig.suptitle("Thesis input profile: linear body-frame sketch, ground-frame model and "
                 "hydrodynamic plant (Fig. 20)")
    fig.text(0.01, 0.005, FRAMES_NOTE, fontsize=7, va="bottom")
    fig.tight_layout(rect=(0, 0.04, 1, 0.98))
    return fig


def plot_simulation(run: Trajectories, path: Path) -> None:
    fig = simulation_figure(run)
    atomic_savefig(fig, path, dpi=90)
    _pyplot().close(fig)


def glide_turn_figure(turn: Trajectories):
    """The glide turn: top view, heading and course, ground speed."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    axes[0].plot(turn.sketch[:, X], turn.sketch[:, Y], "r", label=SKETCH_0)
    axes[0].plot(turn.ground[:, X], turn.ground[:, Y], "b", label=GROUND)
    axes[0].set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    axes[0].axis("equal")
    axes[0].legend(fontsize=8)
    axes[0].set_title("top view")
    axes[1].plot(turn.t, np.degrees(turn.sketch[:, PSI]), "k", label="heading (both models)")
    axes[1].plot(turn.t, course_deg(turn.sketch), "r", label="course, sketch")
    axes[1].plot(turn.t, course_deg(turn.ground), "b--", label="course, ground-frame model")
    axes[1].set_xlabel("time [s]")
    axes[1].set_ylabel("heading and course [deg]")
    axes[1].legend(fontsize=8)
    axes[1].set_title("pure yaw couple at 25-27 s")
    speed = np.hypot(turn.ground[:, DX], turn.ground[:, DY])
    axes[2].plot(turn.t, speed, "b")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("ground speed [m/s]")
    axes[2].set_title("ground-frame model")
    fig.text(0.01, 0.005, "course: the direction of the horizontal velocity in the ground "
             "frame {0}. The sketch turns its velocity with the body; the ground-frame model "
             "keeps its course while friction slows it.", fontsize=8, va="bottom")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def plot_glide_turn(turn: Trajectories, path: Path) -> None:
    fig = glide_turn_figure(turn)
    atomic_savefig(fig, path, dpi=90)
    _pyplot().close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m kambara_env.thesis simulate",
        description="Run the thesis' simulation (section 4.2.2.1) through the linear "
                    "body-frame sketch and the ground-frame model; write figures and a table.",
    )
    parser.add_argument("--out", default="results/thesis", help="output folder (created)")
    parser.add_argument("--vehicle", default=None, help="vehicle YAML (default: thesis)")
    parser.add_argument("--consistent", action="store_true",
                        help="use the consistent linear model instead of the script's")
    args = parser.parse_args(argv)
    params = VehicleParams.from_yaml(args.vehicle) if args.vehicle else VehicleParams.thesis()
    out = Path(args.out)
    run = simulate(params, thesis_inputs(), script_compat=not args.consistent)
    turn = simulate(params, glide_turn_inputs(), script_compat=not args.consistent)
    table = final_positions_table(run)
    turn_text, _ = glide_turn_summary(turn)
    plot_simulation(run, out / "simulation.png")
    plot_glide_turn(turn, out / "glide_turn.png")
    report = (f"# Thesis simulation, final state at t = {run.t[-1]:.2f} s\n\n"
              f"{table}\n\n{turn_text}\n")
    atomic_write_text(out / "simulation.md", report)
    print(report)
    print(f"wrote {out / 'simulation.png'}, {out / 'glide_turn.png'}, {out / 'simulation.md'}")
    return 0
