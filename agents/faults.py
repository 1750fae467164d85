"""`kambara faults`: the robustness job (issue 11, section 5).

Scenario files (``configs/faults/*.yaml``, :mod:`agents.fault_scenarios`) x estimators x
seeds, paired by seed: within a scenario every estimator gets the same seeds, and with the
controller on the truth (the default) the same trajectory and sensor draws. The episodes
run as :mod:`agents.evaluate` jobs (``run_episode``, the process pool, the progress bar);
a :class:`FaultProbe` reads each step's ``info`` and scores detection and recovery.

Per episode (``episode_fault_metrics``), with the fault window [onset, end) and the
recovery margin ``m`` of the scenario; ``flag`` is ``info["health"]["fault"]`` (a missing
``health`` key counts as no flag):

``detected``            1 if the flag is up at some step at or after the onset and
                        before ``end + m``, else 0
``detect_delay_s``      time of that first step - onset (NaN if not detected)
``false_alarms_10min``  rising edges of the flag outside [onset, end + max(m, recover_s)),
                        per 10 minutes of that fault-free time (a flag already up at t = 0
                        is an edge): after the fault, time counts as fault-free only once
                        the estimate has recovered (no recovery: none), since a flag while
                        the estimate is still beyond 3 sigma is not false
``recover_s``           after the fault ends: the first time from which the pose error in
                        sigma (``sigma_err``) stays <= 3 for 1 s, minus ``end`` (NaN: the
                        fault lasts to the end, or no recovery in the episode)
``unflagged_10sigma``   1 if ``sigma_err`` > 10 for more than 2 s in a row with no flag
``est_att_rmse_deg``    RMS of the attitude error's norm (roll, pitch, heading)

``sigma_err`` at a step is max_i |x_i - x_hat_i| / sigma_i over the pose x, y, z, roll,
pitch, heading (sigma from the estimator's P): where x, y are unobservable their sigma
grows with their error, so they do not dominate it. Each table cell is the mean over
the seeds with :func:`agents.stats.bootstrap_ci`'s 95 % interval; the detection rate is
the mean of ``detected``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agents.evaluate import Job, run_jobs, with_estimator_config
from agents.fault_scenarios import load_scenario, scenario_names
from kambara_env._io import partial_dir, publish_dir
from kambara_env.envs.config import DEFAULTS

CONTROL_PERIOD = DEFAULTS["control_period"]
"""The env's control period [s] (scenarios keep it): ``episode_s`` in control steps."""

POSE = (0, 2, 4, 6, 8, 10)
"""x, y, z, roll, pitch, heading in the thesis' state order."""
RECOVER_SIGMA, RECOVER_HOLD_S = 3.0, 1.0
UNFLAGGED_SIGMA, UNFLAGGED_S = 10.0, 2.0
FAULT_METRICS = ("est_pos_rmse_m", "est_depth_rmse_m", "est_att_rmse_deg",
                 "est_heading_rmse_deg", "nees", "nis", "detected", "detect_delay_s",
                 "false_alarms_10min", "recover_s", "unflagged_10sigma")
QUICK_SEEDS = 2


def health_flag(info: dict) -> bool:
    """``info["health"]["fault"]``; False where the env reports no health."""
    health = info.get("health")
    return bool(health.get("fault", False)) if isinstance(health, dict) else False


def _first_hold(t, ok, start: float, hold: float) -> float:
    """The first t_k >= start from which ``ok`` holds for every step up to t_k + hold
    (the episode must last that long); NaN if none."""
    run = None
    for k in range(len(t)):
        if t[k] < start:
            continue
        if not ok[k]:
            run = None
            continue
        if run is None:
            run = t[k]
        if t[k] - run >= hold - 1e-9:
            return run
    return math.nan


def episode_fault_metrics(t, flag, sigma_err, onset: float, end: float, margin: float,
                          dt: float) -> dict:
    """Detection, false alarms, recovery and unflagged divergence of one episode (module
    docstring) from its per-step times ``t`` (end of each step), flags and sigma errors."""
    t, flag, z = np.asarray(t, float), np.asarray(flag, bool), np.asarray(sigma_err, float)
    recover = math.nan
    if math.isfinite(end):
        first = _first_hold(t, z <= RECOVER_SIGMA, end, RECOVER_HOLD_S)
        recover = first - end if math.isfinite(first) else math.nan
    hit = np.flatnonzero(flag & (t >= onset - 1e-9) & (t < end + margin))
    delay = float(t[hit[0]] - onset) if hit.size else math.nan
    # fault-free again once the margin has passed and the estimate has recovered
    quiet_end = end + max(margin, recover if math.isfinite(recover) else math.inf)
    rising = flag & ~np.concatenate([[False], flag[:-1]])
    outside = (t < onset - 1e-9) | (t >= quiet_end)
    t_end = float(t[-1]) if t.size else 0.0
    inside = max(0.0, min(quiet_end, t_end) - min(onset, t_end))
    free = t_end - inside
    alarms = (int(np.sum(rising & outside)) / free * 600.0) if free > 0 else math.nan
    bad = _first_hold(t, (z > UNFLAGGED_SIGMA) & ~flag, -math.inf, UNFLAGGED_S + dt)
    return {"detected": float(hit.size > 0), "detect_delay_s": delay,
            "false_alarms_10min": alarms, "recover_s": recover,
            "unflagged_10sigma": float(math.isfinite(bad))}


class FaultProbe:
    """The ``observer`` of :func:`agents.evaluate.run_episode`: per step the time, the
    health flag, the pose error in sigma and the attitude error; scores at the end."""

    def __init__(self, window: tuple[float, float], margin: float):
        self.window, self.margin = window, margin

    def reset(self, env) -> None:
        self.dt = env.dt
        self.t, self.flag, self.z, self.att2 = [], [], [], 0.0
        self.reported = False

    def step(self, info: dict) -> None:
        e, std = info["estimation_error"], info["estimate_std"]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.abs(e[list(POSE)]) / std[list(POSE)]
        self.t.append(float(info["time"]))
        self.flag.append(health_flag(info))
        self.reported = self.reported or "health" in info
        self.z.append(float(np.max(np.where(np.isfinite(r), r, np.inf))))
        self.att2 += float(e[6] ** 2 + e[8] ** 2 + e[10] ** 2)

    def finish(self) -> tuple[dict, dict]:
        m = episode_fault_metrics(self.t, self.flag, self.z, *self.window, self.margin,
                                  self.dt)
        m["est_att_rmse_deg"] = math.degrees(math.sqrt(self.att2 / max(1, len(self.t))))
        return m, {"t": np.asarray(self.t), "sigma_err": np.asarray(self.z),
                   "flag": np.asarray(self.flag, bool), "health": self.reported}


def fault_jobs(scenarios: list[dict], estimators, n_seeds: int | None = None,
               estimator_config: dict | None = None) -> list[Job]:
    """One job per (scenario, estimator), every estimator on the scenario's seeds;
    ``estimator_config`` (optional) is merged over each scenario's."""
    jobs = []
    for sc in scenarios:
        n = sc["seeds"] if n_seeds is None else n_seeds
        seeds = list(range(sc["seed_base"], sc["seed_base"] + n))
        steps = max(1, math.ceil(sc["episode_s"] / CONTROL_PERIOD - 1e-9))
        kwargs = with_estimator_config(sc["env_kwargs"], estimator_config)
        for est in estimators:
            jobs.append(Job(sc["controller"], sc["observation"], est, sc["env"], seeds,
                            dict(kwargs),
                            {"scenario": sc["name"], "fault": sc["fault"]["type"],
                             "target": str(sc["fault"]["target"])},
                            record_traces=0, max_steps=steps,
                            observer=FaultProbe(sc["window"], sc["recovery_margin_s"])))
    return jobs


def faults(scenarios=None, estimators=("kf",), n_seeds: int | None = None,
           quick: bool = False, out="results/faults", workers: int = 2, seed: int = 0,
           log=print, estimator_config: dict | None = None) -> tuple[Path, list[dict]]:
    """Run the campaign and write ``out`` (built as a partial folder, renamed when
    complete, never overwriting): ``episodes.csv``, ``summary.csv``, ``summary.md``,
    ``sigma_<scenario>.png`` and ``detection_delay.png``. Returns (folder, episode rows).
    ``estimator_config`` (optional) goes to every estimator, over the scenario's."""
    from agents.faults_report import write_faults_report

    specs = list(scenarios) if scenarios else scenario_names()
    loaded = [load_scenario(s) for s in specs]
    names = [sc["name"] for sc in loaded]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"scenario name(s) {dup} given twice; each scenario needs its own")
    if n_seeds is None and quick:
        n_seeds = QUICK_SEEDS
    if n_seeds is not None and n_seeds < 1:
        raise ValueError(f"--seeds = {n_seeds}; expected a positive integer")
    jobs = fault_jobs(loaded, list(estimators), n_seeds, estimator_config)
    log(f"faults: {len(loaded)} scenarios x {len(estimators)} estimators, "
        f"{sum(len(j.seeds) for j in jobs)} episodes")
    results = run_jobs(jobs, workers=workers, progress=True)
    rows = [r for res in results for r in res["rows"]]
    partial = partial_dir(out)
    write_faults_report(partial, results, loaded, seed=seed)
    folder = publish_dir(partial, out)
    log(f"faults: wrote {folder}")
    return folder, rows
