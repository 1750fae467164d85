"""Means with percentile-bootstrap 95 % CIs, grouping, and the paired price of estimation."""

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
