"""One control step of the compiled ``kf`` env, captured for the stage benchmarks
(``benchmarks/fusion.py``, ``benchmarks/step_stages.py``): a seeded single env (thesis
suite) after ``warm`` steps, with copies of its records taken just before the next step
and the step's sensor samples as the fusion received them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kambara_env.envs.env import KambaraEnv


@dataclass
class CapturedStep:
    """The env and, for the step [t, t + dt): the records before it (``before_*``),
    after it (the env's own, ``vehicles`` ... ``hydro``), and its fusion inputs."""

    env: KambaraEnv
    setup: np.ndarray
    tables: np.ndarray
    htables: np.ndarray
    vehicles: np.ndarray
    fstates: np.ndarray
    hstates: np.ndarray
    hydro: np.ndarray
    before_vehicles: np.ndarray
    before_fstates: np.ndarray
    before_hstates: np.ndarray
    command: np.ndarray
    t: float
    dt: float
    n: int


def capture(warm: int = 60, sensors="thesis", seed: int = 0) -> CapturedStep:
    """Run ``warm`` seeded steps, copy the records, run one more step."""
    env = KambaraEnv(sensors=sensors, estimator="kf")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(warm):
        env.step(rng.uniform(-0.5, 0.5, 5).astype(np.float32))
    rows = env._rows
    assert rows is not None, "the compiled step must have run"
    rows.refill_one(env._row)  # the refill the next step would do, before the copies
    before = (rows.rec.copy(), rows.fstate.copy(), env.health.state.copy())
    command = rng.uniform(-0.5, 0.5, 5).astype(np.float32)
    env.step(command)
    assert env._rows is rows, "the compiled step must have run"
    v = rows.rec[0]
    return CapturedStep(env, rows.setup, rows.tables, rows.htables, rows.rec, rows.fstate,
                        env.health.state, rows.hydro, *before,
                        command=np.asarray(command, np.float64), t=float(v["t"]) - env.dt,
                        dt=env.dt, n=int(v["n_out"]))
