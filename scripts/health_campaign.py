"""A small measurement of the health monitor (kambara_env.fusion.health) against the goals
of issue 11 section 2: faults detected in >= 95 % of episodes with a median delay <= 2 s,
and <= 1 false alarm per 10 minutes of fault-free time.

DepthHeading, thesis suite, PID on the filtered estimate, kf (compiled step). Scenarios:
fault-free (a false alarm is a step where some sensor is flagged or the filter is
diverged and the step before was clean; rate per 10 min of simulated time after the
settle time), a 0.8 m depth bias step, a stuck compass (both from ``--onset``), depth
spikes (probability 0.02 per sample, 0.5 m, from t = 0: their delay counts from the end
of the settle time). A fault is detected at the first step after onset where
``info["health"]["sensors"][name]["fault"]`` of the faulty sensor is True.

    python scripts/health_campaign.py [--clean 10] [--faulty 4] [--seconds 60]
        [--window 1.0] [--false-alarm 1e-5] [--onset 10] [--estimator kf]

Prints one line per scenario: detection rate, median/max delay [s], false alarms per
10 min, episodes with an isolation (fault-free: a false isolation).
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from agents.registry import make_controller  # noqa: E402
from kambara_env.envs.env import KambaraEnv  # noqa: E402


def scenarios(onset: float) -> dict:
    return {
        "fault-free": (None, {}),
        "depth bias step 0.8 m": ("depth", {"bias_step_time_s": onset, "bias_step": 0.8}),
        "stuck compass": ("compass", {"stuck_time_s": onset}),
        "depth spikes p=0.02": ("depth", {"spike_prob": 0.02, "spike_magnitude": 0.5}),
    }


def sensors_with(fault_sensor, keys) -> dict:
    from kambara_env._config import resolve_config
    from kambara_env.envs.config import load_yaml_mapping as load

    cfg = load(resolve_config("sensors", "thesis"))
    if fault_sensor is not None:
        cfg["sensors"][fault_sensor].update(keys)
    return cfg


def run(name, fault_sensor, keys, seeds, seconds, health, onset, estimator):
    env = KambaraEnv(task="DepthHeading", observation="filtered", estimator=estimator,
                     sensors=sensors_with(fault_sensor, keys),
                     estimator_config={"health": health})
    ctrl = make_controller("pid", env)
    steps = int(round(seconds / env.dt))
    settle = env.health.settings.settle_s
    detected, delays, alarms, clean_time, isolated_eps = 0, [], 0, 0.0, 0
    # spikes have no onset key (present from t = 0): their delay counts from the end of
    # the settle time, the first instant a flag can be raised
    start = settle if "spike" in name else onset
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        ctrl.reset(seed=seed)
        prev_flag, hit, iso = False, None, False
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(ctrl.act(obs, info))
            h, t = info["health"], info["time"]
            flag = h["fault"]
            iso |= any(s["isolated"] for s in h["sensors"].values())
            if fault_sensor is None:
                if t > settle:
                    clean_time += env.dt
                    if flag and not prev_flag:
                        alarms += 1
                        why = [n for n, s in h["sensors"].items() if s["fault"]]
                        print(f"  false alarm: seed {seed}, t = {t:.2f} s, sensors {why}, "
                              f"filter {h['filter']['reason']!r}")
            elif hit is None and t > start and h["sensors"][fault_sensor]["fault"]:
                hit = t - start
            prev_flag = flag
            if term or trunc:
                break
        isolated_eps += iso
        if hit is not None:
            detected += 1
            delays.append(hit)
    n = len(seeds)
    if fault_sensor is None:
        rate = alarms / (clean_time / 600.0) if clean_time else float("nan")
        print(f"{name:24s} episodes {n}  false alarms {alarms} in {clean_time:.0f} s "
              f"= {rate:.2f} per 10 min  episodes with an isolation {isolated_eps}")
    else:
        med = float(np.median(delays)) if delays else float("nan")
        mx = max(delays) if delays else float("nan")
        print(f"{name:24s} episodes {n}  detected {detected}/{n} ({100 * detected / n:.0f} %)"
              f"  median delay {med:.2f} s  max {mx:.2f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clean", type=int, default=10, help="fault-free episodes")
    ap.add_argument("--faulty", type=int, default=4, help="episodes per fault scenario")
    ap.add_argument("--seconds", type=float, default=60.0, help="episode length [s]")
    ap.add_argument("--window", type=float, default=None, help="health window_s")
    ap.add_argument("--false-alarm", type=float, default=None, help="health false_alarm")
    ap.add_argument("--onset", type=float, default=10.0, help="fault onset [s]")
    ap.add_argument("--only", default=None, help="run only scenarios containing this text")
    ap.add_argument("--estimator", default="kf", help="estimator spec (default: kf)")
    a = ap.parse_args(argv)
    health = {}
    if a.window is not None:
        health["window_s"] = a.window
    if a.false_alarm is not None:
        health["false_alarm"] = a.false_alarm
    print(f"estimator {a.estimator}; health settings: {health or 'defaults'}; "
          f"{a.seconds:.0f} s episodes, fault onset {a.onset:g} s")
    for name, (sensor, keys) in scenarios(a.onset).items():
        if a.only and a.only not in name:
            continue
        n = a.clean if sensor is None else a.faulty
        if n:
            run(name, sensor, keys, list(range(1000, 1000 + n)), a.seconds, health, a.onset,
                a.estimator)


if __name__ == "__main__":
    main()
