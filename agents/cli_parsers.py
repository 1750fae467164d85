"""The argument parsers of the ``kambara`` command (:mod:`agents.cli` runs them): one
sub-parser per job, each option with its help text."""

from __future__ import annotations

import argparse

OBSERVATIONS = ("truth", "sensors", "filtered", "filtered_uncertainty")
ESTIMATORS = ("kf", "ekf", "ukf", "complementary")
ESTIMATOR_HELP = (f"estimators inside the env (default: kf): {' '.join(ESTIMATORS)}, or an "
                  "import path package.module:Class of an estimator implementing "
                  "kambara_env.fusion.protocol (in the current folder or on PYTHONPATH)")
_OUT_HELP = ("results folder (default: %(default)s); built as <out>.partial-<pid> and renamed "
             "when complete; if <out> exists, <out>-2, <out>-3, ... (never overwritten)")
_WORKERS_HELP = "worker processes (default: %(default)s; 1 runs in this process)"


def _plant_options(parser, plants: bool = False) -> None:
    """--plant (or compare's --plants), --current, --current-direction-deg."""
    from agents.plants import MAX_CURRENT_MPS, PLANTS

    if plants:
        parser.add_argument("--plants", nargs="+", default=["thesis"], choices=PLANTS,
                            help="truths to evaluate on (default: thesis); 'thesis "
                            "hydrodynamic' adds the price of estimation on the Fossen-form "
                            "plant the filter does not know")
    else:
        parser.add_argument("--plant", default=None, choices=PLANTS,
                            help="the truth: thesis (the ground-frame model, default) or "
                            "hydrodynamic (Fossen form: added mass, quadratic damping, "
                            "current; the filter still believes the thesis model)")
    parser.add_argument("--current", type=float, default=None, metavar="SPEED",
                        help=f"constant ocean current [m/s] in [0, {MAX_CURRENT_MPS:g}] for "
                        "the hydrodynamic plant (default: none)")
    parser.add_argument("--current-direction-deg", type=float, default=0.0, metavar="DEG",
                        help="direction the current flows towards [deg], 0 = +x, 90 = +y "
                        "(default: %(default)s)")


def parser() -> argparse.ArgumentParser:
    """The ``kambara`` parser: one sub-parser per command."""
    from agents.evaluate import METRICS
    from kambara_env import TASK_IDS

    envs = sorted(TASK_IDS)
    p = argparse.ArgumentParser(prog="kambara", description=(
        "Controllers on the AUV Kambara's filtered state vs ground truth: train SB3 agents, "
        "evaluate controllers on paired seeds, sweep sensor/vehicle degradations, and the "
        "main comparison job."))
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                         help="one of train, evaluate, sweep, compare, record, replay, "
                         "benchmark, faults")
    _train_and_evaluate_parsers(sub, envs)
    _sweep_and_compare_parsers(sub, envs, METRICS)
    _record_and_replay_parsers(sub, envs)
    _benchmark_parser(sub)
    _faults_parser(sub)
    return p


def _benchmark_parser(sub) -> None:
    from agents.benchmark import DEFAULT_OUT, METHODS, TASKS

    b = sub.add_parser("benchmark", help="learned memory vs the Kalman filter: the grid of "
                       "learners x observations with reliable statistics",
                       description="Trains MLP, frame-stacked and LSTM PPO on sensors, "
                       "filtered, filtered_uncertainty and truth (and the asymmetric critic), "
                       "evaluates them with PID/LQG on paired seeds on DepthHeading (thesis "
                       "suite) and StationKeeping (positioning suite), and writes IQM tables "
                       "with stratified bootstrap CIs, probabilities of improvement over "
                       "KF + MLP, performance profiles and learning curves (rliable).")
    b.add_argument("--quick", action="store_true",
                   help="the CI-sized check: 2 training seeds, one PPO rollout (2048 env steps) "
                   "per run, 2 evaluation seeds, 200-step episodes, 500 bootstrap resamples")
    b.add_argument("--seeds", type=int, default=None,
                   help="training seeds per learner (default: 10, --quick 2)")
    b.add_argument("--timesteps", type=int, default=None,
                   help="env steps per training run (default: 300000, --quick 2048)")
    b.add_argument("--eval-seeds", type=int, default=None,
                   help="paired evaluation episodes per run (default: 10, --quick 2)")
    b.add_argument("--curve-points", type=int, default=None,
                   help="learning-curve evaluations per run, one episode each (default: 12, "
                   "--quick 2)")
    b.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help=f"methods of the grid (default: every one whose train configs are "
                   f"shipped): {' '.join(METHODS)}")
    b.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help=f"tasks (default: all): {' '.join(TASKS)}")
    b.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    b.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="local processes or a Ray cluster (default: %(default)s)")
    b.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    b.add_argument("--out", default=None,
                   help=_OUT_HELP.replace("%(default)s", f"{DEFAULT_OUT}, or with --resume the "
                                          "interrupted run's own <out>"))
    b.add_argument("--resume", default=None, metavar="PARTIAL",
                   help="the <out>.partial-<pid> folder of an interrupted benchmark: its "
                   "complete runs are reused, the others are trained")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")


def _train_and_evaluate_parsers(sub, envs: list[str]) -> None:
    t = sub.add_parser("train", help="train an SB3 agent from a YAML config",
                       description="Train PPO/SAC/TD3/RecurrentPPO from an rl-zoo3 style "
                       "YAML; writes runs/<env>__<algo>__<observation>__<seed>__<time>/. "
                       "Ctrl-C saves a loadable model.")
    t.add_argument("--config", required=True, help="YAML keyed by env id (configs/train/)")
    t.add_argument("--observation", default="filtered", choices=OBSERVATIONS,
                   help="what the agent observes (default: %(default)s)")
    t.add_argument("--env", default=None, help=f"env id block of the config; one of {envs}")
    t.add_argument("--seed", type=int, default=None, help="overrides the config's seed")
    t.add_argument("--timesteps", type=int, default=None, help="overrides n_timesteps")
    t.add_argument("--runs-dir", default="runs", help="parent of the run directory")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--no-eval", action="store_true", help="no EvalCallback")

    e = sub.add_parser("evaluate", help="controllers x observations x estimators x seeds",
                       description="Paired-seed evaluation; writes CSV, Markdown and plots.")
    e.add_argument("--controller", nargs="+", default=["pid", "lqg"],
                   help="pid lqr lqg random zero, or ALGO:RUN_DIR "
                        "(ppo/sac/td3/recurrent_ppo)")
    e.add_argument("--observation", nargs="+", default=["truth", "filtered"],
                   choices=OBSERVATIONS, help="observation sources (default: truth filtered)")
    e.add_argument("--estimator", nargs="+", default=["kf"], help=ESTIMATOR_HELP)
    _estimator_config_option(e)
    e.add_argument("--seeds", type=int, default=20,
                   help="number of paired seeds (default: %(default)s)")
    e.add_argument("--seed-base", type=int, default=0, help="first episode seed")
    e.add_argument("--env", default="Kambara-DepthHeading-v0", help=f"one of {envs}")
    e.add_argument("--sensors", default="thesis", help="sensor config name or YAML path")
    e.add_argument("--controller-config", default=None, help="YAML with pid/lqr gains")
    e.add_argument("--out", default="results/evaluate", help=_OUT_HELP)
    e.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    e.add_argument("--no-plots", action="store_true", help="CSV and Markdown only")
    _plant_options(e)



def _estimator_config_option(p, over: str | None = None) -> None:
    """``--estimator-config`` of evaluate, sweep and faults (``agents.cli._estimator_config``
    reads it)."""
    p.add_argument("--estimator-config", default=None, metavar="YAML|PRESET",
                   help="estimator_config for every estimator" + (f", {over}" if over else "")
                   + ": a YAML mapping (inline or a file) or a preset of "
                   "kambara_env.fusion.settings (LEGACY, DERIVED, ADAPTIVE; "
                   "COMPLEMENTARY_DERIVED for the complementary); a user estimator gets the "
                   "mapping as its factory's config")


def _sweep_and_compare_parsers(sub, envs: list[str], metrics) -> None:
    s = sub.add_parser("sweep", help="robustness study: performance vs degradation level",
                       description="Noise, dropouts, spikes, hard iron, thruster failure, "
                       "estimator mismatch on a grid; curves on filtered and truth and the "
                       "price of estimation.")
    s.add_argument("--factor", nargs="+", default=["noise_scale"],
                   help="noise_scale dropout spike hard_iron thruster mismatch current "
                   "plant")
    s.add_argument("--levels", nargs="+", default=None,
                   help="grid for a single factor (default: the factor's own): numbers, or "
                   "plant names for the plant factor")
    s.add_argument("--controller", nargs="+", default=["pid", "lqg"],
                   help="controllers, as for evaluate (default: pid lqg)")
    s.add_argument("--estimator", nargs="+", default=["kf"], help=ESTIMATOR_HELP)
    _estimator_config_option(s)
    s.add_argument("--seeds", type=int, default=5,
                   help="paired seeds per level (default: %(default)s)")
    s.add_argument("--env", default="Kambara-DepthHeading-v0", help=f"one of {envs}")
    s.add_argument("--metric", default="return", choices=metrics, metavar="METRIC",
                   help=f"metric of the curves, one of: {', '.join(metrics)} "
                   "(default: %(default)s)")
    s.add_argument("--controller-config", default=None, help="YAML with pid/lqr gains")
    s.add_argument("--out", default="results/sweep", help=_OUT_HELP)
    s.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    s.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="local processes or a Ray cluster (default: %(default)s)")
    s.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    _plant_options(s)

    c = sub.add_parser("compare", help="the main job: PPO (truth, filtered) vs PID and LQG",
                       description="Trains PPO briefly on truth and on filtered observations, "
                       "evaluates it with PID and LQG on both sources (depth and heading "
                       "hold; station keeping with the thesis and positioning suites) and "
                       "writes results/compare/.")
    c.add_argument("--quick", action="store_true", help="short training, fewer seeds")
    c.add_argument("--out", default="results/compare", help=_OUT_HELP)
    c.add_argument("--seeds", type=int, default=None,
                   help="paired seeds per cell (default: 20, --quick 8)")
    c.add_argument("--timesteps", type=int, default=None,
                   help="PPO steps per source (default: 600000, --quick 120000)")
    c.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    c.add_argument("--config", default=None, help="PPO config (configs/train/ppo_compare.yaml)")
    _plant_options(c, plants=True)


def _record_and_replay_parsers(sub, envs: list[str]) -> None:
    r = sub.add_parser("record", help="record episodes to Parquet (input of replay)",
                       description="Runs episodes and writes every sensor sample, the filter's "
                       "thrust, the true state and the online estimate to Parquet "
                       "(README: Record and replay).")
    r.add_argument("--benchmark", default=None,
                   help="record a shipped benchmark (configs/benchmark/NAME.yaml, e.g. "
                   "estimators_v1) or a YAML path; the options below are then ignored")
    r.add_argument("--env", default="Kambara-DepthHeading-v0", help=f"one of {envs}")
    r.add_argument("--sensors", default="thesis", help="sensor config name or YAML path")
    r.add_argument("--controller", default="pid", help="pid lqr lqg random zero, or ALGO:RUN_DIR")
    r.add_argument("--observation", default="truth", choices=OBSERVATIONS,
                   help="what the controller observes (default: %(default)s)")
    r.add_argument("--estimator", default="kf", help="the online estimator; "
                   + ESTIMATOR_HELP)
    r.add_argument("--seeds", type=int, default=2, help="episodes (default: %(default)s)")
    r.add_argument("--seed-base", type=int, default=0, help="first episode seed")
    r.add_argument("--max-steps", type=int, default=None,
                   help="episode length limit in control steps (default: the env's)")
    r.add_argument("--env-kwargs", default=None,
                   help="more env kwargs (faults: thruster_failures, sensors mapping, ...) "
                   "as a YAML file or an inline YAML/JSON mapping")
    r.add_argument("--out", default="results/record", help=_OUT_HELP)

    p = sub.add_parser("replay", help="score estimators offline on a recording",
                       description="Runs each estimator over a 'kambara record' folder through "
                       "the env's own fusion loop and scores it as evaluate does.")
    p.add_argument("log", metavar="LOG", help="a recording folder (or a benchmark's, "
                   "with one sub-folder per scenario)")
    p.add_argument("--estimator", nargs="+", default=["kf"], help=ESTIMATOR_HELP)
    p.add_argument("--out", default=None, help="also write replay.csv (per episode) and "
                   "summary.md to this folder (built as <out>.partial-<pid>, renamed when "
                   "complete, never overwritten)")


def _faults_parser(sub) -> None:
    from agents.fault_scenarios import FAULT_TYPES

    f = sub.add_parser("faults", help="fault scenarios x estimators x seeds: detection, "
                       "recovery and error statistics",
                       description="Runs fault scenario files (configs/faults/*.yaml; fault "
                       f"types {', '.join(FAULT_TYPES)}) with each estimator on paired seeds "
                       "and writes results/faults/: episodes.csv, summary.csv, summary.md "
                       "(RMSEs, NEES/NIS, detection rate, time to detect, false alarms, time "
                       "to recover, with bootstrap CIs), sigma_<scenario>.png and "
                       "detection_delay.png (README: Robustness: kambara faults).")
    f.add_argument("--scenarios", nargs="+", default=None,
                   help="scenario names (configs/faults/) or YAML paths (default: every "
                   "shipped scenario)")
    f.add_argument("--estimators", "--estimator", nargs="+", default=["kf"],
                   dest="estimators", help=ESTIMATOR_HELP)
    f.add_argument("--seeds", type=int, default=None,
                   help="paired seeds per scenario (default: the scenario's, --quick 2)")
    f.add_argument("--quick", action="store_true", help="2 seeds per scenario")
    f.add_argument("--out", default="results/faults", help=_OUT_HELP)
    f.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    _estimator_config_option(f, "over the scenario's")
