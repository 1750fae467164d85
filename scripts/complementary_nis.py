"""Where the ``complementary``'s NIS falls short: per sensor output, and its accelerometer
bias against the plant's drift (README *Consistency*, "The two misses on 100 more seeds").

For seeded fault-free episodes of one (task, suite, controller) with
:data:`~kambara_env.fusion.settings.COMPLEMENTARY_DERIVED` it prints

* per sensor and output, the mean over the accepted samples of that output's NIS at the
  prior: y_p^2 / S_pp for an output read as white, the interval NIS (m^2 + v) / s of
  :mod:`estimators.quantised` for a quantised one
  (:func:`~estimators.quantised.interval_nis_per_output`), with the standard error over
  episodes.
  A consistent filter's mean is the gate's E[chi2_k | chi2_k < c] / k
  (:func:`agents.stats.gated_nis_mean`), k the sample's dof;
* e^2 / P of the accelerometer's bias states, e the estimate minus the plant's drift, at
  the end of each control step after ``--settle-s`` (the step's last accelerometer sample
  set both).

It wraps the filter's update and reads the suite's drift, so it runs the Python
``complementary`` only. Run from the checkout root::

    OPENBLAS_NUM_THREADS=1 python scripts/complementary_nis.py --task Waypoint \\
        --suite thesis --controller pid --seeds 20
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def episode(task: str, suite: str, controller: str, seed: int, settle_s: float):
    """({sensor: (sum of per-output NIS (dim,), accepted samples)}, mean bias e^2/P (3,))."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.registry import make_controller
    from estimators.quantised import interval_nis_per_output
    from kambara_env.fusion.settings import COMPLEMENTARY_DERIVED

    env = gym.make(f"Kambara-{task}-v0", sensors=suite, estimator="complementary",
                   observation="filtered", estimator_config=dict(COMPLEMENTARY_DERIVED))
    u = env.unwrapped
    ctrl = make_controller(controller, env)
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    f = u.estimator.impl  # the ComplementaryFilter behind the env's protocol host
    sums, last = defaultdict(lambda: [0.0, 0]), {}
    interval, update = f._interval, f.update

    def read(d, y, S):  # y, S: the white innovation and H P H' + R, before the interval
        last[d.name] = interval_nis_per_output(y, S, d.R, d.resolution, d.noise_var)
        return interval(d, y, S)

    def recorded(sensor, z, t):
        result = update(sensor, z, t)
        if result.accepted:
            sums[sensor][0] = sums[sensor][0] + last[sensor]
            sums[sensor][1] += 1
        return result

    f._interval, f.update = read, recorded
    accel = u.suite.names.index("accelerometer")
    ch, states, _ = f._bias["accelerometer"]
    bias, t = [], 0.0
    while True:
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
        t += u.dt
        if t > settle_s:
            e = f.x[states] - u.suite._drift[accel, ch]
            bias.append(e**2 / np.diag(f.P)[states])
        if terminated or truncated:
            break
    env.close()
    return dict(sums), np.mean(bias, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="Waypoint",
                    choices=("StationKeeping", "DepthHeading", "Waypoint"))
    ap.add_argument("--suite", default="thesis", choices=("thesis", "positioning"))
    ap.add_argument("--controller", default="pid", choices=("zero", "pid"))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--settle-s", type=float, default=20.0,
                    help="the bias e^2/P counts the control steps after this time [s]")
    a = ap.parse_args()
    if a.seeds < 2 or a.first_seed < 0:
        ap.error(f"--seeds {a.seeds} must be >= 2 and --first-seed {a.first_seed} >= 0")
    per_seed, bias = defaultdict(list), []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        sums, b = episode(a.task, a.suite, a.controller, seed, a.settle_s)
        for name, (total, n) in sums.items():
            per_seed[name].append(total / n)
        bias.append(b)
    print(f"{a.task} / {a.suite} / {a.controller}, complementary (COMPLEMENTARY_DERIVED), "
          f"seeds {a.first_seed}..{a.first_seed + a.seeds - 1}; mean +- s.e. over episodes")
    for name, rows in per_seed.items():
        v = np.asarray(rows)
        se = v.std(axis=0, ddof=1) / math.sqrt(len(v))
        cells = ", ".join(f"{m:.4f} +- {s:.4f}" for m, s in zip(v.mean(axis=0), se, strict=True))
        print(f"  {name:14s} NIS per output: {cells}")
    b = np.asarray(bias)
    print("  accelerometer bias e^2/P per axis: " + ", ".join(
        f"{m:.3f} +- {s:.3f}" for m, s in zip(b.mean(axis=0), b.std(axis=0, ddof=1)
                                           / math.sqrt(len(b)), strict=True)))


if __name__ == "__main__":
    main()
