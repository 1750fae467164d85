"""A fixed-gain estimate of a still quantity read on a quantised grid: how consistent the
``complementary``'s interval reading (:meth:`~kambara_env.fusion.complementary.
ComplementaryFilter._interval`) is, by where the truth sits on the grid (README
*Consistency*).

The truth x is constant, read as z = Delta round((x + n) / Delta), n ~ N(0, sigma^2),
sigma = Delta / 4 (the TCM2's roll and pitch: 0.05 deg on a 0.2 deg grid). A scalar
first-order filter with the fixed gain K runs the complementary's update on it: the
interval moments of :func:`estimators.quantised.truncated_moments` from the prior
N(x_hat, P), s = P + sigma^2, the correction K m (m the conditional-mean innovation), and
P+ = P - 2 c K P + K^2 c s, c = 1 - v (the scalar form of its Joseph update with the gain
K c and R' = R + S' - S). Printed: the mean over the runs of e^2 / P after ``--steps``
samples, for the truth at 0, 1/4 and 1/2 of a step from a grid point and uniform on the
grid, per gain. The env's level vehicle has roll = pitch = 0 exactly, a grid point.

    python scripts/quantised_grid.py --gains 0.02 0.095 0.3
    python scripts/quantised_grid.py --gains 1e-4 --startup --steps 600   # derived gains
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from estimators.quantised import truncated_moments  # noqa: E402

DELTA, SIGMA, P0 = 1.0, 0.25, 0.3**2


@numba.njit(cache=False)
def _runs(x, x_hat, noise, gain0, white, startup):
    """Each run's e^2 / P after ``noise.shape[1]`` samples (the module docstring); with
    ``white`` the complementary's default reading instead, the step as white noise:
    x_hat += K y, P+ = (1 - K)^2 P + K^2 (sigma^2 + Delta^2 / 12); with ``startup`` the
    k-th sample's gain is max(K, 1 / k), the complementary's expanding-memory start of a
    first-order channel (:func:`~kambara_env.fusion.complementary.startup_gains`)."""
    n_runs, steps = noise.shape
    out = np.empty(n_runs)
    for r in range(n_runs):
        xh, p = x_hat[r], P0
        for k in range(steps):
            gain = max(gain0, 1.0 / (k + 1)) if startup else gain0
            z = DELTA * np.round((x[r] + SIGMA * noise[r, k]) / DELTA)
            s = p + SIGMA * SIGMA
            sd = np.sqrt(s)
            y = z - xh
            if white:
                xh += gain * y
                p = (1.0 - gain) ** 2 * p + gain * gain * (SIGMA * SIGMA + DELTA**2 / 12)
                continue
            m, v, ok = truncated_moments((y - 0.5 * DELTA) / sd, (y + 0.5 * DELTA) / sd)
            if not ok:  # the interval model not applied: the white reading
                m, v = y / sd, 0.0
            c = 1.0 - v
            xh += gain * sd * m
            p = p - 2.0 * c * gain * p + gain * gain * c * s
        out[r] = (xh - x[r]) ** 2 / p
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gains", type=float, nargs="+", default=[0.02, 0.095, 0.3])
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--white", action="store_true",
                    help="the white reading (quantisation: white) instead of the interval")
    ap.add_argument("--startup", action="store_true",
                    help="the k-th sample's gain max(gain, 1/k) (the expanding-memory start)")
    a = ap.parse_args(argv)
    if a.runs < 2 or a.steps < 1 or not all(0.0 < g < 1.0 for g in a.gains):
        ap.error(f"--runs {a.runs} >= 2, --steps {a.steps} >= 1 and --gains {a.gains} "
                 "in (0, 1) expected")
    rng = np.random.default_rng(0)
    print(f"{a.runs} runs x {a.steps} samples, sigma = Delta/4, "
          f"{'white' if a.white else 'interval'} reading"
          f"{', gain max(K, 1/k)' if a.startup else ''}; mean e^2/P (95 % CI)")
    print("| gain | truth at 0 | 1/4 | 1/2 | uniform |")
    print("|---|---|---|---|---|")
    for gain in a.gains:
        cells = []
        for off in (0.0, 0.25, 0.5, None):
            x = DELTA * (rng.uniform(size=a.runs) if off is None else np.full(a.runs, off))
            x_hat = x + np.sqrt(P0) * rng.standard_normal(a.runs)
            r = _runs(x, x_hat, rng.standard_normal((a.runs, a.steps)), gain, a.white, a.startup)
            half = 1.96 * r.std() / np.sqrt(a.runs)
            cells.append(f"{r.mean():.3f} +- {half:.3f}")
        print(f"| {gain:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
