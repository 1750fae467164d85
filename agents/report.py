"""Results files, all written atomically (temp file + os.replace): CSV, Markdown, plots."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from agents.evaluate import METRICS
from agents.stats import price_of_estimation, summarize
from estimators import wrap_to_pi
from kambara_env._io import atomic_savefig, atomic_write_text

FORMATS = {"return": ".1f", "pos_rmse_m": ".3f", "heading_rmse_deg": ".2f",
           "time_in_tol": ".2f", "thrust_energy": ".0f", "failed": ".2f",
           "est_pos_rmse_m": ".3f", "est_depth_rmse_m": ".4f", "est_heading_rmse_deg": ".3f",
           "nees": ".2f", "nis": ".2f",
           # kambara faults (agents/faults.py)
           "est_att_rmse_deg": ".3f", "detected": ".2f", "detect_delay_s": ".2f",
           "false_alarms_10min": ".2f", "recover_s": ".2f", "unflagged_10sigma": ".2f"}
TITLES = {"return": "return", "pos_rmse_m": "pos RMSE [m]",
          "heading_rmse_deg": "heading RMSE [deg]",
          "time_in_tol": "in tol [frac]", "thrust_energy": "energy [N^2 s]",
          "failed": "fail rate", "est_pos_rmse_m": "est pos RMSE [m]",
          "est_depth_rmse_m": "est depth RMSE [m]",
          "est_heading_rmse_deg": "est heading RMSE [deg]",
          "nees": "NEES/dof", "nis": "NIS/dof", "est_att_rmse_deg": "est attitude RMSE [deg]",
          "detected": "detection rate", "detect_delay_s": "time to detect [s]",
          "false_alarms_10min": "false alarms /10 min", "recover_s": "time to recover [s]",
          "unflagged_10sigma": "unflagged >10 sigma"}
CONTROL_METRICS = ("return", "pos_rmse_m", "heading_rmse_deg", "time_in_tol", "thrust_energy",
                   "failed")
ESTIMATION_METRICS = ("est_pos_rmse_m", "est_depth_rmse_m", "est_heading_rmse_deg", "nees",
                      "nis")


def csv_text(rows: list[dict]) -> str:
    """CSV with a header of every column seen; floats at full precision (repr)."""
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v)
                    for k, v in r.items()})
    return buf.getvalue()


def write_csv(path: str | Path, rows: list[dict]) -> Path:
    return atomic_write_text(path, csv_text(rows))


def cell(row: dict, metric: str) -> str:
    """``mean [lo, hi]`` in the metric's format (``-`` if NaN)."""
    f = FORMATS.get(metric, ".3g")
    mean, lo, hi = row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"]
    if not math.isfinite(mean):
        return "-"
    return f"{mean:{f}} [{lo:{f}}, {hi:{f}}]"


def markdown_table(summary: list[dict], metrics, keys: list[str] | None = None) -> str:
    if not summary:
        return "(no rows)\n"
    keys = keys or [k for k in summary[0] if k not in METRICS and k != "n"
                    and not k.endswith(("_lo", "_hi"))]
    head = keys + ["n"] + [TITLES.get(m, m) for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary:
        vals = [str(r[k]) for k in keys] + [str(r["n"])] + [cell(r, m) for m in metrics]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _slug(parts) -> str:
    s = "_".join(str(p) for p in parts if p is not None and p != "")
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", s).strip("-") or "all"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bars_figure(summary: list[dict], metrics, title: str):
    """Bars with 95 % CIs: controllers along x, one bar per observation/estimator. The
    legend sits below the panels, outside every bar."""
    plt = _plt()
    ctrls = list(dict.fromkeys(r["controller"] for r in summary))
    hues = list(dict.fromkeys((r["observation"], r["estimator"]) for r in summary))
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.4 * len(metrics), 3.8), squeeze=False)
    width = 0.8 / max(1, len(hues))
    for ax, m in zip(axes[0], metrics):
        for h, hue in enumerate(hues):
            xs, ys, err = [], [], [[], []]
            for c, ctrl in enumerate(ctrls):
                r = next((r for r in summary if r["controller"] == ctrl
                          and (r["observation"], r["estimator"]) == hue), None)
                if r is None or not math.isfinite(r[m]):
                    continue
                xs.append(c + (h - (len(hues) - 1) / 2) * width)
                ys.append(r[m])
                err[0].append(max(0.0, r[m] - r[f"{m}_lo"]))
                err[1].append(max(0.0, r[f"{m}_hi"] - r[m]))
            ax.bar(xs, ys, width, yerr=err, capsize=3, color=f"C{h}",
                   label=f"acting on {hue[0]}, estimator {hue[1]}")
        ax.set_xticks(range(len(ctrls)), ctrls, rotation=30, ha="right", fontsize=8)
        ax.set_title(TITLES.get(m, m), fontsize=9)
    fig.suptitle(title, fontsize=10)
    handles, labels = axes[0][0].get_legend_handles_labels()
    legend = fig.legend(handles, labels, loc="lower center", ncol=min(len(hues), 4),
                        fontsize=7, frameon=False, bbox_to_anchor=(0.5, 0.0))
    fig.canvas.draw()
    bottom = legend.get_window_extent().transformed(fig.transFigure.inverted()).y1
    fig.tight_layout(rect=(0.0, bottom + 0.01, 1.0, 0.95))
    return fig


def plot_bars(summary: list[dict], path: Path, metrics, title: str) -> Path:
    plt = _plt()
    fig = bars_figure(summary, metrics, title)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def heading_series_deg(psi, psi_hat, psi_ref):
    """Heading, its estimate and the reference [deg] as continuous curves: the true
    heading unwrapped (no jumps at +-180 deg), the estimate as that plus the wrapped
    estimation error, the reference unwrapped and moved by whole turns to start within
    half a turn of the truth."""
    truth = np.unwrap(np.asarray(psi, float))
    est = truth + wrap_to_pi(np.asarray(psi_hat, float) - np.asarray(psi, float))
    ref = np.unwrap(np.asarray(psi_ref, float))
    ref = ref + 2.0 * np.pi * np.round((truth[0] - ref[0]) / (2.0 * np.pi))
    return np.degrees(truth), np.degrees(est), np.degrees(ref)


def _chosen_traces(results: list[dict]) -> dict[str, dict]:
    """One result per controller with traces, the ``filtered`` run where available."""
    chosen: dict[str, dict] = {}
    for res in results:
        if not res["traces"]:
            continue
        c = res["controller"]
        if c not in chosen or (res["observation"] == "filtered"
                               and chosen[c]["observation"] != "filtered"):
            chosen[c] = res
    return chosen


def traces_figure(results: list[dict], title: str):
    """Depth, heading and x of one seed per controller: truth (solid), the estimate of
    the named estimator (dashed), the reference (dotted; x only when the task holds a
    horizontal position). None if no result has traces."""
    chosen = _chosen_traces(results)
    if not chosen:
        return None
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for k, (ctrl, res) in enumerate(chosen.items()):
        seed, tr = next(iter(res["traces"].items()))
        col = f"C{k % 10}"
        lab = (f"{ctrl} acting on {res['observation']}; estimate: {res['estimator']}; "
               f"seed {seed}")
        axes[0].plot(tr["t"], tr["z"], color=col, label=lab)
        axes[0].plot(tr["t"], tr["z_hat"], "--", color=col, lw=0.9)
        axes[0].plot(tr["t"], tr["z_ref"], ":", color=col, lw=0.9)
        psi, psi_hat, psi_ref = heading_series_deg(tr["psi"], tr["psi_hat"], tr["psi_ref"])
        axes[1].plot(tr["t"], psi, color=col)
        axes[1].plot(tr["t"], psi_hat, "--", color=col, lw=0.9)
        axes[1].plot(tr["t"], psi_ref, ":", color=col, lw=0.9)
        axes[2].plot(tr["t"], tr["x"], color=col)
        axes[2].plot(tr["t"], tr["x_hat"], "--", color=col, lw=0.9)
        if "x_ref" in tr and np.any(np.isfinite(tr["x_ref"])):
            axes[2].plot(tr["t"], tr["x_ref"], ":", color=col, lw=0.9)
    axes[0].invert_yaxis()
    axes[0].set_ylabel("depth z [m]")
    axes[1].set_ylabel("heading, unwrapped [deg]")
    axes[2].set_ylabel("x [m]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=7)
    axes[0].set_title(f"{title}: truth (solid), estimate (dashed), reference (dotted)",
                      fontsize=9)
    fig.tight_layout()
    return fig


def plot_traces(results: list[dict], path: Path, title: str) -> Path | None:
    fig = traces_figure(results, title)
    if fig is None:
        return None
    atomic_savefig(fig, path, dpi=110)
    _plt().close(fig)
    return path


def settings_json(results: list[dict]) -> str:
    """The distinct env settings the jobs ran with (plant, current, sensors, faults, ...),
    each with the labels of its first job: what a results folder was made from."""
    seen: dict[str, dict] = {}
    for res in results:
        if "settings" not in res:
            continue
        key = json.dumps(res["settings"], sort_keys=True, default=str)
        seen.setdefault(key, {"labels": res["labels"], "settings": res["settings"]})
    return json.dumps(list(seen.values()), indent=1, sort_keys=True, default=str) + "\n"


def write_report(out: str | Path, results: list[dict], title: str, seed: int = 0,
                 plots: bool = True, split_keys=("task", "sensors")) -> dict[str, Path]:
    """episodes.csv, summary.csv, price.csv, summary.md, settings.json and the plots in
    ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [r for res in results for r in res["rows"]]
    summary = summarize(rows, seed)
    price = price_of_estimation(rows, seed)
    files = {"episodes": write_csv(out / "episodes.csv", rows),
             "summary_csv": write_csv(out / "summary.csv", summary),
             "price_csv": write_csv(out / "price.csv", price),
             "settings": atomic_write_text(out / "settings.json", settings_json(results))}
    md = [f"# {title}\n", "Mean and 95 % bootstrap CI over paired seeds; every metric on the "
          "true state. pos RMSE is depth-only for DepthHeading (the task holds no x, y) and "
          "3-D for StationKeeping and Waypoint.\n", "## Control\n",
          markdown_table(summary, CONTROL_METRICS),
          "\n## Estimation\n", markdown_table(summary, ESTIMATION_METRICS)]
    if price:
        md += ["\n## Price of estimation (filtered - truth, paired by seed)\n",
               markdown_table(price, CONTROL_METRICS)]
    files["summary_md"] = atomic_write_text(out / "summary.md", "".join(md))
    if plots:
        parts = defaultdict(list)
        for r in summary:
            parts[tuple(r.get(k) for k in split_keys)].append(r)
        for key, part in parts.items():
            slug = _slug(key)
            files[f"bars_{slug}"] = plot_bars(part, out / f"bars_{slug}.png",
                                              CONTROL_METRICS[:4], f"{title} {slug}")
            sub = [res for res in results
                   if tuple(res["labels"].get(k) for k in split_keys) == key]
            p = plot_traces(sub, out / f"trajectories_{slug}.png", f"{slug}")
            if p is not None:
                files[f"trajectories_{slug}"] = p
    return files
