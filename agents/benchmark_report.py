"""The files of `kambara benchmark`: tables (CSV, Markdown) and plots (PNG).

``benchmark.md``  the headline table (IQM return and success rate with 95 % stratified
                  bootstrap CIs, probability of improvement over KF + MLP), the price of
                  estimation, wall time and env steps/s of every run, the settings
``table.csv``     the headline table's numbers
``price.csv``     price of estimation (filtered - truth, paired by training and episode seed)
``runs.csv``      one row per run: scores, wall time, env steps/s
``episodes.csv``  every evaluation episode
``profiles_<task>.png``, ``curves_<task>.png``  performance profiles, IQM learning curves

An episode is a *success* when it did not end early (surface, depth or attitude limit)
and the vehicle spent at least half of it inside the task tolerance.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from agents import benchmark_stats as bs
from agents.report import _plt, cell, write_csv
from agents.stats import price_of_estimation
from kambara_env._io import atomic_savefig, atomic_write_text

SUCCESS_TIME_IN_TOL = 0.5
PRICE_METRICS = ("return", "time_in_tol", "pos_rmse_m")


def episode_success(row: dict) -> float:
    return float(row["failed"] == 0 and row["time_in_tol"] >= SUCCESS_TIME_IN_TOL)


def run_scores(results: list[dict]) -> list[dict]:
    """Per run: the mean return and success rate over its paired evaluation episodes on
    its own observation, with its wall time and env steps/s."""
    out = []
    for r in results:
        own = [e for e in r["rows"] if e["observation"] == r["observation"]]
        out.append({"task": r["task"], "method": r["method"], "seed": r["seed"],
                    "run": r["run"], "observation": r["observation"], "episodes": len(own),
                    "return": float(np.mean([e["return"] for e in own])),
                    "success": float(np.mean([episode_success(e) for e in own])),
                    "timesteps": r["timesteps"], "wall_s": r["wall_s"],
                    "steps_per_s": r["steps_per_s"]})
    return out


def _by_task_method(runs: list[dict]) -> dict[str, dict[str, list[dict]]]:
    out: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in runs:
        out[r["task"]][r["method"]].append(r)
    return out


def headline(runs: list[dict], baseline: str, labels: dict[str, str], seed: int = 0,
             reps: int = bs.N_REPS) -> list[dict]:
    """Per task and method: IQM return and success rate [95 % CI] over runs, and the
    probability of improvement of the return over ``baseline``."""
    table = []
    for k, (task, per) in enumerate(_by_task_method(runs).items()):
        ret = bs.iqm_ci({m: [r["return"] for r in v] for m, v in per.items()}, seed + k, reps)
        suc = bs.iqm_ci({m: [r["success"] for r in v] for m, v in per.items()}, seed + k, reps)
        base = [r["return"] for r in per.get(baseline, [])]
        for j, (m, v) in enumerate(per.items()):
            row = {"task": task, "method": m, "label": labels.get(m, m), "runs": len(v)}
            row["return"], row["return_lo"], row["return_hi"] = ret[m]
            row["success"], row["success_lo"], row["success_hi"] = suc[m]
            poi = ((math.nan,) * 3 if not base or m == baseline else
                   bs.probability_of_improvement([r["return"] for r in v], base, seed + j,
                                                 reps))
            row["p_improve"], row["p_improve_lo"], row["p_improve_hi"] = poi
            walls = [r["wall_s"] for r in v if r["timesteps"]]
            speeds = [r["steps_per_s"] for r in v if r["steps_per_s"]]
            row["wall_s"] = float(np.mean(walls)) if walls else math.nan
            row["steps_per_s"] = float(np.mean(speeds)) if speeds else math.nan
            table.append(row)
    return table


def price_rows(results: list[dict], seed: int = 0) -> list[dict]:
    """The price of estimation of every method evaluated on both ``filtered`` and
    ``truth``, as ``kambara compare`` computes it, paired by (training seed, episode)."""
    rows = [{"task": e["task"], "method": e["method"], "observation": e["observation"],
             "seed": (e["train_seed"], e["seed"]), **{m: e[m] for m in PRICE_METRICS}}
            for r in results for e in r["rows"]]
    out = price_of_estimation(rows, seed, PRICE_METRICS)
    for r in out:
        r.pop("seed", None)
    return out


def _fmt(row: dict, key: str, f: str = ".1f") -> str:
    v, lo, hi = row[key], row[f"{key}_lo"], row[f"{key}_hi"]
    return "-" if not math.isfinite(v) else f"{v:{f}} [{lo:{f}}, {hi:{f}}]"


def headline_markdown(table: list[dict], baseline_label: str) -> str:
    head = ["task", "method", "runs", "IQM return", "IQM success rate",
            f"P(return > {baseline_label})", "wall s/run", "env steps/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        lines.append("| " + " | ".join([
            r["task"], r["label"], str(r["runs"]), _fmt(r, "return"), _fmt(r, "success", ".2f"),
            _fmt(r, "p_improve", ".2f"), "-" if math.isnan(r["wall_s"]) else f"{r['wall_s']:.0f}",
            "-" if math.isnan(r["steps_per_s"]) else f"{r['steps_per_s']:.0f}"]) + " |")
    return "\n".join(lines) + "\n"


def price_markdown(price: list[dict], labels: dict[str, str]) -> str:
    head = ["task", "method", "pairs"] + [f"{m} price" for m in PRICE_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in price:
        lines.append("| " + " | ".join([r["task"], labels.get(r["method"], r["method"]),
                                        str(r["n"])] + [cell(r, m) for m in PRICE_METRICS])
                     + " |")
    return "\n".join(lines) + "\n"


def runs_markdown(runs: list[dict]) -> str:
    head = ["task", "method", "seed", "env steps", "wall [s]", "env steps/s", "return",
            "success"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in runs:
        sps = "-" if not r["steps_per_s"] else f"{r['steps_per_s']:.0f}"
        lines.append(f"| {r['task']} | {r['method']} | {r['seed']} | {r['timesteps']} | "
                     f"{r['wall_s']:.1f} | {sps} | {r['return']:.1f} | {r['success']:.2f} |")
    return "\n".join(lines) + "\n"


def plot_profiles(runs: list[dict], labels: dict[str, str], task: str, path: Path,
                  seed: int = 0, reps: int = bs.N_REPS) -> Path:
    """Fraction of runs whose mean return exceeds tau, with 95 % CI bands (a picture:
    30 thresholds, a quarter of the table's resamples)."""
    per = _by_task_method(runs)[task]
    scores = {m: [r["return"] for r in v] for m, v in per.items()}
    allv = np.concatenate([np.asarray(v) for v in scores.values()])
    taus = np.linspace(allv.min() - 1e-9, allv.max() + 1e-9, 30)
    prof = bs.performance_profile(scores, taus, seed, max(1, reps // 4))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, (m, (p, ci)) in enumerate(prof.items()):
        col = f"C{k % 10}"
        ax.plot(taus, p, color=col, label=labels.get(m, m))
        ax.fill_between(taus, ci[0], ci[1], color=col, alpha=0.15)
    ax.set_xlabel("mean return over the paired evaluation episodes, tau")
    ax.set_ylabel("fraction of runs with return > tau")
    ax.set_title(f"{task}: performance profiles (95 % stratified bootstrap CIs)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_curves(results: list[dict], labels: dict[str, str], task: str, path: Path,
                seed: int = 0, reps: int = bs.N_REPS) -> Path | None:
    """IQM over runs of the EvalCallback return vs env steps, 95 % CI bands (a picture:
    a quarter of the table's resamples)."""
    per: dict[str, list[dict]] = defaultdict(list)
    for r in results:
        if r["task"] == task and r["curve_returns"]:
            per[r["method"]].append(r)
    if not per:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, (m, v) in enumerate(per.items()):
        n = min(len(r["curve_returns"]) for r in v)
        steps = np.median([r["curve_steps"][:n] for r in v], axis=0)
        iqm, lo, hi = bs.iqm_curve([r["curve_returns"][:n] for r in v], seed + k,
                                   max(1, reps // 4))
        col = f"C{k % 10}"
        ax.plot(steps, iqm, marker="o", ms=3, color=col, label=f"{labels.get(m, m)} ({len(v)})")
        ax.fill_between(steps, lo, hi, color=col, alpha=0.15)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (IQM over runs)")
    ax.set_title(f"{task}: learning curves, IQM with 95 % CI (runs in brackets)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_benchmark_report(out: Path, results: list[dict], settings: dict,
                           seed: int = 0, reps: int = bs.N_REPS) -> dict[str, Path]:
    from agents.benchmark import BASELINE, METHODS

    labels = {m: METHODS[m].label for m in METHODS}
    runs = run_scores(results)
    table = headline(runs, BASELINE, labels, seed, reps)
    price = price_rows(results, seed)
    files = {"runs_csv": write_csv(out / "runs.csv", runs),
             "episodes_csv": write_csv(out / "episodes.csv",
                                       [e for r in results for e in r["rows"]]),
             "table_csv": write_csv(out / "table.csv", table),
             "price_csv": write_csv(out / "price.csv", price),
             "settings": atomic_write_text(out / "settings.json",
                                           json.dumps(settings, indent=2, default=str))}
    for task in dict.fromkeys(r["task"] for r in runs):
        files[f"profiles_{task}"] = plot_profiles(runs, labels, task,
                                                  out / f"profiles_{task}.png", seed, reps)
        curve = plot_curves(results, labels, task, out / f"curves_{task}.png", seed, reps)
        if curve is not None:
            files[f"curves_{task}"] = curve
    files["benchmark_md"] = atomic_write_text(out / "benchmark.md", _markdown(
        table, price, runs, settings, labels[BASELINE], labels))
    return files


def _markdown(table, price, runs, settings, baseline_label, labels) -> str:
    n_eval = len(settings["eval_seeds"])
    steps = settings.get("episode_steps")
    episodes = "" if steps is None else f" of {steps} steps (shortened)"
    return (f"# kambara benchmark{' --quick' if settings['quick'] else ''}\n\n"
            f"{settings['seeds']} training seeds per learner, {settings['timesteps']} env "
            f"steps per run, {n_eval} paired evaluation episodes{episodes} per run (seeds "
            f"{settings['eval_seeds'][0]}..{settings['eval_seeds'][-1]}). A run's score is "
            "its mean over those episodes; IQM over runs with 95 % stratified bootstrap "
            f"CIs (rliable, {settings.get('reps', bs.N_REPS)} resamples). Success: no early "
            f"termination and at least {SUCCESS_TIME_IN_TOL:.0%} of the steps inside the "
            "task tolerance. "
            f"P(return > {baseline_label}): rliable's probability of improvement. "
            "PID and LQG are deterministic: one 'run' each.\n\n"
            + headline_markdown(table, baseline_label)
            + "\n## Price of estimation (filtered - truth, paired; mean [95 % CI])\n\n"
            + price_markdown(price, labels)
            + "\n## Runs\n\n" + runs_markdown(runs)
            + f"\nWall time: {settings['wall_s']:.0f} s with {settings['workers']} "
            f"worker(s) ({settings['reused_runs']} runs reused from disk).\n"
            + "".join(f"\n{n}" for n in settings["skipped"]))
