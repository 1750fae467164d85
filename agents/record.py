"""``kambara record``: episodes written to Parquet, the input of ``kambara replay``.

A recording is a folder of three Parquet files (schema :data:`SCHEMA_VERSION`, the
README's *Record and replay* table): ``episodes.parquet`` (one row per episode: seed,
length, the initial estimate and its std), ``steps.parquet`` (one row per control step:
the filter's thrust, the true state, the online estimate) and ``samples.parquet`` (one
row per sensor sample: time stamp, sensor, validity, value). Every file carries the
same key-value metadata (``kambara.*``): the schema version, the env id and its
resolved settings (sensors, estimator, faults, ...), the controller, the seeds, the
fault schedule and which fusion path the online estimator took. A benchmark
(``configs/benchmark/NAME.yaml``: scenarios x seeds) writes one such folder per
scenario and a ``SHA256SUMS`` of every file; nothing in it depends on the wall clock,
so recording the same benchmark again gives the same bytes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from kambara_env.vehicle.dynamics import STATE_NAMES, THRUSTER_NAMES

SCHEMA_VERSION = 1
MAX_DIM = 6
"""Value columns ``z0..z5`` per sample (the widest sensor); unused ones are NaN."""
FILES = ("episodes", "steps", "samples")

# column name -> (Arrow type name, unit, meaning); the README table is this, in words
COLUMNS = {
    "episodes": {
        "episode": ("int32", "-", "episode number in this file, 0.."),
        "seed": ("int64", "-", "env.reset(seed=...)"),
        "steps": ("int32", "-", "control steps recorded"),
        "terminated": ("bool", "-", "ended by a termination (not the time limit)"),
        **{f"x0_{s}": ("float64", "SI", f"initial estimate of {s}") for s in STATE_NAMES},
        **{f"std0_{s}": ("float64", "SI", f"initial std of {s} (P0 = diag(std0^2))")
           for s in STATE_NAMES},
    },
    "steps": {
        "episode": ("int32", "-", "episode"),
        "step": ("int32", "-", "control step, 0.."),
        "t_start": ("float64", "s", "time at the start of the step (the estimator's t)"),
        "t_end": ("float64", "s", "time at its end (of the state columns)"),
        **{f"thrust_{n}": ("float64", "N", f"filter's thrust of {n} over the step")
           for n in THRUSTER_NAMES},
        **{s: ("float64", "SI", f"true {s} at t_end") for s in STATE_NAMES},
        **{f"est_{s}": ("float64", "SI", f"online estimate of {s} at t_end")
           for s in STATE_NAMES},
    },
    "samples": {
        "episode": ("int32", "-", "episode"),
        "step": ("int32", "-", "control step the sample falls in"),
        "t": ("float64", "s", "time stamp (delivery time)"),
        "sensor": ("string", "-", "sensor name (the suite's)"),
        "sensor_index": ("int16", "-", "index in the suite"),
        "valid": ("bool", "-", "False: dropout / out of range (not fused)"),
        **{f"z{k}": ("float64", "SI", f"output {k} (the sensor's output_names order)")
           for k in range(MAX_DIM)},
    },
}


def jsonable(obj):
    """``obj`` with tuples and numpy values as JSON types (settings metadata)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    raise ValueError(f"env setting {obj!r} ({type(obj).__name__}) cannot be recorded; "
                     "use names, numbers, lists and mappings")


def fault_schedule(settings: dict) -> dict:
    """The faults of a run's settings: thruster failures and every sensor key that
    names a fault (dropout, spike, stuck, bias step, invalid window, fault)."""
    words = ("dropout", "spike", "stuck", "bias_step", "invalid", "fault")
    sensors = settings.get("sensors")
    per_sensor = {}
    if isinstance(sensors, dict):
        for name, cfg in (sensors.get("sensors") or {}).items():
            hits = {k: v for k, v in (cfg or {}).items() if any(w in k for w in words)}
            if hits:
                per_sensor[name] = hits
    return jsonable({"thruster_failures": settings.get("thruster_failures") or [],
                      "sensors": per_sensor})


class _Columns:
    """Column buffers of one table (lists of arrays, concatenated at the end)."""

    def __init__(self, table: str):
        self.table = table
        self.parts: dict[str, list] = {c: [] for c in COLUMNS[table]}

    def add(self, **cols) -> None:
        for name, value in cols.items():
            self.parts[name].append(np.atleast_1d(value))

    def arrow(self, metadata: dict):
        import pyarrow as pa

        arrays, fields = [], []
        for name, (typ, _, _) in COLUMNS[self.table].items():
            parts = self.parts[name]
            data = np.concatenate(parts) if parts else np.zeros(0)
            arr = (pa.array(data.astype(str).tolist(), pa.string()) if typ == "string"
                   else pa.array(data.astype(typ)))
            arrays.append(arr)
            fields.append(pa.field(name, arr.type))
        meta = {f"kambara.{k}": json.dumps(v, sort_keys=True) for k, v in metadata.items()}
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def record_episodes(env, ctrl, seeds: list[int], tables: dict[str, _Columns]) -> None:
    """Run one episode per seed with ``ctrl`` on ``env`` (a ``gym.make`` env, with its
    time limit) and append its rows to ``tables``."""
    u = env.unwrapped
    names = [s.name for s in u.suite.sensors]
    dims = [s.dim for s in u.suite.sensors]
    for ep, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        ctrl.reset(int(seed))
        x0, std0 = u.initial_estimate, u.initial_std
        step, terminated = 0, False
        while True:
            t_start = u.t
            obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))
            thrust = u.filter_thrusters.thrust.copy()
            tables["steps"].add(episode=ep, step=step, t_start=t_start, t_end=u.t,
                                **{f"thrust_{n}": thrust[i] for i, n in enumerate(THRUSTER_NAMES)},
                                **{s: info["state"][i] for i, s in enumerate(STATE_NAMES)},
                                **{f"est_{s}": info["estimate"][i]
                                   for i, s in enumerate(STATE_NAMES)})
            idx, times, values, valid = u.last_samples()
            z = np.full((len(idx), MAX_DIM), np.nan)
            for r, i in enumerate(idx):
                z[r, :dims[i]] = values[r, :dims[i]]
            tables["samples"].add(episode=np.full(len(idx), ep), step=np.full(len(idx), step),
                                  t=times, sensor=np.array([names[i] for i in idx], dtype=object),
                                  sensor_index=idx, valid=valid,
                                  **{f"z{k}": z[:, k] for k in range(MAX_DIM)})
            step += 1
            if terminated or truncated:
                break
        tables["episodes"].add(episode=ep, seed=seed, steps=step, terminated=bool(terminated),
                               **{f"x0_{s}": x0[i] for i, s in enumerate(STATE_NAMES)},
                               **{f"std0_{s}": std0[i] for i, s in enumerate(STATE_NAMES)})


def fusion_path(estimator) -> str:
    """``compiled`` if the online ``kf`` ran the compiled kernel, else ``python``."""
    cached = estimator.__dict__.get("_fusion")
    return "compiled" if cached is not None and cached[1] is not None else "python"


def record_run(folder: Path, env_id: str, seeds: list[int], controller: str = "pid",
               observation: str = "truth", estimator: str = "kf",
               env_kwargs: dict | None = None, max_steps: int | None = None,
               controller_config: dict | None = None, compiled: bool = True) -> dict:
    """Record ``seeds`` into the existing empty ``folder``; returns its metadata.
    ``compiled=False`` makes the online ``kf`` take the Python path (``fuse_step``)."""
    import gymnasium as gym
    import pyarrow.parquet as pq

    import kambara_env  # noqa: F401
    from agents.registry import make_controller

    kwargs = dict(env_kwargs or {})
    make_kw = {} if max_steps is None else {"max_episode_steps": int(max_steps)}
    env = gym.make(env_id, observation=observation, estimator=estimator, **kwargs, **make_kw)
    u = env.unwrapped
    if not compiled:
        u.estimator.use_compiled = False
    ctrl = make_controller(controller, env, controller_config)
    tables = {name: _Columns(name) for name in FILES}
    record_episodes(env, ctrl, seeds, tables)
    meta = {"schema_version": SCHEMA_VERSION, "env_id": env_id,
            "settings": jsonable(u.settings), "env_kwargs": jsonable(kwargs),
            "max_episode_steps": max_steps, "controller": controller,
            "controller_config": jsonable(controller_config or {}),
            "seeds": [int(s) for s in seeds], "dt": u.dt,
            "faults": fault_schedule(u.settings), "fusion_path": fusion_path(u.estimator),
            "sensors": [{"name": s.name, "type": s.TYPE, "dim": s.dim,
                         "outputs": list(s.OUTPUT_NAMES)} for s in u.suite.sensors]}
    env.close()
    for name in FILES:
        pq.write_table(tables[name].arrow(meta), folder / f"{name}.parquet")
    return meta


def write_checksums(folder: Path) -> str:
    """Write ``SHA256SUMS`` (``sha256sum`` format) of every Parquet file under
    ``folder``; returns the sha256 of that file, the recording's one checksum."""
    lines = [f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {p.relative_to(folder).as_posix()}"
             for p in sorted(folder.rglob("*.parquet"))]
    text = "\n".join(lines) + "\n"
    (folder / "SHA256SUMS").write_text(text)
    return hashlib.sha256(text.encode()).hexdigest()


ESTIMATE_PREFIX = "est_"
"""Columns of the online estimate: the only ones whose bits depend on the machine (the
``kf``'s matrix products run in OpenBLAS, whose kernel depends on the CPU)."""


def data_digest(folder: Path) -> str:
    """sha256 of the recording's values, every column but the online estimate's
    (:data:`ESTIMATE_PREFIX`): file, column name and the column's bytes in order. It
    depends neither on the Parquet encoding (the pyarrow version) nor on the CPU, so it
    checks a benchmark regenerated on any machine; ``SHA256SUMS`` checks the files."""
    import pyarrow.parquet as pq

    h = hashlib.sha256()
    for path in sorted(folder.rglob("*.parquet")):
        h.update(path.relative_to(folder).as_posix().encode() + b"\0")
        table = pq.read_table(path)
        for name in table.column_names:
            if name.startswith(ESTIMATE_PREFIX):
                continue
            column = table.column(name)
            if column.type == "string":
                data = "\0".join(column.to_pylist()).encode()
            else:
                data = np.ascontiguousarray(column.to_numpy()).tobytes()
            h.update(name.encode() + b"\0" + data)
    return h.hexdigest()


def blas_core() -> str:
    """The OpenBLAS kernel numpy runs on (``Haswell``, ``SkylakeX``, ...; ``unknown`` if
    it cannot be asked): the files' checksum, unlike :func:`data_digest`, holds per kernel."""
    import ctypes
    import glob
    import os

    libs = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*")
    for path in sorted(glob.glob(libs)):
        lib = ctypes.CDLL(path)
        for symbol in ("scipy_openblas_get_corename64_", "openblas_get_corename64_",
                       "openblas_get_corename"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode().strip()
    return "unknown"


def load_benchmark(name: str) -> dict:
    """The shipped benchmark ``configs/benchmark/<name>.yaml`` (or a YAML path), checked."""
    from kambara_env._config import load_yaml_mapping, resolve_config

    try:
        path = resolve_config("benchmark", name)
    except ValueError as exc:
        raise ValueError(f"--benchmark {name!r}: {exc}") from None
    data = load_yaml_mapping(path)
    scenarios = data.get("scenarios")
    if not isinstance(scenarios, list) or not scenarios:
        raise ValueError(f"{path}: 'scenarios' must be a non-empty list")
    allowed = {"name", "env", "seeds", "controller", "observation", "estimator",
               "max_steps", "env_kwargs"}
    for k, sc in enumerate(scenarios):
        missing = {"name", "env", "seeds"} - set(sc)
        extra = set(sc) - allowed
        if missing or extra:
            raise ValueError(f"{path}: scenario {k} ({sc.get('name', '?')}): missing "
                             f"{sorted(missing)}, unknown {sorted(extra)}; keys: "
                             f"{sorted(allowed)}")
    return {"path": path, "name": data.get("name", path.stem), "scenarios": scenarios}


def record(out: str | Path, scenarios: list[dict], compiled: bool = True) -> tuple[Path, str]:
    """Record every scenario (``record_run`` arguments by name; ``name`` becomes a
    sub-folder when there are several) under ``out``, built in a partial folder and
    renamed when complete (never over an existing run). Returns (folder, checksum)."""
    from kambara_env._io import partial_dir, publish_dir

    partial = partial_dir(out)
    try:
        for sc in scenarios:
            folder = partial / sc["name"] if len(scenarios) > 1 else partial
            folder.mkdir(exist_ok=True)
            record_run(folder, sc["env"], list(sc["seeds"]), sc.get("controller", "pid"),
                       sc.get("observation", "truth"), sc.get("estimator", "kf"),
                       sc.get("env_kwargs"), sc.get("max_steps"), compiled=compiled)
        digest = write_checksums(partial)
    except BaseException:
        import shutil

        shutil.rmtree(partial, ignore_errors=True)
        raise
    return publish_dir(partial, out), digest
