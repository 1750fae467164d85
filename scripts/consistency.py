"""Filter consistency: NEES and NIS per degree of freedom with 95 % bootstrap CIs.

For every (task, sensor suite, controller, estimator) it runs seeded fault-free episodes
and prints, per cell, the mean over episodes of

* ``nees_obs``: e_o' P_oo^-1 e_o / n_o over the observable states (all but x, y with the
  ``thesis`` suite, whose x, y no sensor reads; all 12 with ``positioning``),
* ``nees_all``: e' P^-1 e / 12 over all 12 states (``agents.evaluate``'s ``nees``),
* ``nis``: the NIS per dof of the accepted samples (``info["nis"] / info["nis_dof"]``),

each with the percentile bootstrap CI of ``agents.stats.bootstrap_ci`` over episodes;
``--per-state`` adds the mean of e_i^2 / P_ii per state (the diagnosis of which state
is pessimistic or overconfident). A consistent filter has all three near 1.

Run from the checkout root::

    OPENBLAS_NUM_THREADS=1 python scripts/consistency.py --seeds 5 --steps 300
    python scripts/consistency.py --tasks Waypoint --suites positioning --controllers pid \
        --estimators kf --seeds 3 --per-state

``--steps 0`` runs full episodes. The controllers act on the filtered observation.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TASKS = ("StationKeeping", "DepthHeading", "Waypoint")
SUITES = ("thesis", "positioning")
CONTROLLERS = ("zero", "pid")
ESTIMATORS = ("kf", "ekf", "ukf", "complementary")
UNOBSERVABLE = {"thesis": (0, 2)}  # x, y: no thesis sensor reads them


def episode(task, suite, controller, estimator, seed, steps, config=None):
    """(nees_obs, nees_all, nis, per-state e_i^2/P_ii) means over one episode."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.registry import make_controller

    env = gym.make(f"Kambara-{task}-v0", sensors=suite, estimator=estimator,
                   observation="filtered", estimator_config=config)
    ctrl = make_controller(controller, env)
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    obs_idx = [i for i in range(12) if i not in UNOBSERVABLE.get(suite, ())]
    sums, n, nis, n_nis = np.zeros(3), 0, 0.0, 0
    per_state = np.zeros(12)
    while True:
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
        e, P = info["estimation_error"], u.estimator.P
        eo = e[obs_idx]
        sums[0] += eo @ np.linalg.solve(P[np.ix_(obs_idx, obs_idx)], eo) / len(obs_idx)
        sums[1] += e @ np.linalg.solve(P, e) / 12
        per_state += e**2 / np.diag(P)
        n += 1
        if info["nis_dof"] and math.isfinite(info["nis"]):
            nis += info["nis"] / info["nis_dof"]
            n_nis += 1
        if terminated or truncated or (steps and n >= steps):
            break
    env.close()
    return sums[0] / n, sums[1] / n, nis / max(n_nis, 1), per_state / n


def _cell(values, rng):
    from agents.stats import bootstrap_ci

    mean, lo, hi = bootstrap_ci(values, rng)
    return f"{mean:.2f} [{lo:.2f}, {hi:.2f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=SUITES)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=0, help="steps per episode (0: full)")
    ap.add_argument("--per-state", action="store_true")
    ap.add_argument("--q", type=float, nargs=2, metavar=("Q_LINEAR", "Q_ANGULAR"),
                    help="estimator_config q_linear, q_angular (default: the settings')")
    a = ap.parse_args(argv)
    if a.seeds < 1 or a.steps < 0:
        ap.error(f"--seeds {a.seeds} must be >= 1 and --steps {a.steps} >= 0")
    rng = np.random.default_rng(0)
    config = None if a.q is None else {"q_linear": a.q[0], "q_angular": a.q[1]}
    print(f"seeds 0..{a.seeds - 1}, steps per episode: {a.steps or 'full'}")
    print("| task | suite | controller | estimator | NEES/dof observable | NEES/dof all 12 "
          "| NIS/dof |")
    print("|---|---|---|---|---|---|---|")
    for task in a.tasks:
        for suite in a.suites:
            for ctrl in a.controllers:
                for est in a.estimators:
                    res = [episode(task, suite, ctrl, est, s, a.steps, config)
                           for s in range(a.seeds)]
                    cols = [_cell([r[k] for r in res], rng) for k in range(3)]
                    print(f"| {task} | {suite} | {ctrl} | {est} | " + " | ".join(cols) + " |",
                          flush=True)
                    if a.per_state:
                        ps = np.mean([r[3] for r in res], axis=0)
                        print("  per state e^2/P:", " ".join(f"{v:.2f}" for v in ps))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
