"""How coherent the plant's model errors are along fault-free manoeuvres: the measurement
behind ``model_error_time_s`` (:mod:`kambara_env.fusion.model_error`).

For seeded PID episodes it records, per plant RK4 step, the plant's truncation error
(its step minus the same step with 100 substeps, the exact flow to 1e-8 of the error)
and the ``kf``'s linear-model error at the true state (``model_error_vector``'s second
term), then accumulates each series through the linear model's transition,
E <- F E + e (the deterministic error the filter's state carries), and compares the
per-state mean of E_i^2 with the white model's P <- F P F' + e e' (each plant step's
error independent). The ratio r_i is what the white model misses; the correlation time
tau of an exponentially correlated error with that ratio on a mode of decay rate a
solves r = (1 + rho phi) / (1 - rho phi), rho = exp(-h_p / tau), phi = exp(-a h_p)
(``coherence_factors``): tau = -h_p / ln((r - 1) / ((r + 1) phi)).

    OPENBLAS_NUM_THREADS=1 python scripts/model_error_coherence.py --task Waypoint \
        --suite thesis --seeds 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RATES = (1, 3, 5, 7, 9, 11)


def _series(task, suite, seed, steps):
    """(truncation errors, linear-model errors) per plant step of one PID episode, and
    the plant step."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.registry import make_controller
    from kambara_env.fusion.model_error import model_error_vector
    from kambara_env.vehicle.dynamics import rk4_step

    env = gym.make(f"Kambara-{task}-v0", sensors=suite, estimator="kf",
                   observation="filtered")
    u = env.unwrapped
    ctrl = make_controller("pid", env)
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    u._compiled_why = "model_error_coherence: the Python step keeps the plant's nodes"
    rows = [7, 9, 11]
    a, b = u.estimator._model.a, u.estimator._model.b
    c, hp = u._c, u.h
    trunc, lin = [], []
    work, ones = np.zeros((4, 12)), np.ones(12)
    scratch = (np.zeros((12, 12)), np.zeros((12, 5)), np.zeros((4, 3, 3)))
    for _ in range(steps or 10**9):
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
        thrust = u.plant_thrusters.thrust.copy()
        for j in range(u.substeps):
            s = u._nodes[j].copy()
            trunc.append(rk4_step(s, thrust, u.params, hp)
                         - rk4_step(s, thrust, u.params, hp, substeps=100))
            model_error_vector(s, thrust, c, a[rows], b[rows], hp, hp, False, True, ones,
                               work, *scratch)
            with_lin = work[3].copy()
            model_error_vector(s, thrust, c, a[rows], b[rows], hp, hp, False, False, ones,
                               work, *scratch)
            lin.append(with_lin - work[3])
        if terminated or truncated:
            break
    env.close()
    return np.array(trunc), np.array(lin), hp, a


def _ratio(errors, F):
    """Per-state mean of E_i^2 (coherent accumulation) over that of the white model's
    P_ii, after a burn-in of 10 % of the series."""
    E, P = np.zeros(12), np.zeros((12, 12))
    coh, white = np.zeros(12), np.zeros(12)
    burn = len(errors) // 10
    for k, e in enumerate(errors):
        E = F @ E + e
        P = F @ P @ F.T + np.outer(e, e)
        if k >= burn:
            coh += E**2
            white += np.diag(P)
    return coh / np.maximum(white, 1e-300)


def main(argv=None) -> None:
    import scipy.linalg

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="Waypoint")
    p.add_argument("--suite", default="thesis")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--steps", type=int, default=0, help="control steps (0: full episode)")
    args = p.parse_args(argv)
    names = ("x", "dx", "y", "dy", "z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
    runs = [_series(args.task, args.suite, seed, args.steps) for seed in range(args.seeds)]
    hp, a = runs[0][2], runs[0][3]
    F = scipy.linalg.expm(a * hp)
    for label, pick in (("truncation", 0), ("linear model", 1)):
        r = np.mean([_ratio(run[pick], F) for run in runs], axis=0)
        print(f"{label}: ratio coherent / white per state (mean of {args.seeds} seeds)")
        print("  " + " ".join(f"{n}={v:.3g}" for n, v in zip(names, r)))
        taus = []
        for i in RATES:
            decay = -a[i, i] / (2.0 if a[i, i - 1] != 0.0 else 1.0)
            rho = (r[i] - 1.0) / ((r[i] + 1.0) * np.exp(-decay * hp))
            taus.append(0.0 if rho <= 0.0 else float("inf") if rho >= 1.0
                        else -hp / np.log(rho))
        print("  tau [s] per rate: " + " ".join(f"{names[i]}={t:.3g}"
                                                for i, t in zip(RATES, taus)))


if __name__ == "__main__":
    main()
