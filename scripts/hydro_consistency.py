"""The filters' consistency on the hydrodynamic plant, and the process noise that restores it.

Run: ``OPENBLAS_NUM_THREADS=1 python scripts/hydro_consistency.py [--seeds 4] [--workers 2]``.

The built-in filters predict with the thesis model; on ``plant="hydrodynamic"`` the truth
has added mass, quadratic damping and (optionally) an ocean current that they do not
know. This script measures, for PID acting on the true state (so every filter sees the
same trajectories), depth and heading hold with the thesis suite and station keeping
with the thesis and the positioning suites, with no current and with a constant
0.25 m/s current towards 45 deg:

1. NEES and NIS per degree of freedom (``agents.evaluate.run_episode``: the mean over
   the episode of e' P^-1 e / 12 and of NIS / dim), and the fraction of samples the
   filter's chi-square gate rejected, for kf, ekf and ukf at the default process noise,
   with 95 % percentile-bootstrap CIs over the seeds (``agents.stats``); the kf on the
   thesis plant as the reference;
2. a grid over ``estimator_config`` ``q_linear`` x ``q_angular`` with the kf, per
   scenario, keeping the pair whose NEES/dof is nearest 1 (in log);
3. kf, ekf and ukf at that pair, with CIs.

A consistent filter has NEES/dof and NIS/dof near 1; the target band here is
[0.8, 1.25]. Everything is seeded (episode seeds 3000..), so a rerun prints the same
tables.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from agents.stats import bootstrap_ci  # noqa: E402
from agents.workers import one_thread, process_pool  # noqa: E402

SCENARIOS = (("DepthHeading", "thesis"), ("StationKeeping", "thesis"),
             ("StationKeeping", "positioning"))
CURRENTS = {"none": {}, "0.25 m/s": {"model": "constant", "speed": 0.25,
                                     "direction_deg": 45.0}}
FILTERS = ("kf", "ekf", "ukf")
Q_LINEAR = (4e-4, 4e-3, 4e-2, 4e-1, 4.0)
Q_ANGULAR = (4e-4, 4e-3, 4e-2, 4e-1)
BAND = (0.8, 1.25)
SEED_BASE = 3000


def run_cell(cell: dict) -> dict:
    """One (plant, scenario, current, filter, Q) cell over its seeds: per-episode NEES/dof,
    NIS/dof, x-y estimate RMSE and the gated fraction of the fused samples."""
    import gymnasium as gym

    import kambara_env  # noqa: F401
    from agents.evaluate import run_episode
    from agents.registry import make_controller

    one_thread()
    kwargs = {"sensors": cell["sensors"], "plant": cell["plant"], "current": cell["current"],
              "estimator_config": cell["q"]}
    env = gym.make(f"Kambara-{cell['task']}-v0", observation="truth",
                   estimator=cell["filter"], **kwargs)
    ctrl = make_controller("pid", env, None)
    per = {"nees": [], "nis": [], "xy_rmse_m": [], "gated": []}
    for seed in cell["seeds"]:
        m, _, _ = run_episode(env, ctrl, seed)
        c = env.unwrapped.counters
        per["nees"].append(m["nees"])
        per["nis"].append(m["nis"])
        per["gated"].append(c["gated_updates"] / max(1, c["sensor_samples"]))
        per["xy_rmse_m"].append(math.sqrt(max(0.0, m["est_pos_rmse_m"] ** 2
                                              - m["est_depth_rmse_m"] ** 2)))
    env.close()
    return {**cell, **per}


def _cells(plants, filters, q_pairs, seeds, currents=tuple(CURRENTS)):
    return [{"plant": plant, "task": task, "sensors": sensors, "current_name": cname,
             "current": CURRENTS[cname], "filter": f, "q": q, "seeds": seeds}
            for plant in plants for task, sensors in SCENARIOS for cname in currents
            if not (plant == "thesis" and CURRENTS[cname])
            for f in filters for q in q_pairs(task, sensors, cname)]


def _run(cells, workers):
    if workers <= 1:
        return [run_cell(c) for c in cells]
    with process_pool(workers) as pool:
        return list(pool.map(run_cell, cells))


def _ci(values, rng, fmt=".2f"):
    mean, lo, hi = bootstrap_ci(values, rng)
    return f"{mean:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"


def _q_text(q):
    from kambara_env.fusion.settings import EstimatorSettings

    d = EstimatorSettings()
    return (f"{q.get('q_linear', d.q_linear):.0e} / {q.get('q_angular', d.q_angular):.0e}"
            if q else f"default ({d.q_linear:.0e} / {d.q_angular:.0e})")


def table(results, rng) -> str:
    head = ("plant", "task", "sensors", "current", "filter", "q_linear / q_angular", "n",
            "NEES/dof", "NIS/dof", "gated", "x-y RMSE [m]")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        lines.append("| " + " | ".join([
            r["plant"], r["task"], r["sensors"], r["current_name"], r["filter"],
            _q_text(r["q"]), str(len(r["seeds"])), _ci(r["nees"], rng), _ci(r["nis"], rng),
            _ci(r["gated"], rng, ".3f"), _ci(r["xy_rmse_m"], rng)]) + " |")
    return "\n".join(lines) + "\n"


def _log_distance(values) -> float:
    mean = float(np.mean(values))
    return abs(math.log(mean)) if mean > 0 and math.isfinite(mean) else math.inf


def best_pairs(grid_results) -> dict:
    """Per (task, sensors, current): the grid pair whose mean NEES/dof is nearest 1."""
    best: dict = {}
    for r in grid_results:
        key = (r["task"], r["sensors"], r["current_name"])
        d = _log_distance(r["nees"])
        if key not in best or d < best[key][0]:
            best[key] = (d, r["q"], float(np.mean(r["nees"])))
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="episodes per cell (default 4)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--phases", nargs="+", default=["default", "grid", "tuned"],
                    choices=("default", "grid", "tuned"), help="what to run (default: all; "
                    "tuned needs grid)")
    ap.add_argument("--tuned-filters", nargs="+", default=list(FILTERS), choices=FILTERS,
                    help="filters of phase 3 (default: kf ekf ukf)")
    ap.add_argument("--tuned-seeds", type=int, default=None,
                    help="episodes per cell of phase 3 (default: --seeds)")
    ap.add_argument("--currents", nargs="+", default=list(CURRENTS), choices=list(CURRENTS),
                    help="currents to run (default: both)")
    ap.add_argument("--preset", default=None, choices=("LEGACY", "DERIVED", "ADAPTIVE"),
                    help="phase 1 with this kambara_env.fusion.settings tuning instead of "
                    "the default")
    ap.add_argument("--grid-json", default=None, help="phase 2 writes the chosen pairs here; "
                    "phase 3 without phase 2 reads them from here")
    args = ap.parse_args(argv)
    for name, n in (("--seeds", args.seeds), ("--tuned-seeds", args.tuned_seeds)):
        if n is not None and n < 2:
            ap.error(f"{name} = {n}; expected at least 2 (bootstrap CIs)")
    if "tuned" in args.phases and "grid" not in args.phases and not args.grid_json:
        ap.error("--phases tuned needs grid or --grid-json (the pairs come from it)")
    seeds = list(range(SEED_BASE, SEED_BASE + args.seeds))
    t0, n_cells = time.time(), 0
    print(f"# Filter consistency on the hydrodynamic plant ({args.seeds} seeds per cell, "
          "PID on the true state, 600-step episodes)\n", flush=True)
    if "default" in args.phases:
        from kambara_env.fusion.settings import PRESETS

        q0 = dict(PRESETS[args.preset]) if args.preset else {}
        default = _run(_cells(("thesis",), ("kf",), lambda *_: [q0], seeds)
                       + _cells(("hydrodynamic",), FILTERS, lambda *_: [q0], seeds,
                                args.currents), args.workers)
        n_cells += len(default)
        print(f"## 1. {args.preset or 'Default'} process noise\n")
        print(table(default, np.random.default_rng(0)), flush=True)
    if "grid" in args.phases:
        grid = _run(_cells(("hydrodynamic",), ("kf",), lambda *_: [
            {"q_linear": ql, "q_angular": qa} for ql in Q_LINEAR for qa in Q_ANGULAR], seeds,
            args.currents), args.workers)
        n_cells += len(grid)
        best = best_pairs(grid)
        print(f"## 2. kf grid: q_linear in {list(Q_LINEAR)} x q_angular in {list(Q_ANGULAR)}"
              "\n")
        print("| task | sensors | current | best q_linear / q_angular | kf NEES/dof |")
        print("|---|---|---|---|---|")
        for (task, sensors, cname), (_, q, nees) in best.items():
            flag = "" if BAND[0] <= nees <= BAND[1] else " (outside the band)"
            print(f"| {task} | {sensors} | {cname} | {_q_text(q)} | {nees:.2f}{flag} |",
                  flush=True)
        if args.grid_json:
            Path(args.grid_json).write_text(json.dumps(
                {"/".join(k): q for k, (_, q, _) in best.items()}, indent=1))
    elif "tuned" in args.phases:
        best = {tuple(k.split("/", 2)): (None, q, None)
                for k, q in json.loads(Path(args.grid_json).read_text()).items()}
    if "tuned" in args.phases:
        tuned_seeds = list(range(SEED_BASE, SEED_BASE + (args.tuned_seeds or args.seeds)))
        tuned = _run(_cells(("hydrodynamic",), args.tuned_filters,
                            lambda task, sensors, cname: [best[(task, sensors, cname)][1]],
                            tuned_seeds, args.currents), args.workers)
        n_cells += len(tuned)
        print("\n## 3. At the chosen process noise\n")
        print(table(tuned, np.random.default_rng(1)))
    print(f"{n_cells} cells in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
