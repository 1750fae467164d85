"""`kambara sweep`: the robustness study.

Each factor turns one knob of the env over a grid of levels; every (controller,
observation, estimator, level) cell is a list of independent, seeded episodes (jobs),
run on local processes or on a Ray cluster. The curves show each controller's
performance vs the level on ``filtered`` (solid) and on ``truth`` (dashed), and the
price of estimation (filtered - truth, paired by seed) with its 95 % CI band.
"""

from __future__ import annotations

from pathlib import Path

from agents.evaluate import METRICS, make_jobs, run_jobs, split, with_estimator_config
from agents.plants import PLANTS, current_spec, plant_kwargs, plant_labels
from agents.report import TITLES, _plt, write_csv, write_report
from agents.stats import price_of_estimation, summarize
from kambara_env._io import atomic_savefig, partial_dir, publish_dir

_THESIS = ("depth", "accelerometer", "compass")
_SPIKE = {"depth": {"spike_magnitude": 0.5}, "accelerometer": {"spike_magnitude": 2.0},
          "compass": {"spike_magnitude_deg": 10.0}}


def _noise(level):
    # The filter is told: its R scales with the plant's noise, so the curve shows what
    # noisier sensors cost a well-tuned filter (the mismatch factor covers mistuning).
    return {"randomize": {"noise_scale": [level, level]},
            "estimator_mismatch": {"noise_scale": level}}


def _dropout(level):
    return {"sensors": {"include": "thesis",
                        "sensors": {s: {"dropout_prob": level} for s in _THESIS}}}


def _spike(level):
    return {"sensors": {"include": "thesis",
                        "sensors": {s: {"spike_prob": level, **_SPIKE[s]} for s in _THESIS}}}


def _hard_iron(level):
    # the heading now comes from the distorted field: thruster current bends it
    return {"sensors": {"include": "thesis", "sensors": {"compass": {
        "heading_from_field": True,
        "hard_iron_per_amp_ut": [0.5 * level, 0.5 * level, 2.0 * level]}}}}


def _thruster(level):
    return {"thruster_failures": ([] if level >= 1.0 else
                                  [{"thruster": 0, "mode": "scaled", "value": level}])}


def _mismatch(level):
    return {"estimator_mismatch": {"mass_scale": level, "inertia_scale": level}}


def _current(level, direction_deg=0.0):
    # the hydrodynamic plant is the one with a current; 0 m/s is that plant without one
    return {"plant": "hydrodynamic",
            "current": current_spec(level, direction_deg, where="sweep factor 'current' level")}


def _plant(level):
    # the level is the plant's index in PLANTS (the x axis); check_levels maps names to it
    if level not in (0.0, 1.0):
        raise ValueError(f"sweep factor 'plant' level {level!r}; expected 0 (thesis) or 1 "
                         "(hydrodynamic)")
    return {"plant": PLANTS[int(level)]}


FACTORS = {
    # name: (env kwargs of a level, default levels, the level in words: the x axis label)
    "noise_scale": (_noise, [0.5, 1.0, 2.0, 4.0, 8.0],
                    "sensor noise std / nominal (the filter's R scales alike)"),
    "dropout": (_dropout, [0.0, 0.1, 0.3, 0.5], "probability that a sample is lost"),
    "spike": (_spike, [0.0, 0.01, 0.05, 0.1], "probability that a sample is an outlier"),
    "hard_iron": (_hard_iron, [0.0, 1.0, 2.0, 4.0],
                  "compass hard iron / thesis value (heading from the raw field)"),
    "thruster": (_thruster, [1.0, 0.75, 0.5, 0.25, 0.0], "efficiency of thruster T1"),
    "mismatch": (_mismatch, [1.0, 1.2, 1.5, 2.0], "filter's mass and inertia / true value"),
    "current": (_current, [0.0, 0.1, 0.25, 0.5],
                "constant ocean current [m/s] (hydrodynamic plant)"),
    "plant": (_plant, [0.0, 1.0], "plant (the truth; the filter believes the thesis model)"),
}
NAMED_LEVELS = {"plant": PLANTS}
"""Factors whose levels have names (``--levels thesis hydrodynamic``); a level is the
name's index, the x axis."""


def check_factor(name: str) -> str:
    if name not in FACTORS:
        raise ValueError(f"unknown sweep factor {name!r}; valid: {sorted(FACTORS)}")
    return name


def check_levels(factor: str, levels) -> list[float]:
    """``--levels`` of ``factor`` as numbers; a named level (``plant``: ``thesis``,
    ``hydrodynamic``) becomes its index."""
    names = NAMED_LEVELS.get(factor, ())
    out = []
    for v in levels:
        if v in names:
            out.append(float(names.index(v)))
            continue
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            expected = f"one of {list(names)}" if names else "numbers"
            raise ValueError(f"--levels {v!r} for factor {factor!r}; expected "
                             f"{expected}") from None
    return out


def _base_kwargs(factor: str, plant, current, direction_deg) -> dict:
    """The plant options under a factor's own kwargs, refusing what the factor varies."""
    if factor == "plant" and (plant is not None or current is not None):
        raise ValueError("sweep factor 'plant' varies the plant: drop --plant and --current")
    if factor == "current":
        if current is not None:
            raise ValueError("sweep factor 'current' varies the current: drop --current")
        if plant not in (None, "hydrodynamic"):
            raise ValueError(f"sweep factor 'current' runs the hydrodynamic plant: drop "
                             f"--plant {plant}")
        return {}
    return plant_kwargs(plant or "thesis", current, direction_deg)


def sweep_jobs(factors, controllers, estimators, seeds, env_id, levels=None,
               controller_config=None, plant=None, current=None, current_direction_deg=0.0,
               estimator_config=None):
    """Every job of the grid; the labels carry factor, level, plant and current.
    ``plant``/``current`` (m/s, towards ``current_direction_deg``) hold for every
    factor that does not vary them; ``estimator_config`` (optional) goes to every
    estimator."""
    jobs = []
    task = env_id.split("-")[1]
    for f in factors:
        fn, default, _ = FACTORS[check_factor(f)]
        base = _base_kwargs(f, plant, current, current_direction_deg)
        for level in check_levels(f, levels or default):
            kwargs = with_estimator_config(
                {**base, **(fn(level, current_direction_deg) if f == "current"
                            else fn(level))}, estimator_config)
            jobs += make_jobs(controllers, ["truth", "filtered"], estimators, seeds, env_id,
                              kwargs, {"task": task, "factor": f, "level": level,
                                       **plant_labels(kwargs, always=f == "plant")},
                              controller_config, record_traces=0)
    return jobs


def _cell_points(rows, factor: str, **match):
    return sorted((r["level"], r["_value"], r["_lo"], r["_hi"], r["n"]) for r in rows
                  if r["factor"] == factor and all(r[k] == v for k, v in match.items()))


def curves_figure(summary, price, factor: str, metric: str):
    """Left: each controller's metric vs the level, acting on ``filtered`` (solid, filled
    markers) and on ``truth`` (dashed, open markers); right: the paired price of
    estimation (filtered - truth) with its 95 % CI band."""
    from matplotlib.lines import Line2D

    plt = _plt()
    fig, (ax, axp) = plt.subplots(1, 2, figsize=(11, 4.2))
    mine = [{**r, "_value": r[metric], "_lo": r[f"{metric}_lo"], "_hi": r[f"{metric}_hi"]}
            for r in summary if r["factor"] == factor]
    paid = [{**r, "_value": r[metric], "_lo": r[f"{metric}_lo"], "_hi": r[f"{metric}_hi"]}
            for r in price if r["factor"] == factor]
    keys = list(dict.fromkeys((r["controller"], r["estimator"]) for r in mine))
    handles = []
    for k, (ctrl, est) in enumerate(keys):
        col = f"C{k % 10}"
        handles.append(Line2D([], [], color=col, lw=2.5, label=f"{ctrl}, estimator {est}"))
        for obs, style, face in (("filtered", "-", col), ("truth", "--", "white")):
            pts = _cell_points(mine, factor, controller=ctrl, estimator=est, observation=obs)
            if pts:
                x, y = [p[0] for p in pts], [p[1] for p in pts]
                ax.plot(x, y, style, marker="o", ms=5, color=col, mfc=face)
        pts = _cell_points(paid, factor, controller=ctrl, estimator=est)
        if pts:
            x, y, lo, hi, _ = zip(*pts)
            axp.plot(x, y, marker="o", ms=4, color=col)
            axp.fill_between(x, lo, hi, color=col, alpha=0.2)
    styles = [Line2D([], [], color="k", ls="-", marker="o", label="acting on filtered"),
              Line2D([], [], color="k", ls="--", marker="o", mfc="white",
                     label="acting on truth")]
    ax.legend(handles=handles + styles, fontsize=7, handlelength=4)
    axp.legend(handles=handles, fontsize=7, handlelength=4)
    xlabel = FACTORS[factor][2]
    for a in (ax, axp):
        a.set_xlabel(xlabel)
        if factor in NAMED_LEVELS:
            a.set_xticks(range(len(NAMED_LEVELS[factor])), NAMED_LEVELS[factor])
    ax.set_ylabel(TITLES.get(metric, metric))
    axp.set_ylabel(f"price (filtered - truth), {TITLES.get(metric, metric)}")
    axp.axhline(0.0, color="k", lw=0.6)
    tasks = sorted({str(r.get("task", "?")) for r in mine})
    seeds = sorted({r["n"] for r in mine})
    n = str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    fig.suptitle(f"{', '.join(tasks)}: {factor.replace('_', ' ')} sweep, {n} paired seeds "
                 "per point; mean, price with 95 % bootstrap CI", fontsize=10)
    fig.tight_layout()
    return fig


def plot_curves(summary, price, factor: str, metric: str, path: Path) -> Path:
    plt = _plt()
    fig = curves_figure(summary, price, factor, metric)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def sweep(factors, controllers, estimators=("kf",), n_seeds: int = 5,
          env_id: str = "Kambara-DepthHeading-v0", levels=None, out="results/sweep",
          workers: int = 2, backend: str = "local", address: str | None = None,
          metric: str = "return", seed: int = 0, controller_config=None, log=print,
          plant=None, current=None, current_direction_deg=0.0, estimator_config=None):
    factors = [check_factor(f) for f in factors]
    if metric not in METRICS:
        raise ValueError(f"--metric {metric!r}; expected one of {list(METRICS)}")
    if levels is not None and len(factors) != 1:
        raise ValueError("--levels needs exactly one --factor")
    seeds = list(range(2000 + seed, 2000 + seed + n_seeds))
    jobs = sweep_jobs(factors, controllers, estimators, seeds, env_id, levels,
                      controller_config, plant, current, current_direction_deg,
                      estimator_config)
    log(f"sweep: {len(jobs)} cells x {n_seeds} seeds on backend {backend}")
    results = run_jobs(split(jobs, max(1, (n_seeds + 1) // 2)), workers=workers,
                       backend=backend, address=address, progress=True)
    partial = partial_dir(out)
    write_report(partial, results, f"kambara sweep ({', '.join(factors)})", seed=seed,
                 plots=False)
    rows = [r for res in results for r in res["rows"]]
    write_csv(partial / "sweep.csv", rows)
    summary, price = summarize(rows, seed), price_of_estimation(rows, seed)
    for f in factors:
        plot_curves(summary, price, f, metric, partial / f"curves_{f}.png")
    out = publish_dir(partial, out)
    log(f"sweep: wrote {out}")
    return out, rows
