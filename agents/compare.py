"""`kambara compare`: the project's main job.

1. Train PPO briefly on depth and heading hold, once on ``truth`` and once on
   ``filtered`` observations (two processes side by side).
2. Evaluate PID, LQG, both PPO policies and the zero-thrust baseline on both sources
   (thesis sensors, KF), paired seeds.
3. Station keeping with the thesis suite (x, y unobservable) and with the positioning
   suite (DVL + USBL), classical controllers only (the PPO policies were trained on the
   other task).
4. Write ``results/compare/`` (a fresh ``compare-2``, ... if it exists): the headline
   table ``compare.md``, ``summary.md``/CSVs, bars and trajectories.

``plants=("thesis", "hydrodynamic")`` (``--plants``) runs steps 2 and 3 on each truth, the
hydrodynamic one with ``current`` if given, and the tables gain plant and current
columns: the price of estimation when the filter's model is the plant and when it is
not. The default runs the thesis plant only, as long as before.
"""

from __future__ import annotations

import time
from pathlib import Path

from agents.config import load_train_config
from agents.evaluate import make_jobs, run_jobs, split
from agents.learned import require_rl
from agents.plants import check_plant, plant_kwargs, plant_labels
from agents.report import cell, write_report
from agents.stats import price_of_estimation, summarize
from agents.workers import process_pool
from kambara_env._io import atomic_write_text, partial_dir, publish_dir

DEFAULT_CONFIG = "ppo_compare"   # configs/train/ppo_compare.yaml, shipped in the wheel
PROFILES = {  # (PPO timesteps per source, seeds per cell)
    "default": (600_000, 20),
    "quick": (120_000, 8),
}
HEADLINE = ("return", "pos_rmse_m", "heading_rmse_deg", "time_in_tol", "failed")


def _train_one(args):
    from agents.train import train

    config, observation, runs_root, timesteps, seed = args
    return str(train(config, observation=observation, runs_root=runs_root, seed=seed,
                     timesteps=timesteps, progress=False, evaluate=False,
                     command=["kambara", "compare"]))


def headline(rows: list[dict], seed: int = 0,
             keys=("task", "sensors", "controller")) -> str:
    """Per ``keys`` (task/sensors/controller, and plant when several ran): each metric on
    truth and on filtered, and the paired price of estimation (filtered - truth) with its
    95 % CI."""
    keys = list(keys)
    summ = {(*(r[k] for k in keys), r["observation"]): r
            for r in summarize(rows, seed, HEADLINE)}
    price = {tuple(r[k] for k in keys): r for r in price_of_estimation(rows, seed, HEADLINE)}
    head = list(keys)
    for m in HEADLINE:
        head += [f"{m} truth", f"{m} filtered", f"{m} price"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, p in price.items():
        vals = list(key)
        for m in HEADLINE:
            vals += [cell(summ[(*key, "truth")], m), cell(summ[(*key, "filtered")], m),
                     cell(p, m)]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def compare(out: str | Path = "results/compare", quick: bool = False,
            seeds: int | None = None, timesteps: int | None = None, workers: int = 2,
            config: str | Path = DEFAULT_CONFIG, seed: int = 0, plots: bool = True,
            log=print, plants=("thesis",), current=None,
            current_direction_deg: float = 0.0) -> Path:
    """``plants``: the truths every evaluation runs on (``thesis``, ``hydrodynamic``);
    ``current`` [m/s] towards ``current_direction_deg``, on the hydrodynamic plant."""
    plants = list(dict.fromkeys(check_plant(p) for p in plants))
    if current is not None and "hydrodynamic" not in plants:
        raise ValueError(f"--current {current} m/s needs 'hydrodynamic' in --plants (the "
                         f"thesis plant has no ocean current; --plants is {plants})")
    plant_kw = [plant_kwargs(p, current if p == "hydrodynamic" else None,
                             current_direction_deg) for p in plants]
    require_rl("kambara compare (it trains PPO)")
    t_start = time.time()
    default_steps, default_seeds = PROFILES["quick" if quick else "default"]
    timesteps = timesteps or default_steps
    n_seeds = seeds or default_seeds
    cfg = load_train_config(config, "Kambara-DepthHeading-v0")   # fail early on bad config
    requested = Path(out)
    out = partial_dir(requested)          # renamed to `requested` when complete
    log(f"building the results in {out}")
    runs_root = out / "runs"

    log(f"[1/3] training PPO on truth and on filtered, {timesteps} steps each ...")
    t0 = time.time()
    args = [(cfg, obs, str(runs_root), timesteps, seed) for obs in ("truth", "filtered")]
    if workers > 1:
        with process_pool(2) as pool:
            runs = list(pool.map(_train_one, args))
    else:
        runs = [_train_one(a) for a in args]
    t_train = time.time() - t0
    log(f"      done in {t_train:.0f} s: {', '.join(runs)}")

    log(f"[2/3] evaluating on {n_seeds} paired seeds ...")
    t0 = time.time()
    seed_list = list(range(1000 + seed, 1000 + seed + n_seeds))
    ctrls = ["pid", "lqg"] + [f"ppo:{r}" for r in runs] + ["zero"]
    several = plants != ["thesis"]
    jobs = []
    for pk in plant_kw:
        jobs += make_jobs(ctrls, ["truth", "filtered"], ["kf"], seed_list,
                          "Kambara-DepthHeading-v0", {"sensors": "thesis", **pk},
                          {"task": "DepthHeading", "sensors": "thesis",
                           **plant_labels(pk, several)})
        for suite in ("thesis", "positioning"):
            jobs += make_jobs(["pid", "lqg", "zero"], ["truth", "filtered"], ["kf"],
                              seed_list, "Kambara-StationKeeping-v0", {"sensors": suite, **pk},
                              {"task": "StationKeeping", "sensors": suite,
                               **plant_labels(pk, several)})
    results = run_jobs(split(jobs, max(1, (n_seeds + 1) // 2)), workers=workers,
                       progress=False)
    t_eval = time.time() - t0
    log(f"      done in {t_eval:.0f} s")

    log("[3/3] writing the report ...")
    files = write_report(out, results, "kambara compare", seed=seed, plots=plots,
                         split_keys=("task", "sensors", "plant") if several
                         else ("task", "sensors"))
    rows = [r for res in results for r in res["rows"]]
    table = headline(rows, seed, ("task", "sensors", "plant", "current", "controller")
                     if several else ("task", "sensors", "controller"))
    wall = time.time() - t_start
    text = (f"# kambara compare{' --quick' if quick else ''}\n\n"
            f"PPO: {timesteps} steps per observation source ({cfg['config_file']}); "
            f"{n_seeds} paired seeds per cell; estimator kf; plant(s) "
            f"{', '.join(plants)}. Mean [95 % bootstrap CI]; "
            "price = filtered - truth, paired by seed. pos RMSE is depth-only for "
            "DepthHeading, 3-D for StationKeeping.\n\n" + table +
            f"\nWall time: {wall:.0f} s (training {t_train:.0f} s, evaluation "
            f"{t_eval:.0f} s) with {workers} worker process(es).\n")
    atomic_write_text(out / "compare.md", text)
    final = publish_dir(out, requested)
    if final != requested:
        log(f"{requested} exists; wrote {final} instead (results are never overwritten)")
    log(text)
    log(f"files: {final}/compare.md, " + ", ".join(sorted(p.name for p in files.values())))
    return final
