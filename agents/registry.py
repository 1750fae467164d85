"""Controller specs -> controller objects.

A spec is a name (``pid``, ``lqr``, ``lqg``, ``random``, ``zero``) or ``ALGO:RUN_DIR``
for a trained model (``ppo:runs/Kambara-DepthHeading-v0__ppo__filtered__0__...``,
``recurrent_ppo:RUN_DIR`` for an LSTM policy; a frame-stacked run is ``ppo:RUN_DIR`` too,
its ``run.json`` says how many observations it stacks).
Specs are plain strings so evaluation jobs can be sent to worker processes.
"""

from __future__ import annotations

from pathlib import Path

from agents.config import ALGOS, ConfigError
from agents.controllers import (
    LQR_DEFAULTS,
    PID_DEFAULTS,
    LQGController,
    LQRController,
    PIDController,
    RandomController,
    ZeroController,
)
from kambara_env._config import load_yaml_mapping

CLASSICAL = ("pid", "lqr", "lqg", "random", "zero")
VALID_SPECS = list(CLASSICAL) + [f"{a}:RUN_DIR" for a in ALGOS]


def check_spec(spec: str) -> str:
    """Validate a controller spec without building it (CLI argument checking)."""
    if not isinstance(spec, str):
        raise ConfigError(f"controller {spec!r}: expected a string; valid: {VALID_SPECS}")
    if spec in CLASSICAL:
        return spec
    algo, sep, run = spec.partition(":")
    if sep and algo in ALGOS:
        from agents.learned import require_rl

        require_rl(f"controller {spec!r}")
        if not Path(run).is_dir():
            raise ConfigError(f"controller {spec!r}: run directory {run!r} does not exist")
        return spec
    raise ConfigError(f"unknown controller {spec!r}; valid: {VALID_SPECS}")


def load_controller_config(path: str | Path | None) -> dict:
    """Gains and weights: {pid: {depth: [kp, ki, kd, i_limit, out_limit, i_zone], ...},
    lqr: {q: [10 weights], r: [5 weights]}}; omitted entries keep the defaults."""
    if path is None:
        return {}
    data = load_yaml_mapping(path)
    bad = sorted(set(data) - {"pid", "lqr"})
    if bad:
        raise ConfigError(f"{path}: unknown key(s) {bad}; valid: ['lqr', 'pid']")
    for axis, value in (data.get("pid") or {}).items():
        if axis not in PID_DEFAULTS:
            raise ConfigError(f"{path}: pid key '{axis}' unknown; valid: {sorted(PID_DEFAULTS)}")
        if (not isinstance(value, list) or len(value) not in (5, 6)
                or not all(isinstance(v, (int, float)) for v in value)):
            raise ConfigError(f"{path}: pid key '{axis}' = {value!r}; expected a list "
                              "[kp, ki, kd, i_limit, out_limit(, i_zone)] of numbers")
    for key, value in (data.get("lqr") or {}).items():
        if key not in LQR_DEFAULTS:
            raise ConfigError(f"{path}: lqr key '{key}' unknown; valid: {sorted(LQR_DEFAULTS)}")
        n = len(LQR_DEFAULTS[key])
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, (int, float)) and v >= 0 for v in value)):
            raise ConfigError(f"{path}: lqr key '{key}' = {value!r}; expected {n} numbers >= 0")
    return data


def make_controller(spec: str, env, config: dict | None = None):
    """Build the controller ``spec`` for ``env`` (its vehicle, control period and task)."""
    check_spec(spec)
    config = config or {}
    u = env.unwrapped
    position = u.task.name != "DepthHeading"
    source = u.settings["observation"]
    if spec in ("pid", "lqr", "lqg") and source == "sensors":
        raise ConfigError(f"controller {spec!r} reads the task-relative observation; "
                          f"observation 'sensors' (raw readings) is not one; use one of "
                          "['truth', 'filtered', 'filtered_uncertainty']")
    if spec == "pid":
        return PIDController(u.params, u.dt, position, config.get("pid"))
    if spec == "lqr":
        return LQRController(u.params, u.dt, position, config.get("lqr"))
    if spec == "lqg":
        return LQGController(u.params, u.dt, position, config.get("lqr"))
    if spec == "random":
        return RandomController()
    if spec == "zero":
        return ZeroController()
    from agents.learned import SB3Controller

    algo, _, run = spec.partition(":")
    ctrl = SB3Controller(run)
    if ctrl.meta["algo"] != algo:
        raise ConfigError(f"controller {spec!r}: {run} holds a {ctrl.meta['algo']} model, not "
                          f"{algo}")
    ctrl.name = run_label(ctrl.meta)
    ctrl.check_observation_space(env.observation_space)
    return ctrl


def run_label(meta: dict) -> str:
    """``algo[trained observation]`` of a run's ``run.json``, ``algo+stackK[...]`` for a
    run trained on the last K observations."""
    k = meta.get("frame_stack", 1)
    stack = f"+stack{k}" if isinstance(k, int) and k > 1 else ""
    return f"{meta.get('algo', '?')}{stack}[{meta.get('observation', '?')}]"


def controller_label(spec: str) -> str:
    """A short table label: the name, or :func:`run_label` of the run."""
    if spec in CLASSICAL:
        return spec
    import json

    algo, _, run = spec.partition(":")
    try:
        meta = json.loads((Path(run) / "run.json").read_text())
    except (OSError, ValueError):
        meta = {}
    return run_label({**meta, "algo": algo})


def controller_labels(specs) -> dict[str, str]:
    """Table labels for the controllers of one evaluation: :func:`controller_label`, and
    for trained runs that would share one (two PPO runs trained on ``filtered``) the run
    folder appended, ``ppo[filtered]#<run folder>``, so distinct runs are never pooled
    into one row. The same run given twice is an error."""
    specs = list(dict.fromkeys(specs))
    runs = {}
    for spec in specs:
        if spec not in CLASSICAL:
            run = Path(spec.partition(":")[2]).resolve()
            if run in runs:
                raise ConfigError(f"controller {spec!r}: the run {run} is already given as "
                                  f"{runs[run]!r}")
            runs[run] = spec
    labels = {s: controller_label(s) for s in specs}
    for label in set(labels.values()):
        same = [s for s in specs if labels[s] == label]
        if len(same) < 2:
            continue
        paths = [Path(s.partition(":")[2]).resolve().parts for s in same]
        depth = 1
        while len({p[-depth:] for p in paths}) < len(paths):
            depth += 1
        for s, parts in zip(same, paths):
            labels[s] = f"{label}#{'/'.join(parts[-depth:])}"
    return labels
