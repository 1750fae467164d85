"""Results files, all written atomically (temp file + os.replace): CSV, Markdown, plots."""

from __future__ import annotations

import csv
import io
import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from agents.evaluate import METRICS
from agents.stats import price_of_estimation, summarize
from kambara_env._io import atomic_savefig, atomic_write_text

FORMATS = {"return": ".1f", "pos_rmse_m": ".3f", "heading_rmse_deg": ".2f",
           "time_in_tol": ".2f", "thrust_energy": ".0f", "failed": ".2f",
           "est_pos_rmse_m": ".3f", "est_depth_rmse_m": ".4f", "est_heading_rmse_deg": ".3f",
           "nees": ".2f", "nis": ".2f"}
TITLES = {"return": "return", "pos_rmse_m": "pos RMSE [m]",
          "heading_rmse_deg": "heading RMSE [deg]",
          "time_in_tol": "in tol [frac]", "thrust_energy": "energy [N^2 s]",
          "failed": "fail rate", "est_pos_rmse_m": "est pos RMSE [m]",
          "est_depth_rmse_m": "est depth RMSE [m]",
          "est_heading_rmse_deg": "est heading RMSE [deg]",
          "nees": "NEES/dof", "nis": "NIS/dof"}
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


def plot_bars(summary: list[dict], path: Path, metrics, title: str) -> Path:
    """Bars with 95 % CIs: controllers along x, one bar per observation/estimator."""
    plt = _plt()
    ctrls = list(dict.fromkeys(r["controller"] for r in summary))
    hues = list(dict.fromkeys((r["observation"], r["estimator"]) for r in summary))
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.4 * len(metrics), 3.4), squeeze=False)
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
            ax.bar(xs, ys, width, yerr=err, capsize=3, label=f"{hue[0]}/{hue[1]}")
        ax.set_xticks(range(len(ctrls)), ctrls, rotation=30, ha="right", fontsize=8)
        ax.set_title(TITLES.get(m, m), fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_traces(results: list[dict], path: Path, title: str) -> Path | None:
    """Depth, heading and x of one seed per controller: truth (solid) vs estimate
    (dashed), reference dotted. Uses the ``filtered`` runs where available."""
    plt = _plt()
    chosen: dict[str, dict] = {}
    for res in results:
        if not res["traces"]:
            continue
        c = res["controller"]
        if c not in chosen or (res["observation"] == "filtered"
                               and chosen[c]["observation"] != "filtered"):
            chosen[c] = res
    if not chosen:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (ctrl, res) in enumerate(chosen.items()):
        seed, tr = next(iter(res["traces"].items()))
        col = colors[k % len(colors)]
        lab = f"{ctrl} ({res['observation']}, seed {seed})"
        axes[0].plot(tr["t"], tr["z"], color=col, label=lab)
        axes[0].plot(tr["t"], tr["z_hat"], "--", color=col, lw=0.9)
        axes[0].plot(tr["t"], tr["z_ref"], ":", color=col, lw=0.9)
        axes[1].plot(tr["t"], np.degrees(tr["psi"]), color=col)
        axes[1].plot(tr["t"], np.degrees(tr["psi_hat"]), "--", color=col, lw=0.9)
        axes[1].plot(tr["t"], np.degrees(tr["psi_ref"]), ":", color=col, lw=0.9)
        axes[2].plot(tr["t"], tr["x"], color=col)
        axes[2].plot(tr["t"], tr["x_hat"], "--", color=col, lw=0.9)
    axes[0].invert_yaxis()
    axes[0].set_ylabel("depth z [m]")
    axes[1].set_ylabel("heading [deg]")
    axes[2].set_ylabel("x [m]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=7)
    axes[0].set_title(f"{title}: truth (solid), estimate (dashed), reference (dotted)",
                      fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_report(out: str | Path, results: list[dict], title: str, seed: int = 0,
                 plots: bool = True, split_keys=("task", "sensors")) -> dict[str, Path]:
    """episodes.csv, summary.csv, price.csv, summary.md and the plots in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [r for res in results for r in res["rows"]]
    summary = summarize(rows, seed)
    price = price_of_estimation(rows, seed)
    files = {"episodes": write_csv(out / "episodes.csv", rows),
             "summary_csv": write_csv(out / "summary.csv", summary),
             "price_csv": write_csv(out / "price.csv", price)}
    md = [f"# {title}\n", "Mean and 95 % bootstrap CI over paired seeds; every metric on the "
          "true state.\n", "## Control\n", markdown_table(summary, CONTROL_METRICS),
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
