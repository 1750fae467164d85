"""The ``kambara`` command: train, evaluate, sweep, compare, record, replay, benchmark
(``--help`` on each)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from agents.cli_parsers import parser as _parser


def _estimator_config(text: str | None) -> dict | None:
    """``--estimator-config``: a preset name of :mod:`kambara_env.fusion.settings`, or a
    YAML mapping (inline or a file)."""
    from kambara_env.fusion import settings

    if text is None:
        return None
    if text.upper() in settings.PRESETS:
        return dict(settings.PRESETS[text.upper()])
    return _yaml_mapping(text, "--estimator-config", "a mapping of estimator_config keys or "
                         f"one of the presets {sorted(settings.PRESETS)}")


def _yaml_mapping(text: str, flag: str, expected: str) -> dict:
    """The mapping of a YAML option: a file's contents if ``text`` names a file, else
    ``text`` itself; errors name ``flag`` and the value."""
    import yaml

    try:
        is_file = Path(text).is_file()
    except OSError:  # e.g. an inline mapping longer than a file name may be
        is_file = False
    try:
        data = yaml.safe_load(Path(text).read_text() if is_file else text)
    except yaml.YAMLError as exc:
        problem = str(exc).replace("\n", " ")
        raise ValueError(f"{flag} {text!r}: not valid YAML ({problem})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{flag} {text!r}: expected {expected}")
    return data


def _faults(parser, args) -> None:
    from agents.faults import faults

    _positive(parser, "--seeds", args.seeds)
    folder, _ = faults(args.scenarios, args.estimators, args.seeds, args.quick, args.out,
                       args.workers, estimator_config=_estimator_config(args.estimator_config))
    print((folder / "summary.md").read_text())


def _record(parser, args, check_env_id) -> None:
    from agents.record import blas_core, data_digest, load_benchmark, record

    if args.benchmark is not None:
        bench = load_benchmark(args.benchmark)
        scenarios, out = bench["scenarios"], args.out
        if out == parser.get_default("out"):
            out = f"results/benchmark/{bench['name']}"
    else:
        _positive(parser, "--seeds", args.seeds)
        _positive(parser, "--max-steps", args.max_steps)
        check_env_id(args.env, "--env")
        kwargs = {"sensors": args.sensors, **_env_kwargs(args.env_kwargs)}
        seeds = list(range(args.seed_base, args.seed_base + args.seeds))
        scenarios = [dict(name="run", env=args.env, seeds=seeds, controller=args.controller,
                          observation=args.observation, estimator=args.estimator,
                          max_steps=args.max_steps, env_kwargs=kwargs)]
        out = args.out
    folder, digest = record(out, scenarios)
    print(f"wrote {folder}; sha256 of its SHA256SUMS: {digest} (OpenBLAS kernel "
          f"{blas_core()}); data digest (every column but est_*): {data_digest(folder)}")


def _env_kwargs(text: str | None) -> dict:
    return {} if text is None else _yaml_mapping(text, "--env-kwargs",
                                                 "a mapping of env kwargs")


def _replay(args) -> None:
    from agents.replay import replay, summary_table, write_results

    rows = replay(args.log, args.estimator)
    print(summary_table(rows))
    if args.out is not None:
        print(f"wrote {write_results(args.out, rows, args.log)}")
    devs = [r["max_dev_online"] for r in rows if r["max_dev_online"] == r["max_dev_online"]]
    if devs:
        print(f"max |replayed - online estimate| of the recorded estimator: {max(devs):.3g}")


def _positive(parser, name: str, value: int) -> None:
    if value is not None and value <= 0:
        parser.error(f"{name} = {value}; expected a positive integer")


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    from agents.config import ConfigError, check_env_id
    from kambara_env.fusion.hosted import EstimatorError

    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # estimator import paths from here, as python -m finds

    sub = parser._subparsers._group_actions[0].choices[args.command]
    try:
        if args.command == "train":
            from agents.train import train

            _positive(sub, "--timesteps", args.timesteps)
            run = train(args.config, observation=args.observation, env_id=args.env,
                        seed=args.seed, runs_root=args.runs_dir, timesteps=args.timesteps,
                        progress=not args.no_progress, evaluate=not args.no_eval,
                        command=["kambara", *(argv if argv is not None else sys.argv[1:])])
            print(f"run directory: {run}")
        elif args.command == "evaluate":
            _evaluate(sub, args, check_env_id)
        elif args.command == "sweep":
            from agents.registry import check_spec, load_controller_config
            from agents.sweep import sweep

            _positive(sub, "--seeds", args.seeds)
            check_env_id(args.env, "--env")
            for spec in args.controller:
                check_spec(spec)
            sweep(args.factor, args.controller, args.estimator, args.seeds, args.env,
                  args.levels, args.out, args.workers, args.backend, args.address,
                  args.metric, controller_config=load_controller_config(
                      args.controller_config), plant=args.plant, current=args.current,
                  current_direction_deg=args.current_direction_deg,
                  estimator_config=_estimator_config(args.estimator_config))
        elif args.command == "record":
            _record(sub, args, check_env_id)
        elif args.command == "replay":
            _replay(args)
        elif args.command == "benchmark":
            from agents.benchmark import benchmark

            benchmark(args.out, quick=args.quick, seeds=args.seeds, timesteps=args.timesteps,
                      eval_seeds=args.eval_seeds, methods=args.methods, tasks=args.tasks,
                      workers=args.workers, backend=args.backend, address=args.address,
                      resume=args.resume, progress=not args.no_progress,
                      curve_points=args.curve_points)
        elif args.command == "faults":
            _faults(sub, args)
        elif args.command == "compare":
            from agents.compare import DEFAULT_CONFIG, compare

            _positive(sub, "--seeds", args.seeds)
            _positive(sub, "--timesteps", args.timesteps)
            compare(args.out, quick=args.quick, seeds=args.seeds, timesteps=args.timesteps,
                    workers=args.workers, config=args.config or DEFAULT_CONFIG,
                    plants=args.plants, current=args.current,
                    current_direction_deg=args.current_direction_deg)
    except EstimatorError as exc:  # the estimator's failure, not a command-line mistake
        print(f"kambara {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (ConfigError, ValueError, FileExistsError, RuntimeError) as exc:
        sub.error(str(exc))
    except KeyboardInterrupt:
        print(f"kambara {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


def _evaluate(parser, args, check_env_id) -> None:
    from agents.evaluate import make_jobs, run_jobs, split, with_estimator_config
    from agents.plants import plant_kwargs, plant_labels
    from agents.registry import check_spec, load_controller_config
    from agents.report import write_report
    from kambara_env._io import partial_dir, publish_dir

    _positive(parser, "--seeds", args.seeds)
    check_env_id(args.env, "--env")
    for spec in args.controller:
        check_spec(spec)
    cfg = load_controller_config(args.controller_config)
    seeds = list(range(args.seed_base, args.seed_base + args.seeds))
    task = args.env.split("-")[1]
    env_kwargs = with_estimator_config({"sensors": args.sensors, **plant_kwargs(
        args.plant or "thesis", args.current, args.current_direction_deg)},
        _estimator_config(args.estimator_config))
    jobs = make_jobs(args.controller, args.observation, args.estimator, seeds, args.env,
                     env_kwargs, {"task": task, "sensors": Path(args.sensors).stem,
                                  **plant_labels(env_kwargs)}, cfg)
    t0 = time.time()
    results = run_jobs(split(jobs, max(1, (args.seeds + 1) // 2)), workers=args.workers)
    partial = partial_dir(args.out)
    files = write_report(partial, results, "kambara evaluate", plots=not args.no_plots)
    summary = files["summary_md"].read_text()
    out = publish_dir(partial, args.out)
    print(summary)
    print(f"{len(jobs)} cells x {args.seeds} seeds in {time.time() - t0:.0f} s; wrote {out}")


if __name__ == "__main__":
    raise SystemExit(main())
