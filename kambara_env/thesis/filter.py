"""The thesis' Kalman filter experiment (section 4.2.2.2, Figures 21-23).

Simulation data: the discretised linear model (Ts = 0.05 s, t = 0:0.05:65) driven by
the thesis' thrust profile (T1 = 1, T2 = 3 N for samples 1..600, then T1 = 4,
T2 = 1 N for 601..800; T3 = T4 = T5 = 1 N for samples 1..5), measurements
``z = Cd x + Dd u + v``. The thesis script had **no measurement noise** (its filter
saw the exact model output): the figures reproduce that. A second set of runs adds
``v ~ N(0, R)`` from a seeded ``numpy.random.Generator`` (R read as a noise covariance,
which makes the angles very noisy: 1 rad std) so that the filter has noise to remove.
The "true" trajectory has no process noise (as in the script).

Filter: ``Q = q I`` (q = 1), ``R = diag(1.5, 1.5, 1.5, 1, 1, 1, 0.1)``,
``G = diag(0,1,0,1,0,1,0,1,0,1,0,1)`` (noise enters the velocities only), P0 = I,
x0 = 0. Runs:

* ``script``: the script's model (``script_compat=True``) and its time update
  ``P <- F P F' + Q`` (Q added directly, G ignored);
* ``consistent``: the consistent model and ``P <- F P F' + G Q G'``;
* ``consistent, q=100``: the same with an increased Q.

MATLAB's ``dlqe`` has no solution for this model: x and y are unobservable (only
their velocities enter the measurements) and their modes sit on the unit circle.
:func:`estimators.steady_state_gain` says so (``NoSteadyStateError``); the filter is
therefore run time-varying from the stated P0.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimators import KalmanFilter, NoSteadyStateError, observability, steady_state_gain
from kambara_env._io import atomic_savefig, atomic_write_text
from kambara_env.thesis.simulate import DURATION, TS, thesis_inputs
from kambara_env.vehicle.dynamics import (
    DX,
    DY,
    DZ,
    PHI,
    PSI,
    STATE_NAMES,
    THETA,
    X,
    Y,
    Z,
    rotation_matrix,
)
from kambara_env.vehicle.linear import discretize, linear_model
from kambara_env.vehicle.params import VehicleParams

R_DIAG = (1.5, 1.5, 1.5, 1.0, 1.0, 1.0, 0.1)
G_DIAG = (0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1)


@dataclass
class FilterRun:
    name: str
    t: np.ndarray
    truth: np.ndarray
    """(N, 12) simulated states (model coordinates, body-frame velocities)."""
    estimate: np.ndarray
    """(N, 12) a-posteriori filter estimates."""
    measurements: np.ndarray
    """(N, 7) noisy measurements."""
    rmse: np.ndarray
    """(12,) root-mean-square error per state."""
    nis_mean: float
    n_resets: int


def _to_ground(states: np.ndarray) -> np.ndarray:
    """The script's conversion: rotate body velocities by the angles, Euler-integrate."""
    g = states.copy()
    g[:, [X, Y, Z]] = 0.0
    for k in range(1, states.shape[0]):
        rot = rotation_matrix(states[k, PHI], states[k, THETA], states[k, PSI])
        g[k, [DX, DY, DZ]] = rot @ states[k, [DX, DY, DZ]]
        g[k, [X, Y, Z]] = g[k - 1, [X, Y, Z]] + TS * g[k, [DX, DY, DZ]]
    return g


def run_filter_experiment(
    params: VehicleParams | None = None,
    script_compat: bool = False,
    q: float = 1.0,
    seed: int = 0,
    n_samples: int | None = None,
    name: str | None = None,
    P0=None,
    measurement_noise: bool = True,
    start_like_script: bool = False,
) -> FilterRun:
    """Simulate the thesis' data and run it through :class:`estimators.KalmanFilter`.

    Parameters
    ----------
    params
        Vehicle (default ``VehicleParams.thesis()``).
    script_compat
        Use the script's model and its time update ``P <- F P F' + Q`` (G ignored);
        otherwise the consistent model and ``P <- F P F' + G Q G'``.
    q
        Process noise intensity, ``Q = q I``.
    seed
        Seed of the measurement noise ``v ~ N(0, R)`` (the script had none).
    n_samples
        Number of samples (default the thesis' 65 s, 1301 samples).
    P0
        Initial covariance (default the identity).
    measurement_noise
        Add ``v ~ N(0, R)``; False gives the script's noise-free data.
    start_like_script
        Start as the script's loop does (``for n = 2:...`` from ``x = 0``): the filter
        never sees the first sample's thrust, so it starts one input behind the
        simulation. On noise-free data that is the only error source, and it is what the
        thesis' Figure 22 shows in z.
    """
    params = VehicleParams.thesis() if params is None else params
    n_samples = int(round(DURATION / TS)) + 1 if n_samples is None else int(n_samples)
    Ad, Bd, Cd, Dd = discretize(*linear_model(params, script_compat=script_compat), TS)
    thrust = thesis_inputs(n_samples)
    R = np.diag(R_DIAG)
    Q = q * np.eye(12)
    G = None if script_compat else np.diag(np.asarray(G_DIAG, dtype=float))
    rng = np.random.default_rng(seed)
    truth = np.zeros((n_samples, 12))
    z = np.zeros((n_samples, 7))
    noise = rng.multivariate_normal(np.zeros(7), R, size=n_samples)
    if not measurement_noise:
        noise[:] = 0.0
    for k in range(n_samples):
        if k > 0:
            truth[k] = Ad @ truth[k - 1] + Bd @ thrust[k - 1]
        z[k] = Cd @ truth[k] + Dd @ thrust[k] + noise[k]
    kf = KalmanFilter(Ad, Bd, Cd, Q, R, np.zeros(12), np.eye(12) if P0 is None else P0,
                      D=Dd, G=G)
    est = np.zeros((n_samples, 12))
    nis = np.zeros(n_samples)
    first = 1 if start_like_script else 0
    kf.update(z[first], thrust[first])
    est[first], nis[first] = kf.x, kf.nis
    for k in range(first + 1, n_samples):
        kf.predict(thrust[k - 1])
        kf.update(z[k], thrust[k])
        est[k], nis[k] = kf.x, kf.nis
    rmse = np.sqrt(np.mean((est[first:] - truth[first:]) ** 2, axis=0))
    nis = nis[first:]
    label = name or f"{'script' if script_compat else 'consistent'}, q={q:g}"
    return FilterRun(label, np.arange(n_samples) * TS, truth, est, z, rmse,
                     float(np.mean(nis)), kf.n_resets)


def rmse_table(runs: list[FilterRun]) -> str:
    """Markdown table of the RMSE per state (angles in rad, as the model)."""
    head = "| run | " + " | ".join(STATE_NAMES) + " | mean NIS |"
    sep = "|---|" + "---:|" * (len(STATE_NAMES) + 1)
    rows = [head, sep]
    for r in runs:
        rows.append(f"| {r.name} | " + " | ".join(f"{v:.4g}" for v in r.rmse)
                    + f" | {r.nis_mean:.3g} |")
    return "\n".join(rows)


_ANGLES = (PHI, THETA, PSI)


def _state_axis(i: int) -> tuple[float, str]:
    """(factor from model units, unit) of state ``i`` in the figures: angles and their
    rates in degrees (one angle unit per figure), positions in m, velocities in m/s."""
    angle = i in _ANGLES or i - 1 in _ANGLES
    rate = i % 2 == 1
    if angle:
        return math.degrees(1.0), "deg/s" if rate else "deg"
    return 1.0, "m/s" if rate else "m"


def filter_figure(run: FilterRun):
    """Figures 21-23 style: ground-frame position and attitude, then every state."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gt, ge = _to_ground(run.truth), _to_ground(run.estimate)
    fig, axes = plt.subplots(6, 3, figsize=(14, 17))
    panels = [(X, "x"), (Y, "y"), (Z, "z"), (PHI, "roll"), (THETA, "pitch"), (PSI, "yaw")]
    for ax, (idx, name) in zip(axes[:2].ravel(), panels, strict=True):
        scale, unit = _state_axis(idx)
        ax.plot(run.t, scale * gt[:, idx], "b", label="simulation")
        ax.plot(run.t, scale * ge[:, idx], "r--", label="filter")
        ax.set_ylabel(f"{name}, ground frame [{unit}]", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    for ax, i in zip(axes[2:].ravel(), range(12), strict=True):
        scale, unit = _state_axis(i)
        ax.plot(run.t, scale * run.truth[:, i], "b", label="simulation")
        ax.plot(run.t, scale * run.estimate[:, i], "r--", label="filter")
        ax.set_ylabel(f"{STATE_NAMES[i]} [{unit}] (RMSE {scale * run.rmse[i]:.3g})",
                      fontsize=8)
    for ax in axes.ravel():
        ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle(f"Thesis Kalman filter experiment: {run.name} (angles in degrees)")
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    return fig


def plot_run(run: FilterRun, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = filter_figure(run)
    atomic_savefig(fig, path, dpi=80)
    plt.close(fig)


def _slug(name: str) -> str:
    """``"consistent (F P F' + G Q G'), q=100"`` -> ``"consistent_q100"``."""
    return f"{name.split(' ')[0]}_q{name.split('q=')[-1]}".replace(".", "p")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m kambara_env.thesis filter",
        description="Run the thesis' simulation data through its Kalman filter (Figs 21-23).",
    )
    parser.add_argument("--out", default="results/thesis", help="output folder (created)")
    parser.add_argument("--q-large", type=float, default=100.0, help="the increased-Q run")
    parser.add_argument("--seed", type=int, default=0, help="measurement noise seed")
    parser.add_argument("--samples", type=int, default=None, help="shorten the run")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = VehicleParams.thesis()

    Ad, _, Cd, _ = discretize(*linear_model(params), TS)
    obs = observability(Ad, Cd, names=STATE_NAMES)
    lines = ["Observability of the discretised model (F = Ad, H = Cd):", obs.report(),
             "x and y enter no measurement (only their rates do, through the "
             "accelerometers), so the filter integrates its velocity estimates and the "
             "position error drifts like a random walk."]
    try:
        steady_state_gain(Ad, Cd, np.eye(12), np.diag(R_DIAG),
                          G=np.diag(np.asarray(G_DIAG, float)), names=STATE_NAMES)
        lines.append("dlqe: a steady-state gain exists")
    except NoSteadyStateError as e:
        lines.append(f"dlqe equivalent: {e}")
        lines.append("-> running the time-varying filter from P0 = I, x0 = 0 instead.")
    lines.append("Runs 1-3: the script's noise-free data, the filter started as the script's "
                 "loop starts it (one thrust sample behind: Figures 21-23); runs 4-6 add "
                 f"v ~ N(0, R) with numpy Generator seed {args.seed}.")
    runs = []
    for noisy in (False, True):
        tag = ", z + v" if noisy else ""
        runs += [
            run_filter_experiment(params, True, 1.0, args.seed, args.samples,
                                  f"script (F P F' + Q), q=1{tag}", measurement_noise=noisy,
                                  start_like_script=not noisy),
            run_filter_experiment(params, False, 1.0, args.seed, args.samples,
                                  f"consistent (F P F' + G Q G'), q=1{tag}",
                                  measurement_noise=noisy, start_like_script=not noisy),
            run_filter_experiment(params, False, args.q_large, args.seed, args.samples,
                                  f"consistent (F P F' + G Q G'), q={args.q_large:g}{tag}",
                                  measurement_noise=noisy, start_like_script=not noisy),
        ]
    table = rmse_table(runs)
    std = np.sqrt(R_DIAG)
    text = ("\n".join(lines) + "\n\nRMSE per state (model coordinates; angles in rad):\n\n"
            + table + "\n\nRaw measurement noise std: phi, theta, psi "
            f"{std[3]:.3g} rad, z {std[6]:.3g} m.\n")
    print(text)
    atomic_write_text(out / "filter.md", text)
    if not args.no_plots:
        for i, r in enumerate(runs[:3], start=21):
            path = out / f"filter_fig{i}_{_slug(r.name)}.png"
            plot_run(r, path)
            print(f"wrote {path}")
    print(f"wrote {out / 'filter.md'}")
    return 0
