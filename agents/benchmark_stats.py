"""Few-seed statistics of `kambara benchmark`, computed with rliable (Agarwal et al.,
NeurIPS 2021, "Deep RL at the edge of the statistical precipice").

The unit is a *run*: one training seed of one method, scored by the mean over the paired
evaluation episodes. Per task and method:

* the interquartile mean (IQM) over runs, ``rliable.metrics.aggregate_iqm``: scipy's
  ``trim_mean(proportiontocut=0.25)``, which drops ``floor(n / 4)`` runs at each end and
  averages the rest (no fractional weights: for 10 runs it is the mean of the middle 6);
* its 95 % percentile CI from rliable's stratified bootstrap over runs
  (``rliable.library.get_interval_estimates``; one task per call, so the strata are the
  task's runs);
* the probability of improvement over a reference method,
  ``rliable.metrics.probability_of_improvement``: the Mann-Whitney U statistic of
  ``X > Y`` over ``n m`` (ties count one half), with the CI of rliable's independent
  stratified bootstrap;
* performance profiles (the fraction of runs scoring above ``tau``) and IQM learning
  curves with CI bands.

rliable's bootstrap draws indices from numpy's *global* legacy generator
(``np.random.choice``; its ``random_state`` argument does not reach that draw), so every
call here runs inside :func:`seeded_global_rng`, which seeds it from the caller's seed and
restores the previous global state afterwards: the numbers are reproducible and nothing
else's random stream is disturbed.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np

N_REPS = 2000          # bootstrap replications (rliable's default is 50000)
CONFIDENCE = 0.95


@contextlib.contextmanager
def seeded_global_rng(seed: int):
    """Seed numpy's global legacy generator (rliable draws from it) and restore it."""
    state = np.random.get_state()  # noqa: NPY002  (rliable reads the global one)
    np.random.seed(int(seed) % 2**32)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _runs(scores) -> np.ndarray:
    """Scores of one method on one task as rliable's (n_runs, 1) matrix."""
    x = np.asarray(scores, dtype=np.float64).reshape(-1, 1)
    if x.shape[0] == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"scores {np.ravel(x).tolist()}: expected one or more finite "
                         "numbers (one per run)")
    return x


@contextlib.contextmanager
def _rliable(seed: int):
    """Seeded global generator; arch's FutureWarning about the ``random_state`` rliable
    passes on silenced."""
    with warnings.catch_warnings(), seeded_global_rng(seed):
        warnings.simplefilter("ignore", FutureWarning)
        yield


def iqm_ci(scores_by_method: dict[str, list[float]], seed: int = 0, reps: int = N_REPS
           ) -> dict[str, tuple[float, float, float]]:
    """{method: (IQM, low, high)} over the runs of one task, 95 % stratified bootstrap."""
    from rliable import library, metrics

    data = {m: _runs(v) for m, v in scores_by_method.items()}
    with _rliable(seed):
        point, interval = library.get_interval_estimates(
            data, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps,
            confidence_interval_size=CONFIDENCE)
    return {m: (float(point[m][0]), float(interval[m][0, 0]), float(interval[m][1, 0]))
            for m in data}


def probability_of_improvement(scores_x, scores_y, seed: int = 0, reps: int = N_REPS
                               ) -> tuple[float, float, float]:
    """(P(X > Y), low, high) for the runs of two methods on one task."""
    from rliable import library, metrics

    x, y = _runs(scores_x), _runs(scores_y)
    with _rliable(seed):
        point, interval = library.get_interval_estimates(
            {"poi": [x, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps, confidence_interval_size=CONFIDENCE)
    return float(point["poi"][0]), float(interval["poi"][0, 0]), float(interval["poi"][1, 0])


def performance_profile(scores_by_method: dict[str, list[float]], taus, seed: int = 0,
                        reps: int = N_REPS) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{method: (fraction of runs with score > tau for each tau, (2, n_tau) CI)}."""
    from rliable import library

    data = {m: _runs(v) for m, v in scores_by_method.items()}
    with _rliable(seed):
        prof, cis = library.create_performance_profile(
            data, np.asarray(taus, dtype=np.float64), reps=reps,
            confidence_interval_size=CONFIDENCE)
    return {m: (np.asarray(prof[m]), np.asarray(cis[m])) for m in data}


def iqm_curve(curves, seed: int = 0, reps: int = N_REPS
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(IQM, low, high) at each evaluation point of ``curves`` (n_runs, n_points): the
    IQM over runs at every point with its stratified bootstrap CI."""
    from rliable import library, metrics

    c = np.asarray(curves, dtype=np.float64)
    if c.ndim != 2 or c.size == 0 or not np.all(np.isfinite(c)):
        raise ValueError(f"learning curves of shape {c.shape}: expected a finite "
                         "(n_runs, n_points) array")
    data = {"c": c[:, None, :]}
    with _rliable(seed):
        point, interval = library.get_interval_estimates(
            data, lambda s: np.array([metrics.aggregate_iqm(s[..., j])
                                      for j in range(s.shape[-1])]),
            reps=reps, confidence_interval_size=CONFIDENCE)
    return point["c"], interval["c"][0], interval["c"][1]
