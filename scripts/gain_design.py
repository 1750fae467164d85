"""The design process noise of the ``complementary``'s steady-state gains
(``gains: steady_state``, :mod:`kambara_env.fusion.steady_gains`): the white acceleration
density per degree of freedom that its own predict adds along fault-free PID manoeuvres.

It runs the ``complementary`` with :data:`~kambara_env.fusion.settings.
COMPLEMENTARY_DERIVED`'s noise (``--gains fixed``: the hand-set gains; the model error's
Q depends on the estimate only, not on how it is corrected) over full seeded episodes of
each task under PID and records every predict's model-error covariance
(:func:`~kambara_env.fusion.model_error.model_error_covariance`, coherence included).
Printed per (task, suite) and over all of them: q_i = sum Q[rate_i, rate_i] / sum dt, the
time-mean density [unit^2 / s^3] (the rate variance the filter adds per second, the
quantity a channel's white-acceleration model is specified by), per degree of freedom
x, y, z, roll, pitch, heading; and the maximum over the episodes of the per-episode
means. Nothing here reads the filter's NEES.

    OPENBLAS_NUM_THREADS=1 python scripts/gain_design.py --seeds 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

DOF = ("x", "y", "z", "roll", "pitch", "heading")


def record(task: str, suite: str, seed: int, gains: str) -> np.ndarray:
    """(6,) the time-mean model-error density of one full PID episode (module docstring)."""
    from consistency import episode

    import kambara_env.fusion.complementary as comp
    from kambara_env.fusion.settings import COMPLEMENTARY_DERIVED

    sums, total = np.zeros(6), [0.0]
    original = comp.model_error_covariance

    def recording(x, u, c, a, b, h_plant, h, own_rk4, linear, fac, n):
        Q = original(x, u, c, a, b, h_plant, h, own_rk4, linear, fac, n)
        sums[:] += np.diag(Q)[1:12:2]
        total[0] += h
        return Q

    comp.model_error_covariance = recording
    try:
        episode(task, suite, "pid", "complementary", seed, 0,
                config=dict(COMPLEMENTARY_DERIVED, gains=gains))
    finally:
        comp.model_error_covariance = original
    return sums / total[0]


def main(argv=None) -> int:
    from consistency import SUITES, TASKS

    from kambara_env.fusion.steady_gains import GAINS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--suites", nargs="+", default=list(SUITES))
    ap.add_argument("--gains", default="fixed", choices=GAINS)
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error(f"--seeds {a.seeds}: expected >= 1")
    print(f"time-mean model-error density q [unit^2/s^3] under PID, seeds 0..{a.seeds - 1}, "
          f"full episodes, gains {a.gains}")
    print("| task | suite | " + " | ".join(DOF) + " |")
    print("|---|---|" + "---|" * len(DOF))
    every = []
    for task in a.tasks:
        for suite in a.suites:
            q = np.array([record(task, suite, s, a.gains) for s in range(a.seeds)])
            every.append(q)
            print(f"| {task} | {suite} | " + " | ".join(f"{v:.3g}" for v in q.mean(0)) + " |",
                  flush=True)
    allq = np.concatenate(every)
    print("| all | mean | " + " | ".join(f"{v:.3g}" for v in allq.mean(0)) + " |")
    print("| all | max episode | " + " | ".join(f"{v:.3g}" for v in allq.max(0)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
