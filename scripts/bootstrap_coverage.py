"""Coverage of 95 % bootstrap intervals of a mean of n = 20 skewed values (issue 11 s3).

The consistency table's CIs are over 20 episodes, and an episode's NEES/dof at rest is a
right-skewed variable (a mean of a few chi-square draws; README *Consistency*). This
measures how often each interval covers a mean known to be 1:

* ``chi2(k)/k``: n draws of chi-square(k) / k (mean 1, variance 2/k, skewness
  sqrt(8/k)); k = 11 has the per-episode dispersion measured at rest (DepthHeading and
  StationKeeping, thesis suite, 200 seeds each: sd 0.43-0.50, skewness 0.9-1.1);
* ``--pool DIR/episodes.csv`` (written by ``scripts/consistency.py --out DIR``): each
  cell's per-episode ``nees_obs`` divided by its mean is the population, n values drawn
  from it with replacement.

Intervals: ``percentile`` (``agents.stats.bootstrap_ci``, the table's), ``BCa``
(``scipy.stats.bootstrap(method="BCa")``), ``bootstrap-t``
(``agents.stats.bootstrap_t_ci``); 2000 resamples each. Each row prints the covered
fraction and how often 1 lay below the interval / above it (binomial standard error of a
0.95 coverage over ``--reps`` samples: sqrt(0.95 * 0.05 / reps), 0.005 for 2000)::

    OPENBLAS_NUM_THREADS=1 python scripts/bootstrap_coverage.py --reps 2000
    python scripts/bootstrap_coverage.py --pool /tmp/pool/episodes.csv
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DOFS = (1, 2, 5, 11)


def bca_ci(values, rng, n_boot: int = 2000, level: float = 0.95):
    """(mean, low, high): scipy's bias-corrected and accelerated bootstrap interval."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=np.float64)
    ci = bootstrap((x,), np.mean, n_resamples=n_boot, confidence_level=level,
                   method="BCa", vectorized=True, random_state=rng).confidence_interval
    return float(x.mean()), float(ci.low), float(ci.high)


def intervals():
    from agents.stats import bootstrap_ci, bootstrap_t_ci

    return {"percentile": bootstrap_ci, "BCa": bca_ci, "bootstrap-t": bootstrap_t_ci}


def pools(path: str, min_size: int = 50) -> dict[str, np.ndarray]:
    """Each cell's per-episode ``nees_obs`` of ``episodes.csv``, scaled to mean 1."""
    cells: dict[str, list[float]] = defaultdict(list)
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            key = " / ".join(row[k] for k in ("task", "suite", "controller", "estimator"))
            cells[key].append(float(row["nees_obs"]))
    out = {}
    for key, vals in cells.items():
        if len(vals) < min_size:
            raise SystemExit(f"--pool {path}: cell {key} has {len(vals)} episodes; "
                             f"expected >= {min_size} for a population")
        v = np.asarray(vals)
        out[f"{key} ({len(v)} episodes)"] = v / v.mean()
    return out


def main(argv=None) -> int:
    from agents.stats import interval_coverage

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20, help="values per sample (episodes)")
    ap.add_argument("--reps", type=int, default=2000, help="samples per case")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pool", action="append", default=[], metavar="EPISODES_CSV")
    a = ap.parse_args(argv)
    if a.n < 2 or a.reps < 1:
        ap.error(f"--n {a.n} must be >= 2 and --reps {a.reps} >= 1")
    cases = {f"chi2({k})/{k}": (lambda r, k=k: r.chisquare(k, a.n) / k) for k in DOFS}
    for path in a.pool:
        for key, pop in pools(path).items():
            cases[key] = lambda r, pop=pop: r.choice(pop, a.n)
    names = intervals()
    print(f"n = {a.n}, {a.reps} samples per case, seed {a.seed}; covered (1 below the "
          "interval / above it)")
    print("| case | " + " | ".join(names) + " |\n|---|" + "---|" * len(names))
    for case, draw in cases.items():
        cols = []
        for interval in names.values():
            rng = np.random.default_rng(a.seed)
            cov, below, above = interval_coverage(draw, interval, 1.0, a.reps, rng)
            cols.append(f"{cov:.3f} ({below:.3f} / {above:.3f})")
        print(f"| {case} | " + " | ".join(cols) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
