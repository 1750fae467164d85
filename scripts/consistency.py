"""Filter consistency: NEES and NIS per degree of freedom with 95 % bootstrap CIs.

For every (task, sensor suite, controller, estimator) it runs seeded fault-free episodes
and prints, per cell, the mean over episodes of

* ``nees_obs``: e_o' P_oo^-1 e_o / n_o over the observable states (all but x, y with the
  ``thesis`` suite, whose x, y no sensor reads; all 12 with ``positioning``),
* ``nees_all``: e' P^-1 e / 12 over all 12 states (``agents.evaluate``'s ``nees``),
* ``nis``: the NIS per dof of the accepted samples (``info["nis"] / info["nis_dof"]``),
* ``nis_all``: the NIS per dof of every sample, the gated ones included
  (``info["nis_all"] / info["nis_all_dof"]``): the textbook statistic (Bar-Shalom, Li,
  Kirubarajan 2001, *Estimation with Applications to Tracking and Navigation*, 5.4.2:
  the innovations of a consistent filter, all of them, are N(0, S)). The accepted
  samples' mean is below 1 by construction: a gate at the chi-square(k) quantile c
  keeps E[chi2_k | chi2_k < c] / k = P(chi2_{k+2} < c) / P(chi2_k < c)
  (:func:`agents.stats.gated_nis_mean`; 0.9984 for k = 1, 0.9993 for k = 3 at the default
  ``gate_probability`` 0.9999),

each with the percentile bootstrap CI of ``agents.stats.bootstrap_ci`` over episodes,
and for ``nees_obs``, ``nis`` and ``nis_all`` (the issue's goals) also the bootstrap-t CI of
``agents.stats.bootstrap_t_ci`` (the per-episode NEES is right-skewed, and for 20
episodes the percentile CI covers a known mean in about 92 % of samples, the bootstrap-t
in about 95 %: ``scripts/bootstrap_coverage.py``, README *Consistency*);
``--per-state`` adds the mean of e_i^2 / P_ii per state (the diagnosis of which state
is pessimistic or overconfident), ``--trace`` the per-seed values, the NEES/dof at a few
steps of the episode and how far the true state moved. A consistent filter has all three
near 1. After the table it prints how many cells meet the goal (mean in [0.8, 1.25],
CI holding 1) with each interval, judged on the unrounded values (the NIS goal on both
NIS columns). ``--out DIR`` also
writes ``DIR/episodes.csv`` (one row per episode: the four values and e_i^2 / P_ii per
state) and ``DIR/table.md`` (the table and that verdict), built in a partial folder and
renamed when complete.

Run from the checkout root::

    OPENBLAS_NUM_THREADS=1 python scripts/consistency.py --seeds 5 --steps 300
    python scripts/consistency.py --tasks Waypoint --suites positioning --controllers pid \
        --estimators kf --seeds 3 --per-state

``--steps 0`` runs full episodes. The controllers act on the filtered observation.

The diagnosis by elimination (README, *Consistency*) uses four more options:
``--diagnose`` prints step (a), the matched-model runs of :mod:`agents.consistency`
(the plant is the ``kf``'s own model, with and without its process noise, from the
default and from a tenfold smaller attitude P0); ``--sensor-set compass.resolution_deg=0``
(repeatable) changes one sensor of the suite (step b: the real sensors one at a time),
``--first compass`` lists one sensor first (samples of equal time stamps are fused in
suite order);
``--q 1e-12 1e-12`` takes the process noise away (step c: the real plant has none at rest)::

    python scripts/consistency.py --diagnose --seeds 10
    python scripts/consistency.py --tasks StationKeeping --suites thesis --controllers zero \
        --estimators kf --q 1e-12 1e-12 --sensor-set compass.resolution_deg=0 --per-state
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


def episode(task, suite, controller, estimator, seed, steps, config=None,
            overrides=None, first=None, trace=None):
    """(nees_obs, nees_all, nis, nis_all, per-state e_i^2/P_ii) means over one episode
    (``nis`` over the accepted samples, ``nis_all`` over all of them). A list
    ``trace`` gets ``(nees_obs per step, max_t |x(t) - x(0)|, the start depth, the
    initial estimate's error / its std)`` appended: when in the episode the NEES is what
    it is, whether the true state moved at all, and how the episode started."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.registry import make_controller

    sensors = suite if not overrides else {"include": suite, "sensors": overrides}
    if first:
        sensors = _listed_first(sensors, first)
    env = gym.make(f"Kambara-{task}-v0", sensors=sensors, estimator=estimator,
                   observation="filtered", estimator_config=config)
    ctrl = make_controller(controller, env)
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    obs_idx = [i for i in range(12) if i not in UNOBSERVABLE.get(suite, ())]
    sums, n, nis, n_nis, nis_all, n_all = np.zeros(3), 0, 0.0, 0, 0.0, 0
    per_state = np.zeros(12)
    x_start, per_step, drift = u.state.copy(), [], 0.0
    e_start = u.initial_estimate - x_start
    e_start[10] = math.remainder(e_start[10], 2 * math.pi)  # the heading's error, wrapped
    e_start /= u.initial_std
    while True:
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
        e, P = info["estimation_error"], u.estimator.P
        eo = e[obs_idx]
        per_step.append(eo @ np.linalg.solve(P[np.ix_(obs_idx, obs_idx)], eo) / len(obs_idx))
        drift = max(drift, float(np.max(np.abs(u.state - x_start))))
        sums[0] += per_step[-1]
        sums[1] += e @ np.linalg.solve(P, e) / 12
        per_state += e**2 / np.diag(P)
        n += 1
        if info["nis_dof"] and math.isfinite(info["nis"]):
            nis += info["nis"] / info["nis_dof"]
            n_nis += 1
        if info["nis_all_dof"] and math.isfinite(info["nis_all"]):
            nis_all += info["nis_all"] / info["nis_all_dof"]
            n_all += 1
        if terminated or truncated or (steps and n >= steps):
            break
    env.close()
    if trace is not None:
        trace.append((np.asarray(per_step), drift, float(x_start[4]), e_start))
    return (sums[0] / n, sums[1] / n, nis / max(n_nis, 1), nis_all / max(n_all, 1),
            per_state / n)


TRACE_STEPS = (1, 5, 20, 50, 100, 200, 400, 600, 1200, 1800)
"""The steps at which ``--trace`` prints the NEES/dof (mean over the cell's seeds)."""


def _print_trace(res, traces) -> None:
    """``--trace``: per seed the episode's NEES/dof, the mean over seeds at
    :data:`TRACE_STEPS`, the largest move of the true state, the mean square of the
    initial error in units of its std (1 in expectation), and the episode's NEES/dof's
    rank correlation with the start depth and its correlation with its first and last
    steps' values."""
    from scipy.stats import spearmanr

    print("  per seed NEES/dof:", " ".join(f"{r[0]:.2f}" for r in res))
    n = min(len(t[0]) for t in traces)
    steps = [k for k in TRACE_STEPS if k <= n]
    means = np.mean([t[0][:n] for t in traces], axis=0)
    print("  NEES/dof at step " + ", ".join(f"{k}: {means[k - 1]:.2f}" for k in steps)
          + f"; max |x(t) - x(0)| over the episodes {max(t[1] for t in traces):.3g}")
    ep = np.array([r[0] for r in res])
    e0 = np.array([t[3] for t in traces])
    first, last = np.array([t[0][0] for t in traces]), np.array([t[0][-1] for t in traces])
    rho = spearmanr(ep, [t[2] for t in traces])[0] if len(ep) > 2 else math.nan
    print(f"  start: (error / std)^2 {np.mean(e0**2):.3f} (per state "
          + " ".join(f"{v:.2f}" for v in np.mean(e0**2, axis=0))
          + f"); Spearman(NEES/dof, start depth) {rho:+.3f}; correlation with the first "
          f"step's {_corr(ep, first):+.2f}, the last step's {_corr(ep, last):+.2f}")


def _corr(a, b) -> float:
    """Pearson's correlation, NaN for fewer than 3 values."""
    return float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 else math.nan


def _sensor_sets(items):
    """``["compass.resolution_deg=0", ...]`` -> ``{"compass": {"resolution_deg": 0.0}}``."""
    import yaml

    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, field = key.partition(".")
        if not (sep and dot and name and field):
            raise SystemExit(f"--sensor-set {item!r}: expected SENSOR.KEY=VALUE")
        out.setdefault(name, {})[field] = yaml.safe_load(value)
    return out


def _entries(items) -> dict:
    """``["thrust_direction=off", "q_linear=4e-4"]`` -> their mapping (numbers where
    they parse as one)."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not (sep and key):
            raise SystemExit(f"--config {item!r}: expected KEY=VALUE")
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def _listed_first(suite, name: str) -> dict:
    """The suite as a mapping with sensor ``name`` first: samples with the same time
    stamp are fused in suite order (the kf's heading transient, README)."""
    from kambara_env._config import load_yaml_mapping
    from kambara_env.sensors.suite import _load, resolve_config

    cfg = suite if isinstance(suite, dict) else load_yaml_mapping(resolve_config(suite))
    noise_scale, specs = _load(cfg, "consistency.py")
    if name not in specs:
        raise SystemExit(f"--first {name!r}: the suite has {list(specs)}")
    order = [name] + [k for k in specs if k != name]
    return {"noise_scale": noise_scale, "sensors": {k: specs[k][0] for k in order}}


def diagnose(seeds: int, duration_s: float = 10.0) -> None:
    """Step (a): per-state e_i^2 / P_ii of the matched-model runs, mean over the
    control steps and ``seeds`` seeds (:func:`agents.consistency.matched_model_run`)."""
    from agents.consistency import matched_model_run
    from kambara_env.fusion.estimation import EstimatorSettings

    small = list(EstimatorSettings().initial_std)
    for i in (6, 8, 10):
        small[i] *= 0.1
    print(f"matched model, {seeds} seeds x {duration_s} s; per state e^2/P "
          "(x dx y dy z dz phi dphi theta dtheta psi dpsi) and NEES/dof")
    for suite in SUITES:
        for p0 in ("default", "small"):
            st = EstimatorSettings(initial_std=tuple(small)) if p0 == "small" else None
            for scale in (1.0, 0.0):
                runs = [matched_model_run(suite, s, duration_s, scale, st)
                        for s in range(seeds)]
                ratio = np.mean([r[1].mean(axis=0) for r in runs], axis=0)
                nees = np.mean([r[0].mean() for r in runs]) / 12
                print(f"  {suite:11s} P0 {p0:7s} plant Q x{scale:.0f}: "
                      + " ".join(f"{v:.2f}" for v in ratio) + f" | {nees:.2f}", flush=True)


def _config_for(estimator, a, config):
    """The estimator_config of one estimator: with ``--derived``, the ``complementary``
    gets :data:`~kambara_env.fusion.settings.COMPLEMENTARY_DERIVED` (its counterpart of
    ``DERIVED``) with the ``--q`` / ``--config`` entries over it."""
    if not (a.derived and estimator == "complementary"):
        return config
    from kambara_env.fusion.settings import COMPLEMENTARY_DERIVED

    out = dict(COMPLEMENTARY_DERIVED)
    if a.q is not None:
        out.update(q_linear=a.q[0], q_angular=a.q[1])
    out.update(_entries(a.config))
    return out


def _cell(values, rng, interval=None):
    """``"mean [low, high]"`` with ``interval`` (default the percentile bootstrap)."""
    from agents.stats import bootstrap_ci

    mean, lo, hi = (interval or bootstrap_ci)(values, rng)
    return f"{mean:.2f} [{lo:.2f}, {hi:.2f}]"


HEADER = ("| task | suite | controller | estimator | NEES/dof observable | bootstrap-t "
          "| NEES/dof all 12 | NIS/dof accepted | bootstrap-t | NIS/dof all samples "
          "| bootstrap-t |\n|---|---|---|---|---|---|---|---|---|---|---|")
"""The table's head: each mean with its percentile CI; the goal's with the bootstrap-t
CI too."""


def _intervals(res, rng, rng_t) -> dict[str, tuple[float, float, float]]:
    """One cell's (mean, low, high) from its episodes' (nees_obs, nees_all, nis,
    nis_all, ...): the percentile CI of all four and the bootstrap-t CI (``*_t``) of the
    goal's three. The bootstrap-t draws from its own Generator, and ``nis_all``'s come
    last from both, so the other columns read as they did before these were added."""
    from agents.stats import bootstrap_ci, bootstrap_t_ci

    out = {k: bootstrap_ci([r[i] for r in res], rng)
           for i, k in enumerate(("nees_obs", "nees_all", "nis"))}
    out.update({f"{k}_t": bootstrap_t_ci([r[i] for r in res], rng_t)
                for i, k in ((0, "nees_obs"), (2, "nis"))})
    out["nis_all"] = bootstrap_ci([r[3] for r in res], rng)
    out["nis_all_t"] = bootstrap_t_ci([r[3] for r in res], rng_t)
    return out


def _row(iv) -> str:
    """The table's columns of one cell, in :data:`HEADER`'s order."""
    return " | ".join(f"{m:.2f} [{lo:.2f}, {hi:.2f}]" for m, lo, hi in
                      (iv[k] for k in ("nees_obs", "nees_obs_t", "nees_all", "nis", "nis_t",
                                       "nis_all", "nis_all_t")))


GOAL = (0.8, 1.25)
"""Issue 11 section 3's goal: the mean in this range and its 95 % CI holding 1."""


def _verdict(cells: list[tuple[str, dict]]) -> list[str]:
    """How many cells meet :data:`GOAL` per quantity and interval, judged on the unrounded
    values (a printed 1.00 can be 0.9987), and the misses with their unrounded CIs."""
    lines, n = [], len(cells)
    for key, name in (("nees_obs", "NEES/dof observable"), ("nis", "NIS/dof accepted"),
                      ("nis_all", "NIS/dof all samples")):
        counts, misses = [], []
        for suffix, label in (("", "percentile"), ("_t", "bootstrap-t")):
            miss = [(cell, iv[key + suffix]) for cell, iv in cells
                    if not (GOAL[0] <= iv[key + suffix][0] <= GOAL[1]
                            and iv[key + suffix][1] <= 1.0 <= iv[key + suffix][2])]
            counts.append(f"{n - len(miss)} of {n} with the {label} CI")
            misses += [f"  missed ({label}): {cell} {m:.4f} [{lo:.4f}, {hi:.4f}]"
                       for cell, (m, lo, hi) in miss]
        lines += [f"goal (mean in [{GOAL[0]}, {GOAL[1]}], CI holding 1, unrounded), "
                  f"{name}: " + ", ".join(counts), *misses]
    return lines


def _write_out(out: str, table: list[str], episodes: list[list]) -> Path:
    """``out/table.md`` and ``out/episodes.csv``, built in a partial folder and renamed
    when complete (an existing run is never overwritten: ``out-2``, ...)."""
    import csv
    import io

    from kambara_env._io import partial_dir, publish_dir
    from kambara_env.vehicle.dynamics import STATE_NAMES

    part = partial_dir(out)
    (part / "table.md").write_text("\n".join(table) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "suite", "controller", "estimator", "seed", "nees_obs", "nees_all",
                "nis", "nis_all", *(f"ratio_{n}" for n in STATE_NAMES)])
    w.writerows(episodes)
    (part / "episodes.csv").write_text(buf.getvalue())
    return publish_dir(part, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=SUITES)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="the seeds are first-seed .. first-seed + seeds - 1")
    ap.add_argument("--steps", type=int, default=0, help="steps per episode (0: full)")
    ap.add_argument("--per-state", action="store_true")
    ap.add_argument("--q", type=float, nargs=2, metavar=("Q_LINEAR", "Q_ANGULAR"),
                    help="estimator_config q_linear, q_angular (default: the settings')")
    ap.add_argument("--config", action="append", default=[], metavar="KEY=VALUE",
                    help="an estimator_config entry, e.g. thrust_direction=consider or "
                         "q_linear=1e-6 (repeatable; the default is LEGACY's, q = 4e-4)")
    ap.add_argument("--derived", action="store_true",
                    help="the consistent tuning kambara_env.fusion.settings.DERIVED (q floor, "
                         "thrust direction linearised, accelerometer coupling at the model; "
                         "COMPLEMENTARY_DERIVED for the complementary); "
                         "--q and --config entries override it")
    ap.add_argument("--sensor-set", action="append", default=[], metavar="SENSOR.KEY=VALUE",
                    help="change one key of one sensor of the suite (repeatable)")
    ap.add_argument("--first", metavar="SENSOR",
                    help="list this sensor first in the suite (fused first at equal times)")
    ap.add_argument("--trace", action="store_true",
                    help="print per-seed values, NEES/dof over the episode and the truth's move")
    ap.add_argument("--out", metavar="DIR",
                    help="also write DIR/table.md and DIR/episodes.csv (per-episode values)")
    ap.add_argument("--diagnose", action="store_true",
                    help="print the matched-model runs (step a) and exit")
    a = ap.parse_args(argv)
    if a.seeds < 1 or a.steps < 0 or a.first_seed < 0:
        ap.error(f"--seeds {a.seeds} must be >= 1, --steps {a.steps} >= 0 and "
                 f"--first-seed {a.first_seed} >= 0")
    if a.diagnose:
        diagnose(a.seeds)
        return 0
    overrides = _sensor_sets(a.sensor_set)
    rng, rng_t = np.random.default_rng(0), np.random.default_rng(1)
    from kambara_env.fusion.settings import DERIVED

    config = dict(DERIVED) if a.derived else {}
    if a.q is not None:
        config.update(q_linear=a.q[0], q_angular=a.q[1])
    config.update(_entries(a.config))
    config = config or None
    print(f"seeds {a.first_seed}..{a.first_seed + a.seeds - 1}, "
          f"steps per episode: {a.steps or 'full'}, "
          f"estimator_config {config or 'default'}"
          + (f" (complementary: {_config_for('complementary', a, config)})"
             if "complementary" in a.estimators and a.derived else ""))
    table, episodes, cells = [HEADER], [], []
    print(HEADER)
    for task in a.tasks:
        for suite in a.suites:
            for ctrl in a.controllers:
                for est in a.estimators:
                    traces: list = []
                    seeds = range(a.first_seed, a.first_seed + a.seeds)
                    res = [episode(task, suite, ctrl, est, s, a.steps,
                                   _config_for(est, a, config), overrides, a.first, traces)
                           for s in seeds]
                    iv = _intervals(res, rng, rng_t)
                    cells.append((f"{task} / {suite} / {ctrl} / {est}", iv))
                    table.append(f"| {task} | {suite} | {ctrl} | {est} | " + _row(iv) + " |")
                    print(table[-1], flush=True)
                    episodes += [[task, suite, ctrl, est, s, *r[:4], *r[4]]
                                 for s, r in zip(seeds, res, strict=True)]
                    if a.per_state:
                        ps = np.mean([r[4] for r in res], axis=0)
                        print("  per state e^2/P:", " ".join(f"{v:.2f}" for v in ps))
                    if a.trace:
                        _print_trace(res, traces)
    verdict = _verdict(cells)
    print("\n".join(verdict))
    table += [""] + verdict
    if a.out:
        print("wrote", _write_out(a.out, table, episodes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
