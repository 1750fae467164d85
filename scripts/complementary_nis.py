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
  set both);
* with ``--split``, each output's innovation before quantisation, nu = z_pre - h(x_prior)
  (z_pre the reading before it is rounded to its grid), split into the reading's white
  noise n and the state part nu - n (the true value and drift minus the prediction):
  nu^2 / s (the interval NIS has its mean), n^2 / r, (nu - n)^2 / s against the filter's
  H P H' / s, and 2 n (nu - n) / s, with r the white-noise variance and s = H P H' + r.
  A consistent filter has n^2 / r = 1 and (nu - n)^2 / s = H P H' / s, less the gate's
  share (it drops the largest nu, mostly noise). The noise comes from the suite's own
  normal draws (:class:`NoiseTap`), so n^2 / r is the luck of the episodes' draws.
  The state part and H P H'/s are printed once more over the samples after
  ``--settle-s`` only: at the start H P H'/s is large, so the first seconds weigh most.
  Last, every term pooled over all the accepted degrees of freedom of an episode (each
  output's mean weighted by its samples, so 200 depth, 300 accelerometer and 60 compass
  dof per second on the thesis suite), beside the gate's mean for a consistent filter's
  accepted samples pooled the same way, and the state part minus H P H'/s: the pooled
  NIS is about n^2/r plus that difference plus the cross term (as s = H P H' + r), so the
  three lines say how much of a shortfall is the draws' and how much the filter's.

It wraps the filter's update and reads the suite's drift, so it runs the Python
``complementary`` only; ``--split`` needs a suite without latency, spikes or dropouts (the
thesis suite; :func:`tap_problem`). Run from the checkout root::

    OPENBLAS_NUM_THREADS=1 python scripts/complementary_nis.py --task Waypoint \\
        --suite thesis --controller pid --seeds 20 --split
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import types
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SPLIT = ("nu^2/s", "n^2/r", "(nu-n)^2/s", "HPH'/s", "2n(nu-n)/s")


class NoiseTap:
    """Wraps ``suite.step_arrays``: each delivered sample's (true value + drift, white
    noise, reading before quantisation) in :attr:`parts`, keyed by (sensor, time).

    The true value comes from a copy of the suite run on the same nodes with no noise,
    drift or quantisation; the drift's steps and the white noise from the normals the
    suite's kernel consumed (``_add_errors``: per sample, per output, a drift normal then
    a noise normal). Checked on every sample: the reconstruction rounded to the grid is
    the delivered reading, and the normals counted are the ones the kernel used."""

    def __init__(self, suite):
        from kambara_env.sensors import _kernels as kernels

        problem = tap_problem(suite)
        if problem:
            raise ValueError(f"NoiseTap: {problem}")
        self.suite, self.k, self.parts = suite, kernels, {}
        self.step = suite.step_arrays
        suite.step_arrays = self

    def __call__(self, t0, dt, nodes, derivs, thrust, rng):
        from kambara_env.sensors.suite import SensorSuite

        s, k = self.suite, self.k
        if dt != s._dt_cache:
            s._prepare(dt)
        start = s._pos[0] if s._pos[0] + s._need[1] <= len(s._normals) else 0  # refill?
        counted, drift = s._counters[:, k.K_SAMPLES].copy(), s._drift.copy()
        clean = copy.deepcopy(s, {id(self): self})  # the copy's step_arrays: this tap
        clean.noise_scale, clean._comp[:, k.C_Q, :], clean._drift[:] = 0.0, 0.0, 0.0
        clean._comp[:, k.C_LO, :], clean._comp[:, k.C_HI, :] = -np.inf, np.inf  # unclipped
        SensorSuite.step_arrays(clean, t0, dt, nodes, derivs, thrust,
                                np.random.default_rng(0))
        n = self.step(t0, dt, nodes, derivs, thrust, rng)
        draws, pos = [], start
        for i in range(len(s.names)):
            rows = []
            for _ in range(int(s._counters[i, k.K_SAMPLES] - counted[i])):
                noise, pos = self._errors(i, drift, pos)
                rows.append((drift[i, :s._dims[i]].copy(), noise))
            draws.append(iter(rows))
        if pos != s._pos[0]:
            raise RuntimeError(f"NoiseTap: counted {pos - start} normals, the kernel used "
                               f"{s._pos[0] - start} (has the kernel's order of draws changed?)")
        for r in range(n):
            i, m = int(s.out_sensor[r]), int(s._dims[int(s.out_sensor[r])])
            dr, noise = next(draws[i])
            truth = clean.out_value[r, :m] + dr
            if s.out_valid[r]:
                pre = truth + noise
                rounded = [k._finish_component(pre[j], s._comp[i], j)[0] for j in range(m)]
                if not np.allclose(rounded, s.out_value[r, :m], rtol=0.0, atol=1e-12):
                    raise RuntimeError(f"NoiseTap: {s.names[i]} at t = {s.out_t[r]}: "
                                       f"rebuilt {rounded}, delivered {s.out_value[r, :m]}")
                self.parts[s.names[i], float(s.out_t[r])] = (truth, noise, pre)
        return n

    def _errors(self, i, drift, pos):
        """One sample's drift steps (into ``drift``) and white noise, as the kernel's."""
        s, k = self.suite, self.k
        ci, a, noise = s._comp[i], s._lvl[i, k.L_DRIFT_A], np.zeros(int(s._dims[i]))
        for j in range(len(noise)):
            qd = ci[k.C_DRIFT_Q, j]
            if qd > 0.0 or a < 1.0:
                b = a * drift[i, j]
                if qd > 0.0:
                    b, pos = b + qd * s.noise_scale * s._normals[pos], pos + 1
                lim = ci[k.C_LIMIT, j]
                drift[i, j] = min(max(b, -lim), lim) if lim > 0.0 else b
            if ci[k.C_NOISE, j] > 0.0:
                noise[j], pos = ci[k.C_NOISE, j] * s.noise_scale * s._normals[pos], pos + 1
        return noise, pos


def tap_problem(suite) -> str | None:
    """Why :class:`NoiseTap` cannot split ``suite``'s samples (a latency reorders them; a
    spike or dropout changes or drops a reading the rebuild cannot), or None."""
    from kambara_env.sensors import _kernels as k

    for i, sensor in enumerate(suite.sensors):
        for field, col in (("latency_s", k.L_LATENCY), ("spike_prob", k.L_SPIKE_P),
                           ("dropout_prob", k.L_DROP_P)):
            if suite._lvl[i, col] > 0.0:
                return (f"sensor '{sensor.name}' has {field} = {suite._lvl[i, col]:g}; "
                        "--split needs 0 (a suite such as thesis)")
    return None


def split_terms(d, y, S, z, parts) -> np.ndarray:
    """The :data:`SPLIT` terms (5, dim) of one sample: ``y``, ``S`` the filter's white
    innovation and H P H' + R, ``parts`` the tap's (truth + drift, noise, pre-rounding)."""
    from estimators.angles import wrap_angle

    truth, noise, pre = parts
    zhat = np.asarray(z, dtype=np.float64) - y
    nu, state = pre - zhat, truth - zhat
    for j in d.angle_components:
        nu[j], state[j] = wrap_angle(nu[j]), wrap_angle(state[j])
    r = d.noise_var
    s = np.diag(S) - np.diag(d.R) + r
    return np.array([nu**2 / s, noise**2 / r, state**2 / s, (s - r) / s, 2 * noise * state / s])


def episode(task: str, suite: str, controller: str, seed: int, settle_s: float,
            split: bool = False):
    """({sensor: (sum of per-output NIS (dim,), accepted samples)}, mean bias e^2/P (3,),
    {sensor: mean :data:`SPLIT` terms (2, 5, dim), over all the samples and over those
    after ``settle_s``} (empty without ``split``))."""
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
    tap = NoiseTap(u.suite) if split else None
    f = u.estimator.impl  # the ComplementaryFilter behind the env's protocol host
    sums, last, terms = defaultdict(lambda: [0.0, 0]), {}, defaultdict(list)

    # Bound to f, so that a health probe's deep copy of the filter gets its own wrappers,
    # which count nothing (a probe fuses nothing).
    def read(me, d, y, S):  # y, S: the white innovation and H P H' + R, before the interval
        if me is f:
            last[d.name] = (interval_nis_per_output(y, S, d.R, d.resolution, d.noise_var),
                            y.copy(), S.copy())
        return type(me)._interval(me, d, y, S)

    def recorded(me, sensor, z, t):
        result = type(me).update(me, sensor, z, t)
        parts = tap.parts.pop((sensor, float(t)), None) if tap is not None else None
        if me is f and result.accepted:
            nis, y, S = last[sensor]
            sums[sensor][0] = sums[sensor][0] + nis
            sums[sensor][1] += 1
            if parts is not None:
                terms[sensor, t > settle_s].append(
                    split_terms(f.sensors[sensor], y, S, z, parts))
        return result

    f._interval, f.update = types.MethodType(read, f), types.MethodType(recorded, f)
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
    means = {}  # (2, 5, dim): over all the samples, over those after settle_s
    for name in dict.fromkeys(name for name, _ in terms):  # in the order first seen
        early, late = terms.get((name, False), []), terms.get((name, True), [])
        every = np.mean(early + late, axis=0)  # late is empty if the episode ends first
        means[name] = np.stack([every, np.mean(late, axis=0) if late else every * np.nan])
    bias_mean = np.mean(bias, axis=0) if bias else np.full(len(states), np.nan)
    return dict(sums), bias_mean, means


def _cells(v: np.ndarray, digits: int = 4) -> str:
    """Per column of the episodes' values ``v``: mean +- its standard error."""
    se = v.std(axis=0, ddof=1) / math.sqrt(len(v))
    return ", ".join(f"{m:.{digits}f} +- {s:.{digits}f}"
                     for m, s in zip(v.mean(axis=0), se, strict=True))


def _gate_probability() -> float:
    """The ``gate_probability`` of the filter the script runs (COMPLEMENTARY_DERIVED)."""
    from kambara_env.fusion.complementary_settings import ComplementarySettings
    from kambara_env.fusion.settings import COMPLEMENTARY_DERIVED

    return ComplementarySettings.from_config(dict(COMPLEMENTARY_DERIVED)).gate_probability


def _pooled(sums: dict, means: dict, gate_p: float) -> np.ndarray:
    """(6,): the :data:`SPLIT` terms of one episode pooled over its accepted degrees of
    freedom (each output's mean over all its samples weighted by their number), then the
    gate's mean for a consistent filter's accepted samples pooled the same way."""
    from agents.stats import gated_nis_mean

    total, dof, gate = np.zeros(len(SPLIT)), 0, 0.0
    for name, m in means.items():
        n, dim = sums[name][1], m.shape[2]
        total += m[0].sum(axis=1) * n
        dof += dim * n
        gate += gated_nis_mean(dim, gate_p) * dim * n
    return np.append(total / dof, gate / dof)


def _print_pooled(v: np.ndarray, suite: str) -> None:
    """The pooled lines of ``--split`` (module docstring), ``v`` (episodes, 6)."""
    for k, label in enumerate(SPLIT):
        print(f"  {'all outputs':14s} {label:11s} {_cells(v[:, k:k + 1])} (pooled per dof)")
    print(f"  {'all outputs':14s} {'state part - HPH/s':18s} {_cells(v[:, 2:3] - v[:, 3:4])}")
    print(f"  {'all outputs':14s} {'gate':11s} {v[:, 5].mean():.5f} (a consistent filter's "
          f"accepted chi-square samples, pooled the same way; {suite} suite)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="Waypoint",
                    choices=("StationKeeping", "DepthHeading", "Waypoint"))
    ap.add_argument("--suite", default="thesis", choices=("thesis", "positioning"))
    ap.add_argument("--controller", default="pid", choices=("zero", "pid"))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--settle-s", type=float, default=20.0,
                    help="the bias e^2/P and the after-settle rows count the samples after this "
                         "time [s] (nan where an episode ends before it)")
    ap.add_argument("--split", action="store_true",
                    help="also split each innovation into the reading's noise and the "
                         "state part (module docstring; about 1.4 times the CPU time)")
    a = ap.parse_args()
    if a.seeds < 2 or a.first_seed < 0:
        ap.error(f"--seeds {a.seeds} must be >= 2 and --first-seed {a.first_seed} >= 0")
    if a.split:
        from kambara_env.sensors.suite import SensorSuite

        problem = tap_problem(SensorSuite(a.suite))
        if problem:
            ap.error(f"--split --suite {a.suite}: {problem}")
    per_seed, bias, split, pooled = defaultdict(list), [], defaultdict(list), []
    gate_p = _gate_probability()
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        sums, b, terms = episode(a.task, a.suite, a.controller, seed, a.settle_s, a.split)
        for name, (total, n) in sums.items():
            per_seed[name].append(total / n)
        for name, v in terms.items():
            split[name].append(v)
        if terms:
            pooled.append(_pooled(sums, terms, gate_p))
        bias.append(b)
    print(f"{a.task} / {a.suite} / {a.controller}, complementary (COMPLEMENTARY_DERIVED), "
          f"seeds {a.first_seed}..{a.first_seed + a.seeds - 1}; mean +- s.e. over episodes")
    for name, rows in per_seed.items():
        print(f"  {name:14s} NIS per output: {_cells(np.asarray(rows))}")
    print(f"  accelerometer bias e^2/P per axis: {_cells(np.asarray(bias), 3)}")
    for name, rows in split.items():
        v = np.asarray(rows)  # (episodes, 2, 5, dim)
        for k, label in enumerate(SPLIT):
            print(f"  {name:14s} {label:11s} {_cells(v[:, 0, k])}")
        for k in (2, 3):
            print(f"  {name:14s} {SPLIT[k]:11s} {_cells(v[:, 1, k])} (after {a.settle_s:g} s)")
    if pooled:
        _print_pooled(np.asarray(pooled), a.suite)


if __name__ == "__main__":
    main()
