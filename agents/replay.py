"""``kambara replay LOG --estimator X``: any estimator over a recording, offline.

The estimator is built exactly as the env builds it (a
:class:`~kambara_env.envs.env.KambaraEnv` made from the recorded settings with only
``estimator`` replaced), started from the recorded initial estimate and std, and fed
each step's samples and the filter's thrust the way the env's Python step fuses them:
the estimator's compiled fusion (``kf``, ``ekf``, ``ukf``:
:meth:`~kambara_env.fusion.estimation.StateEstimator.fuse_compiled`) where it applies,
else :func:`~kambara_env.fusion.hosted.fuse_step`, the env's own per-step loop; the
recorded estimator takes the path it took online (``fusion_path`` in the metadata). So
replaying a recording with the estimator that ran online gives the online estimate
bit-for-bit where the env took a Python step; the built-in ``kf`` online normally runs
the one compiled step, equal to rounding.

Scores per episode are those of :func:`agents.evaluate.run_episode` for the estimate:
``est_pos_rmse_m`` (x, y, z), ``est_depth_rmse_m``, ``est_heading_rmse_deg``, ``nees``
(mean over steps of e' P^-1 e / 12) and ``nis`` (mean over steps with samples of the
step's NIS sum over its degrees of freedom).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.record import COLUMNS, FILES, MAX_DIM, SCHEMA_VERSION
from kambara_env.fusion.hosted import EstimatorError
from kambara_env.vehicle.dynamics import STATE_NAMES, THRUSTER_NAMES

SCORES = ("est_pos_rmse_m", "est_depth_rmse_m", "est_heading_rmse_deg", "nees", "nis")
_X, _Y, _Z, _PSI = 0, 2, 4, 10


class LogError(ValueError):
    """A recording that cannot be replayed (names the file and what is wrong)."""


@dataclass
class Log:
    """One recording folder: its metadata and its three tables as numpy columns."""

    path: Path
    meta: dict
    episodes: dict
    steps: dict
    samples: dict


def find_logs(path: str | Path) -> list[Path]:
    """The recording folders at ``path``: itself, or (a benchmark) its sub-folders."""
    path = Path(path)
    if not path.is_dir():
        raise LogError(f"replay log {str(path)!r}: no such folder (expected a folder "
                       "written by 'kambara record')")
    if (path / "episodes.parquet").exists():
        return [path]
    subs = sorted(p.parent for p in path.glob("*/episodes.parquet"))
    if not subs:
        raise LogError(f"replay log {str(path)!r}: no episodes.parquet in it or in its "
                       "sub-folders (expected a folder written by 'kambara record')")
    return subs


def load_log(folder: str | Path) -> Log:
    """Read and check one recording: every file present, of schema
    :data:`SCHEMA_VERSION`, with every column of :data:`agents.record.COLUMNS`."""
    import pyarrow.parquet as pq

    folder = Path(folder)
    tables, meta = {}, None
    for name in FILES:
        path = folder / f"{name}.parquet"
        if not path.is_file():
            raise LogError(f"replay log {str(folder)!r}: file {path.name} is missing")
        table = pq.read_table(path)
        raw = table.schema.metadata or {}
        version = raw.get(b"kambara.schema_version")
        if version is None:
            raise LogError(f"{path}: no 'kambara.schema_version' metadata; not a "
                           "'kambara record' file")
        version = json.loads(version)
        if version != SCHEMA_VERSION:
            raise LogError(f"{path}: schema version {version!r}; this kambara reads "
                           f"version {SCHEMA_VERSION} (record it again with this version)")
        missing = [c for c in COLUMNS[name] if c not in table.column_names]
        if missing:
            raise LogError(f"{path}: column(s) {missing} missing; schema version "
                           f"{SCHEMA_VERSION} has {list(COLUMNS[name])}")
        tables[name] = {c: table.column(c).to_numpy(zero_copy_only=False)
                        for c in COLUMNS[name]}
        meta = {k.decode()[len("kambara."):]: json.loads(v) for k, v in raw.items()
                if k.startswith(b"kambara.")}
    return Log(folder, meta, tables["episodes"], tables["steps"], tables["samples"])


def build_estimator(log: Log, spec):
    """The estimator ``spec`` as the env would build it for the recorded settings:
    (estimator, sensor names, sensor dims)."""
    return build_replay(log, spec)[:3]


def build_replay(log: Log, spec):
    """:func:`build_estimator` plus the env's health monitor
    (:mod:`kambara_env.fusion.health`), which isolates sensors exactly as online."""
    from kambara_env.envs.env import KambaraEnv
    from kambara_env.fusion.hosted import check_spec

    try:
        check_spec(spec)
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"--estimator {spec!r}: {exc}") from None
    settings = dict(log.meta["settings"], estimator=spec)
    env = KambaraEnv(**settings)
    names = [s.name for s in env.suite.sensors]
    recorded = [s["name"] for s in log.meta["sensors"]]
    if names != recorded:
        raise LogError(f"{log.path}: the recorded sensors {recorded} differ from the "
                       f"suite its settings build now {names}")
    return env.estimator, names, [s.dim for s in env.suite.sensors], env.health


class EstimateScore:
    """Accumulates the estimate scores of one episode (:data:`SCORES`)."""

    def __init__(self):
        self.n = 0
        self.epos2 = self.edep2 = self.ehead2 = 0.0
        self.nees, self.n_nees, self.nis, self.n_nis = 0.0, 0, 0.0, 0

    def add(self, e: np.ndarray, P: np.ndarray, nis_sum: float, nis_dof: int) -> None:
        """One step: error ``e`` (12,) (heading wrapped), covariance ``P`` (12, 12) and the
        step's NIS sum over ``nis_dof`` degrees of freedom."""
        self.n += 1
        ep = e[[_X, _Y, _Z]]
        self.epos2 += float(ep @ ep)
        self.edep2 += float(e[_Z]) ** 2
        self.ehead2 += float(e[_PSI]) ** 2
        try:
            q = float(e @ np.linalg.solve(P, e)) / len(e)
            if math.isfinite(q):
                self.nees += q
                self.n_nees += 1
        except np.linalg.LinAlgError:
            pass
        if nis_dof and math.isfinite(nis_sum):
            self.nis += nis_sum / nis_dof
            self.n_nis += 1

    def result(self) -> dict:
        n = self.n
        return {"est_pos_rmse_m": math.sqrt(self.epos2 / n),
                "est_depth_rmse_m": math.sqrt(self.edep2 / n),
                "est_heading_rmse_deg": math.degrees(math.sqrt(self.ehead2 / n)),
                "nees": self.nees / self.n_nees if self.n_nees else float("nan"),
                "nis": self.nis / self.n_nis if self.n_nis else float("nan")}


def replay_episode(log: Log, ep: int, est, names, dims,
                   health=None) -> tuple[dict, np.ndarray]:
    """Run ``est`` over episode ``ep``; returns (scores, estimate per step (steps, 12)).
    ``health`` (the env's monitor, :func:`build_replay`) isolates sensors as online."""
    from kambara_env.envs.observation import estimate_info_kernel
    from kambara_env.fusion.hosted import fuse_step

    E, S, Z = log.episodes, log.steps, log.samples
    row = int(np.flatnonzero(E["episode"] == ep)[0])
    x0 = np.array([E[f"x0_{s}"][row] for s in STATE_NAMES])
    std0 = np.array([E[f"std0_{s}"][row] for s in STATE_NAMES])
    rows = np.flatnonzero(S["episode"] == ep)
    srows = np.flatnonzero(Z["episode"] == ep)
    step_of = Z["step"][srows]
    bounds = np.searchsorted(step_of, np.arange(len(rows) + 1))
    idx_all = Z["sensor_index"][srows].astype(np.int32)
    t_all = Z["t"][srows]
    valid_all = Z["valid"][srows].astype(bool)
    values_all = np.column_stack([Z[f"z{k}"][srows] for k in range(MAX_DIM)])
    thrust = np.column_stack([S[f"thrust_{n}"][rows] for n in THRUSTER_NAMES])
    state = np.column_stack([S[s][rows] for s in STATE_NAMES])
    dt = float(log.meta["dt"])
    est.reset(x0, np.diag(std0**2))
    if health is not None:
        health.reset()
    score, out = EstimateScore(), np.empty((len(rows), len(STATE_NAMES)))
    for k, r in enumerate(rows):
        a, b = bounds[k], bounds[k + 1]
        t0 = float(S["t_start"][r])
        if not est.fuse_compiled(t0, dt, thrust[k], b - a, idx_all[a:b], t_all[a:b],
                                 values_all[a:b], valid_all[a:b], None,
                                 health):  # as kambara_env.envs.python_step.fuse
            fuse_step(est, k + 1, t0, dt, thrust[k], b - a, idx_all[a:b], t_all[a:b],
                      values_all[a:b], valid_all[a:b], names, dims, health=health)
        f = est.filter
        x, _, e = estimate_info_kernel(f.x, f.P, state[k])
        out[k] = x
        score.add(e, est.P, *est.step_nis())
    return score.result(), out


def online_estimate(log: Log, ep: int) -> np.ndarray:
    """The estimate the env reported online in episode ``ep`` (steps, 12)."""
    rows = np.flatnonzero(log.steps["episode"] == ep)
    return np.column_stack([log.steps[f"est_{s}"][rows] for s in STATE_NAMES])


def replay(path: str | Path, estimators: list[str]) -> list[dict]:
    """Score every estimator on every episode of the recording(s) at ``path``: rows of
    {scenario, estimator, episode, seed, SCORES..., max_dev_online} (the largest
    |replayed - online estimate|, when ``estimator`` is the recorded one, else NaN)."""
    rows = []
    for folder in find_logs(path):
        log = load_log(folder)
        for spec in estimators:
            est, names, dims, health = build_replay(log, spec)
            same = spec == log.meta["settings"]["estimator"]
            if same and log.meta.get("fusion_path") == "python":
                est.use_compiled = False  # the path the online estimator took
            for ep, seed in zip(log.episodes["episode"], log.episodes["seed"]):
                try:
                    scores, x = replay_episode(log, int(ep), est, names, dims, health)
                except EstimatorError as exc:  # which recording and episode
                    raise EstimatorError(f"{folder}, episode {int(ep)} (seed {int(seed)}): "
                                         f"{exc}") from exc
                dev = (float(np.max(np.abs(x - online_estimate(log, int(ep)))))
                       if same else float("nan"))
                rows.append({"scenario": folder.name, "estimator": spec, "episode": int(ep),
                             "seed": int(seed), **scores, "max_dev_online": dev})
    return rows


def summary_table(rows: list[dict]) -> str:
    """Markdown: mean of every score per scenario and estimator."""
    keys = sorted({(r["scenario"], r["estimator"]) for r in rows},
                  key=lambda k: (k[0], [r["estimator"] for r in rows].index(k[1])))
    head = ("| scenario | estimator | episodes | pos RMSE [m] | depth RMSE [m] | "
            "heading RMSE [deg] | NEES/dof | NIS/dof |")
    lines = [head, "|" + "---|" * 8]
    for sc, est in keys:
        sel = [r for r in rows if r["scenario"] == sc and r["estimator"] == est]
        m = {k: float(np.mean([r[k] for r in sel])) for k in SCORES}
        lines.append(f"| {sc} | {est} | {len(sel)} | {m['est_pos_rmse_m']:.4f} | "
                     f"{m['est_depth_rmse_m']:.4f} | {m['est_heading_rmse_deg']:.3f} | "
                     f"{m['nees']:.3f} | {m['nis']:.3f} |")
    return "\n".join(lines)


def write_results(out: str | Path, rows: list[dict], log: str | Path) -> Path:
    """``replay.csv`` (one row per scenario, estimator and episode) and ``summary.md``
    in ``out``, built in a partial folder and renamed when complete (never over an
    existing run)."""
    import csv
    import io

    from kambara_env._io import atomic_write_text, partial_dir, publish_dir

    partial = partial_dir(out)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(partial / "replay.csv", buf.getvalue())
    atomic_write_text(partial / "summary.md", f"# kambara replay {log}\n\n"
                      f"{summary_table(rows)}\n")
    return publish_dir(partial, out)
