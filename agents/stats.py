"""Means with percentile-bootstrap 95 % CIs (and the bootstrap-t where the values are
skewed), grouping, the paired price of estimation, and the mean NIS a chi-square gate
leaves (:func:`gated_nis_mean`)."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from agents.evaluate import METRICS

N_BOOT = 2000


def bootstrap_ci(values, rng: np.random.Generator, n_boot: int = N_BOOT,
                 level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean of the finite values and the percentile bootstrap CI
    (resampling the values with replacement ``n_boot`` times). NaN if none is finite;
    a single value gives a zero-width interval."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if x.size == 1:
        return mean, mean, mean
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    means = x[idx].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return mean, float(lo), float(hi)


def bootstrap_t_ci(values, rng: np.random.Generator, n_boot: int = N_BOOT,
                   level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean of the finite values and its studentized (bootstrap-t)
    CI, ``[m - q_hi se, m - q_lo se]`` with ``se = s / sqrt(n)`` and q the quantiles of
    ``t* = (m* - m) / se*`` over ``n_boot`` resamples (Efron and Tibshirani, *An
    Introduction to the Bootstrap*, 1993, section 12.5; second-order accurate, Hall 1988).

    Why it exists: the per-episode NEES at rest is a right-skewed variable (a mean of a
    few chi-square draws), and for n = 20 such values the percentile interval of
    :func:`bootstrap_ci` is too short on the long tail's side: it covers a known mean
    of 1 in about 91-92 % of samples where this one covers about 95 % (README
    *Consistency*; ``scripts/bootstrap_coverage.py``). Meant for n of about 10 or more:
    for a handful of values the resampled se can be near 0 and the interval wild. NaN if
    none is finite; one value or values that are all equal give a zero-width interval.
    A resample of one repeated value has t* = +-inf (se* = 0), so a sample whose spread
    rests on one or two values can get an infinite end: the honest answer there. The
    quantiles are order statistics (``inverted_cdf``), which the infinities need."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    se = float(x.std(ddof=1)) / math.sqrt(x.size) if x.size > 1 else 0.0
    if se == 0.0:
        return mean, mean, mean
    xb = x[rng.integers(0, x.size, size=(n_boot, x.size))]
    se_b = xb.std(axis=1, ddof=1) / math.sqrt(x.size)
    diff = xb.mean(axis=1) - mean
    spread = se_b > 1e-9 * se  # else one repeated value: its std is rounding, t* is +-inf
    t = np.where(spread, diff / np.where(spread, se_b, 1.0),
                 np.where(diff == 0.0, 0.0, np.copysign(np.inf, diff)))
    a = (1.0 - level) / 2.0
    q_lo, q_hi = np.quantile(t, [a, 1.0 - a], method="inverted_cdf")
    return mean, mean - float(q_hi) * se, mean - float(q_lo) * se


def interval_coverage(draw, interval, truth: float, reps: int,
                      rng: np.random.Generator) -> tuple[float, float, float]:
    """How often ``interval(sample, rng)`` (a function like :func:`bootstrap_ci`) covers
    the known ``truth`` over ``reps`` samples ``draw(rng)``: (covered, truth below the
    low end, truth above the high end) as fractions of ``reps``. A 95 % interval should
    give 0.95 (binomial standard error sqrt(0.95 * 0.05 / reps)). The samples and the
    resampling draw from two Generators spawned from ``rng``, so intervals measured from
    equal seeds see the same samples."""
    draws, boots = rng.spawn(2)
    inside = below = 0
    for _ in range(reps):
        _, lo, hi = interval(draw(draws), boots)
        below += truth < lo
        inside += lo <= truth <= hi
    return inside / reps, below / reps, (reps - inside - below) / reps


def group_keys(rows: list[dict], metrics=METRICS) -> list[str]:
    """The non-metric, non-seed columns, in first-seen order (``metrics``: more metric
    columns besides evaluate's)."""
    skip = set(METRICS) | set(metrics) | {"seed", "steps"}
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in skip and k not in keys:
                keys.append(k)
    return keys


def summarize(rows: list[dict], seed: int = 0, metrics=METRICS) -> list[dict]:
    """One row per group: the keys, ``n`` and ``<metric>``, ``<metric>_lo``,
    ``<metric>_hi`` for each metric. The bootstrap Generator is seeded by ``seed``."""
    keys = group_keys(rows, metrics)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[tuple(r.get(k) for k in keys)].append(r)
    rng = np.random.default_rng(seed)
    out = []
    for gk, members in groups.items():
        row = dict(zip(keys, gk))
        row["n"] = len(members)
        for m in metrics:
            mean, lo, hi = bootstrap_ci([r[m] for r in members], rng)
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = mean, lo, hi
        out.append(row)
    return out


def price_of_estimation(rows: list[dict], seed: int = 0, metrics=METRICS,
                        acting: str = "filtered", reference: str = "truth") -> list[dict]:
    """Paired differences metric(``acting``) - metric(``reference``) per seed, for every
    group that has both observation sources; mean and bootstrap CI of the difference."""
    keys = [k for k in group_keys(rows) if k != "observation"]
    by: dict[tuple, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        by[tuple(r.get(k) for k in keys)][r["observation"]][r["seed"]] = r
    rng = np.random.default_rng(seed + 1)
    out = []
    for gk, per_obs in by.items():
        if acting not in per_obs or reference not in per_obs:
            continue
        common = sorted(set(per_obs[acting]) & set(per_obs[reference]))
        if not common:
            continue
        row = dict(zip(keys, gk))
        row["n"] = len(common)
        for m in metrics:
            d = [per_obs[acting][s][m] - per_obs[reference][s][m] for s in common]
            mean, lo, hi = bootstrap_ci(d, rng)
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = mean, lo, hi
        out.append(row)
    return out


def gated_nis_mean(dof: int, probability: float) -> float:
    """E[chi2_k | chi2_k < c] / k for c the chi-square(k) ``probability`` quantile: the
    mean NIS per dof of the samples a consistent filter's gate accepts. From
    x f_k(x) = k f_{k+2}(x) (the chi-square densities), E[chi2_k ; chi2_k < c] =
    k F_{k+2}(c), so the mean is F_{k+2}(c) / F_k(c) = F_{k+2}(c) / probability."""
    from scipy.stats import chi2

    if dof < 1 or not 0.0 < probability < 1.0:
        raise ValueError(f"gated_nis_mean: dof {dof!r} must be >= 1 and probability "
                         f"{probability!r} in (0, 1)")
    return float(chi2.cdf(chi2.ppf(probability, dof), dof + 2) / probability)
