"""Paired evaluation: controllers x observation sources x estimators x seeds.

Pairing: episode ``seed`` resets the env with ``env.reset(seed=seed)``, so the target,
the initial state, the initial estimate error and every sensor-noise draw come from the
same Generator stream for every controller (the sensor suite consumes its random
numbers in fixed blocks, independent of the state and of the actions). Controllers
with their own randomness (``random``) are seeded from the episode seed too.

Metrics, per episode, all on the true state:

``return``            sum of rewards
``pos_rmse_m``        RMS of the position error (depth only when the task ignores x, y)
``heading_rmse_deg``  RMS of the heading error
``time_in_tol``       fraction of steps inside the task tolerance
``thrust_energy``     integral of sum_i T_i^2 dt [N^2 s] (a proxy of electrical energy)
``failed``            1 if the episode terminated early (surface, depth, attitude limit)

and of the estimate: ``est_pos_rmse_m`` (x, y, z), ``est_depth_rmse_m``,
``est_heading_rmse_deg``, ``nees`` (mean of e' P^-1 e / 12) and ``nis`` (mean of the
per-step NIS over its degrees of freedom); both are 1 for a consistent filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.config import check_env_id, check_observation
from agents.workers import one_thread, process_pool, progress_bar
from estimators import wrap_to_pi
from kambara_env.fusion.hosted import EstimatorError
from kambara_env.fusion.hosted import check_spec as check_estimator

METRICS = ("return", "pos_rmse_m", "heading_rmse_deg", "time_in_tol", "thrust_energy",
           "failed", "est_pos_rmse_m", "est_depth_rmse_m", "est_heading_rmse_deg", "nees",
           "nis")
ESTIMATORS = ("kf", "ekf", "ukf", "complementary")
RECORDED_SETTINGS = ("task", "sensors", "estimator", "estimator_config", "plant", "current",
                     "hydro", "randomize", "estimator_mismatch", "thruster_failures")
"""The env's resolved settings a job reports (``settings.json`` of every results folder)."""
_X, _Y, _Z, _PSI = 0, 2, 4, 10


@dataclass
class Job:
    """One worker's share: a controller on one env configuration over some seeds."""

    controller: str
    observation: str
    estimator: str
    env_id: str
    seeds: list[int]
    env_kwargs: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)      # extra table columns (task, sensors, ...)
    controller_config: dict | None = None
    record_traces: int = 0                          # how many of the seeds keep trajectories
    record_samples: bool = False                    # keep every sensor sample (pairing test)
    label: str | None = None                        # table label; default controller_label
    max_steps: int | None = None                    # episode length; default the env id's
    observer: Any = None                            # per-step probe (see run_episode)

    def check(self) -> None:
        from agents.registry import check_spec

        check_spec(self.controller)
        check_observation(self.observation)
        check_env_id(self.env_id)
        try:
            check_estimator(self.estimator)
        except (ValueError, RuntimeError) as exc:
            raise ValueError(f"--estimator {self.estimator!r}: {exc}") from None


def run_episode(env, ctrl, seed: int, trace: bool = False, samples: bool = False,
                observer=None):
    """One episode; returns (metrics dict, trace dict or None, samples list or None).

    ``observer`` (optional) gets ``reset(env)`` after the reset and ``step(info)`` after
    every step; its ``finish()`` returns (more metrics, a per-step series) and the metrics
    join the returned dict (``kambara faults`` reads detection and recovery this way)."""
    u = env.unwrapped
    obs, info = env.reset(seed=int(seed))
    ctrl.reset(int(seed))
    dt = u.dt
    ret, n, in_tol, energy = 0.0, 0, 0, 0.0
    pos2, head2, epos2, edep2, ehead2 = 0.0, 0.0, 0.0, 0.0, 0.0
    nees, n_nees, nis, n_nis = 0.0, 0, 0.0, 0
    failed = False
    tr = {k: [] for k in ("t", "x", "y", "z", "psi", "x_hat", "y_hat", "z_hat", "psi_hat",
                          "x_ref", "y_ref", "z_ref", "psi_ref")} if trace else None
    rec = [] if samples else None
    if observer is not None:
        observer.reset(u)
    while True:
        action = ctrl.act(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        s, e = info["state"], info["estimation_error"]
        ref = u.task.reference()
        perr = ref.position - s[[_X, _Y, _Z]]
        if not ref.horizontal:
            perr[:2] = 0.0
        ret += reward
        n += 1
        in_tol += bool(info["within_tolerance"])
        energy += float(np.sum(np.square(info["thrust"]))) * dt
        pos2 += float(perr @ perr)
        head2 += float(wrap_to_pi(ref.heading - s[_PSI])) ** 2
        ep = e[[_X, _Y, _Z]]
        epos2 += float(ep @ ep)
        edep2 += float(e[_Z]) ** 2
        ehead2 += float(e[_PSI]) ** 2
        try:
            q = float(e @ np.linalg.solve(u.estimator.P, e)) / len(e)
            if math.isfinite(q):
                nees += q
                n_nees += 1
        except np.linalg.LinAlgError:
            pass
        if info["nis_dof"] and math.isfinite(info["nis"]):
            nis += info["nis"] / info["nis_dof"]
            n_nis += 1
        if observer is not None:
            observer.step(info)
        if trace:
            x_hat = info["estimate"]
            for k, v in (("t", info["time"]), ("x", s[_X]), ("y", s[_Y]), ("z", s[_Z]),
                         ("psi", s[_PSI]), ("x_hat", x_hat[_X]), ("y_hat", x_hat[_Y]),
                         ("z_hat", x_hat[_Z]), ("psi_hat", x_hat[_PSI]),
                         ("x_ref", ref.position[0] if ref.horizontal else math.nan),
                         ("y_ref", ref.position[1] if ref.horizontal else math.nan),
                         ("z_ref", ref.position[2]), ("psi_ref", ref.heading)):
                tr[k].append(float(v))
        if samples:
            idx, times, values, valid = u.last_samples()
            rec.append((idx.copy(), times.copy(), values.copy(), valid.copy(), s.copy()))
        if terminated or truncated:
            failed = bool(terminated and not u.task.done_success)
            break
    m = {
        "return": ret, "pos_rmse_m": math.sqrt(pos2 / n),
        "heading_rmse_deg": math.degrees(math.sqrt(head2 / n)), "time_in_tol": in_tol / n,
        "thrust_energy": energy, "failed": float(failed),
        "est_pos_rmse_m": math.sqrt(epos2 / n), "est_depth_rmse_m": math.sqrt(edep2 / n),
        "est_heading_rmse_deg": math.degrees(math.sqrt(ehead2 / n)),
        "nees": nees / n_nees if n_nees else float("nan"),
        "nis": nis / n_nis if n_nis else float("nan"), "steps": n,
    }
    if trace:
        tr = {k: np.asarray(v) for k, v in tr.items()}
    if observer is not None:
        more, series = observer.finish()
        m.update(more)
        m["_series"] = series
    return m, tr, rec


def episode_label(job: Job, controller: str, seed: int) -> str:
    """Which episode of a job: env id, seed, controller, observation and the job's labels
    (a sweep's factor and level, a fault scenario, ...)."""
    labels = "".join(f", {k} {v}" for k, v in job.labels.items() if k != "task")
    return (f"{job.env_id} seed {seed} (controller {controller}, observation "
            f"{job.observation}{labels})")


def run_job(job: Job) -> dict[str, Any]:
    """Run a job in this process; returns {rows, traces, samples}."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.registry import controller_label, make_controller

    make_kw = {} if job.max_steps is None else {"max_episode_steps": int(job.max_steps)}
    env = gym.make(job.env_id, observation=job.observation, estimator=job.estimator,
                   **job.env_kwargs, **make_kw)
    ctrl = make_controller(job.controller, env, job.controller_config)
    label = job.label or controller_label(job.controller)
    rows, traces, samples, series = [], {}, {}, {}
    for k, seed in enumerate(job.seeds):
        try:
            m, tr, rec = run_episode(env, ctrl, seed, trace=k < job.record_traces,
                                     samples=job.record_samples, observer=job.observer)
        except EstimatorError as exc:  # name the episode, so that it can be re-run
            raise EstimatorError(f"{episode_label(job, label, seed)}: {exc}") from exc
        if "_series" in m:
            series[seed] = m.pop("_series")
        rows.append({**job.labels, "controller": label, "observation": job.observation,
                     "estimator": job.estimator, "seed": int(seed), **m})
        if tr is not None:
            traces[seed] = tr
        if rec is not None:
            samples[seed] = rec
    settings = {k: env.unwrapped.settings[k] for k in RECORDED_SETTINGS}
    env.close()
    return {"rows": rows, "traces": traces, "samples": samples, "series": series,
            "controller": label, "observation": job.observation, "estimator": job.estimator,
            "labels": job.labels, "settings": settings}


def split(jobs: list[Job], max_seeds: int) -> list[Job]:
    """Cut jobs into chunks of at most ``max_seeds`` seeds (load balancing)."""
    out = []
    for j in jobs:
        for start in range(0, len(j.seeds), max_seeds):
            part = j.seeds[start:start + max_seeds]
            out.append(Job(**{**j.__dict__, "seeds": part,
                              "record_traces": max(0, j.record_traces - start)}))
    return out


def run_jobs(jobs: list[Job], workers: int = 1, backend: str = "local",
             address: str | None = None, progress: bool = True) -> list[dict]:
    """Run every job; results in job order. ``local`` uses a spawn process pool
    (``workers`` > 1) or this process; ``ray`` sends the same jobs to a Ray cluster."""
    for j in jobs:
        j.check()
    if backend == "ray":
        return _run_ray(jobs, address)
    if backend != "local":
        raise ValueError(f"--backend {backend!r}; expected one of ['local', 'ray']")
    bar = progress_bar(len(jobs), progress, "episodes jobs", "job", leave=False)
    if workers <= 1 or len(jobs) == 1:
        one_thread()
        results = [_counted(run_job(j), bar) for j in jobs]
    else:
        with process_pool(workers) as pool:
            results = [_counted(r, bar) for r in pool.map(run_job, jobs)]
    bar.close()
    return results


def _counted(result, bar):
    bar.update()
    return result


def _run_ray(jobs: list[Job], address: str | None) -> list[dict]:
    from agents.workers import ray_map

    return ray_map(run_job, jobs, address)


def with_estimator_config(env_kwargs: dict, estimator_config: dict | None) -> dict:
    """``env_kwargs`` with ``estimator_config`` (``--estimator-config``; None: unchanged)
    merged over its own ``estimator_config``."""
    if not estimator_config:
        return dict(env_kwargs)
    return {**env_kwargs, "estimator_config": {**env_kwargs.get("estimator_config", {}),
                                               **estimator_config}}


def make_jobs(controllers, observations, estimators, seeds, env_id, env_kwargs=None,
              labels=None, controller_config=None, record_traces: int = 1) -> list[Job]:
    """The full cross product, one job per (controller, observation, estimator); each
    controller's table label is fixed here, where all of them are known."""
    from agents.registry import check_spec, controller_labels

    for c in controllers:
        check_spec(c)
    names = controller_labels(controllers)
    return [Job(c, o, e, env_id, list(seeds), dict(env_kwargs or {}), dict(labels or {}),
                controller_config, record_traces, label=names[c])
            for c in controllers for o in observations for e in estimators]
