"""The files of ``kambara faults``: the per-episode rows, the summary table (one row per
scenario and estimator, mean and 95 % bootstrap CI of every metric of
:data:`agents.faults.FAULT_METRICS`), the error-in-sigma plots with the fault window
shaded and the detection-delay bars."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agents.faults import FAULT_METRICS, RECOVER_SIGMA
from agents.report import TITLES, _plt, cell, write_csv
from agents.stats import summarize
from kambara_env._io import atomic_savefig, atomic_write_text

KEYS = ("scenario", "fault", "target", "controller", "observation", "estimator")
ESTIMATE = ("est_pos_rmse_m", "est_depth_rmse_m", "est_att_rmse_deg", "est_heading_rmse_deg",
            "nees", "nis")
DETECTION = ("detected", "detect_delay_s", "false_alarms_10min", "recover_s",
             "unflagged_10sigma")


def _table(summary: list[dict], metrics) -> str:
    head = ["scenario", "estimator", "n"] + [TITLES.get(m, m) for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary:
        lines.append("| " + " | ".join([str(r["scenario"]), str(r["estimator"]), str(r["n"])]
                                       + [cell(r, m) for m in metrics]) + " |")
    return "\n".join(lines) + "\n"


def summary_markdown(summary: list[dict], scenarios: list[dict], health: bool) -> str:
    """``summary.md``: the scenarios, then the estimation and the detection tables."""
    out = ["# kambara faults\n", "Mean [95 % percentile-bootstrap CI] over the paired "
           "seeds of each scenario (README: Robustness: kambara faults).\n"]
    if not health:
        out.append("\nThe env reported no `info[\"health\"]`: every detection metric reads "
                   "as no flag.\n")
    out.append("\n| scenario | env | sensors | fault | target | onset [s] | duration [s] "
               "| magnitude |\n|---|---|---|---|---|---|---|---|\n")
    for sc in scenarios:
        f = sc["fault"]
        dur = "to the end" if f["duration_s"] is None else f"{f['duration_s']:g}"
        mag = "-" if f["magnitude"] is None else f"{f['magnitude']:g}"
        out.append(f"| {sc['name']} | {sc['env']} | {sc['sensors']} | {f['type']} | "
                   f"{f['target']} | {f['onset_s']:g} | {dur} | {mag} |\n")
    out += ["\n## Estimation\n\n", _table(summary, ESTIMATE), "\n## Detection and recovery\n\n",
            _table(summary, DETECTION)]
    return "".join(out)


def sigma_figure(results: list[dict], sc: dict):
    """Pose error in sigma vs time, one panel per estimator: every seed (thin), the
    median over the seeds (thick), the fault window shaded, 3 sigma dotted, the steps
    with the health flag up marked below the curves."""
    plt = _plt()
    mine = [r for r in results if r["labels"].get("scenario") == sc["name"]]
    fig, axes = plt.subplots(1, max(1, len(mine)), figsize=(4.2 * max(1, len(mine)), 3.4),
                             squeeze=False, sharey=True)
    on, end = sc["window"]
    for ax, res in zip(axes[0], mine, strict=False):
        curves = list(res["series"].values())
        for s in curves:
            ax.semilogy(s["t"], np.maximum(s["sigma_err"], 1e-3), lw=0.6, alpha=0.5,
                        color="C0")
            up = s["flag"]
            if up.any():
                ax.plot(s["t"][up], np.full(int(up.sum()), 1.5e-3), "|", color="C3", ms=4)
        if curves:
            n = min(len(s["t"]) for s in curves)
            med = np.median(np.stack([s["sigma_err"][:n] for s in curves]), axis=0)
            ax.semilogy(curves[0]["t"][:n], np.maximum(med, 1e-3), lw=2.0, color="C0",
                        label="median")
            t_max = float(curves[0]["t"][-1])
            ax.axvspan(on, min(end, t_max), color="C1", alpha=0.2, label="fault")
        ax.axhline(RECOVER_SIGMA, color="k", ls=":", lw=0.8, label="3 sigma")
        ax.set_title(f"{res['estimator']}", fontsize=9)
        ax.set_xlabel("time [s]")
    axes[0][0].set_ylabel("max |pose error| / sigma")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{sc['name']}: {sc['fault']['type']} on {sc['fault']['target']} "
                 "(red ticks: health flag up)", fontsize=10)
    fig.tight_layout()
    return fig


def delay_figure(summary: list[dict]):
    """Mean time to detect with its 95 % CI per scenario (groups) and estimator (bars);
    the detection rate written above each bar, none where nothing was detected."""
    plt = _plt()
    scen = list(dict.fromkeys(r["scenario"] for r in summary))
    ests = list(dict.fromkeys(r["estimator"] for r in summary))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(scen) * max(1, len(ests)) / 2), 3.6))
    w = 0.8 / max(1, len(ests))
    for j, est in enumerate(ests):
        for i, name in enumerate(scen):
            r = next((r for r in summary if r["scenario"] == name and r["estimator"] == est),
                     None)
            if r is None:
                continue
            x = i + (j - (len(ests) - 1) / 2) * w
            d = r["detect_delay_s"]
            if math.isfinite(d):
                ax.bar(x, d, w, color=f"C{j % 10}", label=est if i == 0 else None,
                       yerr=[[d - r["detect_delay_s_lo"]], [r["detect_delay_s_hi"] - d]],
                       capsize=2)
            ax.text(x, d if math.isfinite(d) else 0.0, f"{r['detected']:.0%}", ha="center",
                    va="bottom", fontsize=6)
    ax.set_xticks(range(len(scen)))
    ax.set_xticklabels(scen, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("time to detect [s]")
    ax.set_title("mean time to detect [95 % CI]; text: detection rate", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def write_faults_report(out: str | Path, results: list[dict], scenarios: list[dict],
                        seed: int = 0) -> dict[str, Path]:
    """Every file of the run into ``out`` (the caller's partial folder)."""
    out = Path(out)
    rows = [r for res in results for r in res["rows"]]
    summary = summarize(rows, seed, metrics=FAULT_METRICS)
    health = any(s["health"] for res in results for s in res["series"].values())
    files = {"episodes": write_csv(out / "episodes.csv", rows),
             "summary": write_csv(out / "summary.csv", summary),
             "summary_md": atomic_write_text(out / "summary.md",
                                             summary_markdown(summary, scenarios, health))}
    plt = _plt()
    for sc in scenarios:
        fig = sigma_figure(results, sc)
        files[f"sigma_{sc['name']}"] = atomic_savefig(fig, out / f"sigma_{sc['name']}.png",
                                                      dpi=100)
        plt.close(fig)
    fig = delay_figure(summary)
    files["delay"] = atomic_savefig(fig, out / "detection_delay.png", dpi=100)
    plt.close(fig)
    return files
