"""`kambara benchmark`: does a learned memory beat the Kalman filter? (issue 13)

The grid: each method of :data:`METHODS` on each task of :data:`TASKS` (DepthHeading
with the thesis suite, StationKeeping with the positioning suite), several training
seeds per learner. A method is a policy class (MLP, frame-stacked MLP, LSTM, the
asymmetric critic) trained through :func:`agents.train.train` from a train config named
per task, on one observation source; or a classical controller (PID, LQG) acting on the
KF estimate. Every run is evaluated on the same paired evaluation seeds
(:func:`agents.evaluate.run_job`) on its own observation, and, where the layout allows
it (``truth``/``filtered``), on the other one too: the price of estimation of
``kambara compare`` (:func:`agents.stats.price_of_estimation`).

A run is train + evaluate in one worker process; it ends by writing ``benchmark.json``
into its run folder, which marks it complete. ``--resume`` reuses the complete run
folders of an interrupted benchmark (its ``<out>.partial-<pid>`` folder) and redoes only
the rest. The statistics (:mod:`agents.benchmark_stats`, rliable) and the report
(:mod:`agents.benchmark_report`) come last; the folder is then renamed to ``out``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from agents.benchmark_stats import N_REPS
from agents.config import load_train_config
from agents.evaluate import Job, make_jobs, run_job
from agents.learned import require_rl
from kambara_env._config import config_names
from kambara_env._io import atomic_write_text, partial_dir, publish_dir, run_names

RESULT_FILE = "benchmark.json"       # written last in a run folder: the run is complete
DEFAULT_OUT = "results/memory"       # not results/benchmark: `kambara record --benchmark`
                                     # writes results/benchmark/<name>


@dataclass(frozen=True)
class Task:
    name: str
    env_id: str
    sensors: str
    config_key: str                  # fills the "{task}" of a method's config name


@dataclass(frozen=True)
class Method:
    name: str
    label: str
    observation: str
    config: str | None = None        # train config name, "{task}" -> Task.config_key
    controller: str | None = None    # a classical controller spec instead of training
    asymmetric: bool = False

    def config_name(self, task: Task) -> str:
        return self.config.format(task=task.config_key)


TASKS = {t.name: t for t in (
    Task("DepthHeading", "Kambara-DepthHeading-v0", "thesis", "depth_heading"),
    Task("StationKeeping", "Kambara-StationKeeping-v0", "positioning", "station_keeping"))}

METHODS = {m.name: m for m in (
    Method("mlp_truth", "MLP on truth (oracle)", "truth", "ppo_{task}"),
    Method("mlp_filtered", "KF + MLP", "filtered", "ppo_{task}"),
    Method("mlp_filtered_uncertainty", "KF + sigmas + MLP", "filtered_uncertainty",
           "ppo_{task}"),
    Method("mlp_sensors", "MLP on raw sensors", "sensors", "ppo_{task}"),
    Method("framestack_sensors", "frame-stacked MLP on raw sensors", "sensors",
           "ppo_frame_stack_{task}"),
    Method("framestack_filtered", "KF + frame-stacked MLP", "filtered",
           "ppo_frame_stack_{task}"),
    Method("lstm_sensors", "LSTM on raw sensors", "sensors", "recurrent_ppo_{task}"),
    Method("lstm_filtered", "KF + LSTM", "filtered", "recurrent_ppo_{task}"),
    Method("asymmetric_filtered", "KF + MLP, asymmetric critic", "filtered", "ppo_{task}",
           asymmetric=True),
    Method("pid_filtered", "KF + PID", "filtered", controller="pid"),
    Method("lqg_filtered", "KF + LQG", "filtered", controller="lqg"),
)}
BASELINE = "mlp_filtered"            # the probability of improvement is over KF + MLP
ORACLE = "mlp_truth"
_OTHER_LAYOUT = {"filtered": "truth", "truth": "filtered"}   # the same 14-entry layout

# training seeds, env steps per run (rounded up to whole rollouts), paired evaluation
# seeds, learning-curve points, episode length (None: the task's 600 steps), bootstrap
# resamples. --quick is the CI-sized check of the pipeline, not of the learning: one PPO
# rollout per run, 200-step (10 s) episodes (evaluation had been most of a quick run's
# time) and 500 resamples (the statistics took minutes at 2000).
PROFILES = {
    "default": dict(seeds=10, timesteps=300_000, eval_seeds=10, curve_points=12,
                    episode_steps=None, reps=N_REPS),
    "quick": dict(seeds=2, timesteps=2048, eval_seeds=2, curve_points=2,
                  episode_steps=200, reps=500),
}
CURVE_EPISODES = 1                   # EvalCallback episodes per learning-curve point
EVAL_SEED_BASE = 5000                # evaluation seeds: 5000, 5001, ... (paired)


@dataclass
class RunSpec:
    """One learner run: train ``config`` on ``observation``, then evaluate it."""

    task: str
    method: str
    seed: int
    config: dict
    observation: str
    eval_observations: tuple
    eval_seeds: list
    runs_root: str
    env_kwargs: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.task}__{self.method}__{self.seed}"


def check_grid(methods=None, tasks=None, seeds: int = 1, timesteps: int = 1,
               eval_seeds: int = 1, curve_points: int = 1, episode_steps: int | None = None
               ) -> tuple[list[Method], list[Task], list[str]]:
    """The methods and tasks asked for, with every name and number checked. With
    ``methods=None`` every method whose train configs exist is taken, and the others are
    returned as notes (a memory agent whose config is not shipped yet)."""
    for name, value in (("seeds", seeds), ("timesteps", timesteps),
                        ("eval_seeds", eval_seeds), ("curve_points", curve_points),
                        ("episode_steps", 1 if episode_steps is None else episode_steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"benchmark {name} = {value!r}; expected an integer >= 1")
    task_names = list(TASKS) if tasks is None else list(tasks)
    for t in task_names:
        if t not in TASKS:
            raise ValueError(f"benchmark task {t!r} is not in the grid; valid: {list(TASKS)}")
    picked = [TASKS[t] for t in dict.fromkeys(task_names)]
    names = list(METHODS) if methods is None else list(methods)
    for m in names:
        if m not in METHODS:
            raise ValueError(f"benchmark method {m!r} is not in the grid; valid: "
                             f"{list(METHODS)}")
    out, notes = [], []
    for m in (METHODS[n] for n in dict.fromkeys(names)):
        missing = [m.config_name(t) for t in picked if m.config and not _config_exists(m, t)]
        if not missing:
            out.append(m)
        elif methods is None:
            notes.append(f"{m.name}: skipped, no train config {missing}")
        else:
            raise ValueError(f"benchmark method {m.name!r}: no train config {missing}")
    return out, picked, notes


def _config_exists(method: Method, task: Task) -> bool:
    """Whether the method's train config for the task is shipped (a bad one still fails
    loudly, in :func:`run_config`)."""
    return method.config_name(task) in config_names("train")


def run_config(method: Method, task: Task, timesteps: int, curve_points: int) -> dict:
    """The method's train config for the task: the task's sensor suite, the budget
    (rounded up to whole rollouts), and ``curve_points`` EvalCallback evaluations (the
    learning curves)."""
    cfg = load_train_config(method.config_name(task), task.env_id)
    cfg["env_kwargs"] = {**cfg["env_kwargs"], "sensors": task.sensors}
    # on-policy algorithms train whole rollouts: the budget is rounded up to one
    rollout = int(cfg.get("n_steps", 1)) * cfg["n_envs"]
    timesteps = -(-int(timesteps) // rollout) * rollout
    cfg["n_timesteps"] = timesteps
    cfg["asymmetric"] = method.asymmetric
    cfg["eval_freq"] = max(cfg["n_envs"], timesteps // curve_points)
    cfg["n_eval_episodes"] = CURVE_EPISODES
    cfg["checkpoint_freq"] = min(cfg["checkpoint_freq"], timesteps)
    return cfg


def plan(methods: list[Method], tasks: list[Task], seeds: int, timesteps: int,
         eval_seeds: list[int], curve_points: int, runs_root: Path,
         episode_steps: int | None = None):
    """(learner runs, classical evaluations: a list of jobs, one per observation) of the
    grid. ``episode_steps`` shortens every episode, training and evaluation
    (``gym.make``'s ``max_episode_steps``; --quick and tests)."""
    specs, jobs = [], []
    limit = {} if episode_steps is None else {"max_episode_steps": int(episode_steps)}
    for task in tasks:
        env_kwargs = {"sensors": task.sensors, **limit}
        for m in methods:
            if m.controller is not None:
                jobs.append(make_jobs([m.controller], [m.observation, _OTHER_LAYOUT[m.observation]],
                                  ["kf"], eval_seeds, task.env_id, env_kwargs,
                                  {"task": task.name, "method": m.name, "train_seed": -1},
                                  record_traces=0))
                continue
            cfg = run_config(m, task, timesteps, curve_points)
            cfg["env_kwargs"].update(limit)
            evals = (m.observation,) + ((_OTHER_LAYOUT[m.observation],)
                                        if m.observation in _OTHER_LAYOUT else ())
            specs += [RunSpec(task.name, m.name, s, cfg, m.observation, evals, list(eval_seeds),
                              str(runs_root), dict(cfg["env_kwargs"])) for s in range(seeds)]
    # seed by seed (stable within a seed): an interrupted grid has whole seeds complete,
    # which `--resume` with fewer --seeds turns into a smaller complete grid
    specs.sort(key=lambda spec: spec.seed)
    return specs, jobs


def finished_run(spec: RunSpec) -> dict | None:
    """The result of a complete run folder of ``spec`` (``name``, ``name-2``, ...),
    checked to be of the same budget and evaluation seeds as ``spec``."""
    for path in run_names(spec.runs_root, spec.name):
        if not path.exists():
            return None
        if (path / RESULT_FILE).is_file():
            done = json.loads((path / RESULT_FILE).read_text())
            _check_reusable(spec, done, path)
            return done
    return None


def _check_reusable(spec: RunSpec, done: dict, path: Path) -> None:
    """A run on disk trained for another budget, or scored on other episodes, would
    mix into the statistics unnoticed (the run names hold neither): refuse it."""
    want = int(spec.config["n_timesteps"])
    seeds = sorted({int(r["seed"]) for r in done["rows"]})
    if done["timesteps"] != want or seeds != sorted(spec.eval_seeds):
        raise ValueError(
            f"--resume: {path} holds a run of {done['timesteps']} env steps evaluated on "
            f"seeds {seeds}; this benchmark asks for {want} steps and seeds "
            f"{sorted(spec.eval_seeds)} (resume with the interrupted run's --timesteps, "
            "--eval-seeds and --quick)")


def _curve(run: Path) -> tuple[list[int], list[float]]:
    """(env steps, mean return) of the run's EvalCallback evaluations."""
    import numpy as np

    path = run / "eval" / "evaluations.npz"
    if not path.is_file():
        return [], []
    data = np.load(path)
    return ([int(t) for t in data["timesteps"]],
            [float(r) for r in np.mean(data["results"], axis=1)])


def run_one(spec: RunSpec) -> dict:
    """Train and evaluate one run (or return the complete one already on disk)."""
    from agents.train import train

    done = finished_run(spec)
    if done is not None:
        return done
    run = train(spec.config, observation=spec.observation, runs_root=spec.runs_root,
                seed=spec.seed, progress=False, evaluate=True, tensorboard=False,
                run_name=spec.name, command=["kambara", "benchmark", spec.name])
    meta = json.loads((run / "run.json").read_text())
    if meta["status"] != "finished":
        raise RuntimeError(f"benchmark run {run}: training ended {meta['status']!r}")
    rows = []
    labels = {"task": spec.task, "method": spec.method, "train_seed": spec.seed}
    for obs in spec.eval_observations:
        job = Job(f"{meta['algo']}:{run}", obs, "kf", spec.config["env_id"], spec.eval_seeds,
                  spec.env_kwargs, labels, label=spec.method)
        job.check()
        rows += run_job(job)["rows"]
    steps, returns = _curve(run)
    result = {"task": spec.task, "method": spec.method, "seed": spec.seed, "run": run.name,
              "observation": spec.observation, "timesteps": meta["timesteps"],
              "wall_s": meta["wall_s"], "steps_per_s": meta["timesteps"] / meta["wall_s"],
              "curve_steps": steps, "curve_returns": returns, "rows": rows}
    atomic_write_text(run / RESULT_FILE, json.dumps(result))
    return result


def run_classical(jobs: list[Job]) -> dict:
    """A classical controller's evaluation (its own observation first, then the other
    one) as a benchmark result: one 'run', no training (the controller is deterministic,
    so seeds of it would all score the same)."""
    t0 = time.time()
    rows = [row for job in jobs for row in run_job(job)["rows"]]
    job = jobs[0]
    return {"task": job.labels["task"], "method": job.labels["method"], "seed": -1,
            "run": None, "observation": job.observation, "timesteps": 0,
            "wall_s": time.time() - t0, "steps_per_s": None, "curve_steps": [],
            "curve_returns": [], "rows": rows}


def execute(calls, workers: int = 2, backend: str = "local", address: str | None = None,
            progress: bool = True) -> list:
    """Run ``[(fn, arg), ...]``; results in order. Local: a process pool whose workers
    die with this process (:func:`agents.workers.process_pool`); ray: the Ray path of
    the sweep (:func:`agents.workers.ray_map`)."""
    from agents.workers import one_thread, process_pool, progress_bar, ray_map

    bar = progress_bar(len(calls), progress, "benchmark runs", "run")
    if backend == "ray":
        return ray_map(_call, calls, address, on_done=bar.update)
    if backend != "local":
        raise ValueError(f"--backend {backend!r}; expected one of ['local', 'ray']")
    if workers <= 1:
        one_thread()
        out = []
        for fn, arg in calls:
            out.append(fn(arg))
            bar.update()
        return out
    from concurrent.futures import as_completed

    with process_pool(workers) as pool:
        futures = [pool.submit(fn, arg) for fn, arg in calls]
        for f in as_completed(futures):
            f.result()
            bar.update()
        return [f.result() for f in futures]


def _call(fn_arg):
    fn, arg = fn_arg
    return fn(arg)


def benchmark(out: str | Path | None = None, quick: bool = False,
              seeds: int | None = None, timesteps: int | None = None,
              eval_seeds: int | None = None, methods=None, tasks=None, workers: int = 2,
              backend: str = "local", address: str | None = None,
              resume: str | Path | None = None, seed: int = 0, progress: bool = True,
              curve_points: int | None = None, episode_steps: int | None = None,
              reps: int | None = None, log=print) -> Path:
    """Run the grid and write the report; returns the published folder. ``seeds``,
    ``timesteps``, ``eval_seeds``, ``curve_points``, ``episode_steps`` and ``reps``
    default to the profile's (:data:`PROFILES`). ``out`` defaults to :data:`DEFAULT_OUT`,
    or with ``resume`` to the interrupted run's own ``<out>`` (the partial folder's name
    without ``.partial-<pid>``, beside it)."""
    from agents.benchmark_report import write_benchmark_report

    require_rl("kambara benchmark (it trains PPO)")
    prof = PROFILES["quick" if quick else "default"]
    seeds = prof["seeds"] if seeds is None else seeds
    timesteps = prof["timesteps"] if timesteps is None else timesteps
    eval_seeds = prof["eval_seeds"] if eval_seeds is None else eval_seeds
    curve_points = prof["curve_points"] if curve_points is None else curve_points
    episode_steps = prof["episode_steps"] if episode_steps is None else episode_steps
    reps = prof["reps"] if reps is None else reps
    picked, picked_tasks, notes = check_grid(methods, tasks, seeds, timesteps, eval_seeds,
                                             curve_points, episode_steps)
    for n in notes:
        log(f"benchmark: {n}")
    t0 = time.time()
    out = out_folder(out, resume)
    folder = _work_folder(out, resume)
    log(f"benchmark: building the results in {folder} (resume with --resume {folder})")
    seed_list = list(range(EVAL_SEED_BASE + seed, EVAL_SEED_BASE + seed + eval_seeds))
    specs, jobs = plan(picked, picked_tasks, seeds, timesteps, seed_list,
                       curve_points, folder / "runs", episode_steps)
    todo = [s for s in specs if finished_run(s) is None]
    log(f"benchmark: {len(specs)} training runs ({len(specs) - len(todo)} complete on disk), "
        f"{timesteps} env steps each; {len(jobs)} classical cells; {eval_seeds} paired "
        f"evaluation seeds; {workers} worker(s), backend {backend}")
    calls = [(run_one, s) for s in specs] + [(run_classical, j) for j in jobs]
    results = execute(calls, workers, backend, address, progress)
    settings = {"quick": quick, "seeds": seeds, "timesteps": timesteps,
                "eval_seeds": seed_list, "workers": workers, "backend": backend,
                "methods": [m.name for m in picked], "tasks": [t.name for t in picked_tasks],
                "skipped": notes, "wall_s": time.time() - t0, "resumed": resume is not None,
                "reused_runs": len(specs) - len(todo), "reps": reps,
                "curve_points": curve_points, "episode_steps": episode_steps}
    t_stats = time.time()
    write_benchmark_report(folder, results, settings, seed=seed, reps=reps)
    log(f"benchmark: statistics and plots in {time.time() - t_stats:.0f} s")
    final = publish_dir(folder, out)
    log(f"benchmark: wrote {final} in {time.time() - t0:.0f} s")
    return final


def out_folder(out, resume) -> Path:
    """Where the report is published: ``out`` if given, else the interrupted run's own
    ``<out>`` when resuming (``runs/grid.partial-123`` -> ``runs/grid``), else
    :data:`DEFAULT_OUT`."""
    if out is not None:
        return Path(out)
    if resume is None:
        return Path(DEFAULT_OUT)
    folder = Path(resume)
    return folder.with_name(folder.name.split(".partial-")[0])


def _work_folder(out, resume) -> Path:
    """A new ``<out>.partial-<pid>``, or the interrupted one given to ``--resume``."""
    if resume is None:
        return partial_dir(out)
    folder = Path(resume)
    if ".partial-" not in folder.name or not folder.is_dir():
        raise ValueError(f"--resume {str(resume)!r}: expected the <out>.partial-<pid> folder "
                         "of an interrupted benchmark (a published folder is never changed)")
    return folder
