"""Plots a person reads: unwrapped heading, the x reference and the estimator named in
the trajectories, bar legends outside the bars, sweep curves that tell filtered from
truth, and summary.md saying what pos RMSE means."""

import math

import numpy as np
import pytest

from agents.report import bars_figure, heading_series_deg, traces_figure, write_report
from agents.sweep import curves_figure

matplotlib = pytest.importorskip("matplotlib")


def _close(fig):
    import matplotlib.pyplot as plt

    plt.close(fig)


def _heading_crossing_180(n=200):
    true = np.linspace(2.6, 3.8, n)                 # through +180 deg, unwrapped
    err = 0.05 * np.sin(np.linspace(0.0, 6.0, n))   # the estimate's error
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi   # noqa: E731
    return true, err, wrap(true), wrap(true + err), wrap(np.full(n, 3.5))


def test_heading_series_are_unwrapped_and_keep_the_error():
    true, err, psi, psi_hat, psi_ref = _heading_crossing_180()
    assert np.max(np.abs(np.diff(psi))) > math.pi          # the raw series jumps
    t_deg, e_deg, r_deg = heading_series_deg(psi, psi_hat, psi_ref)
    for series in (t_deg, e_deg, r_deg):
        assert np.max(np.abs(np.diff(series))) < 180.0
    offset = t_deg[0] - math.degrees(true[0])               # whole turns only
    assert offset == pytest.approx(360.0 * round(offset / 360.0), abs=1e-9)
    np.testing.assert_allclose(t_deg - offset, np.degrees(true), atol=1e-9)
    np.testing.assert_allclose(e_deg - t_deg, np.degrees(err), atol=1e-9)
    np.testing.assert_allclose(r_deg - offset, math.degrees(3.5), atol=1e-9)


def _trace(horizontal: bool, n=200):
    true, err, psi, psi_hat, psi_ref = _heading_crossing_180(n)
    t = np.arange(n) * 0.05
    x = 0.01 * t
    return {"t": t, "x": x, "y": 0 * t, "z": 1 + 0 * t, "psi": psi, "x_hat": x + 0.1,
            "y_hat": 0 * t, "z_hat": 1 + 0 * t, "psi_hat": psi_hat,
            "x_ref": np.full(n, 0.5 if horizontal else math.nan),
            "y_ref": np.full(n, 0.0 if horizontal else math.nan), "z_ref": 1 + 0 * t,
            "psi_ref": psi_ref}


@pytest.mark.parametrize("horizontal", [True, False])
def test_trajectory_figure(horizontal):
    results = [{"controller": "pid", "observation": "filtered", "estimator": "ukf",
                "labels": {}, "traces": {7: _trace(horizontal)}, "rows": []}]
    fig = traces_figure(results, "test")
    depth, heading, xpanel = fig.axes
    for line in heading.get_lines():
        assert np.max(np.abs(np.diff(line.get_ydata()))) < 180.0
    assert "[deg]" in heading.get_ylabel()
    legend = [t.get_text() for t in depth.get_legend().get_texts()]
    assert len(legend) == 1 and "ukf" in legend[0] and "filtered" in legend[0]
    dotted = [ln for ln in xpanel.get_lines() if ln.get_linestyle() == ":"]
    if horizontal:
        (ref,) = dotted
        np.testing.assert_array_equal(ref.get_ydata(), 0.5)
    else:
        assert not dotted
    _close(fig)


def _summary_rows():
    rows = []
    for c, ctrl in enumerate(("pid", "lqg", "ppo[filtered]#run-a")):
        for obs in ("truth", "filtered"):
            r = {"task": "DepthHeading", "sensors": "thesis", "controller": ctrl,
                 "observation": obs, "estimator": "kf", "n": 4}
            for m in ("return", "pos_rmse_m", "heading_rmse_deg", "time_in_tol"):
                v = {"return": 500.0 - 30 * c, "pos_rmse_m": 0.1 * (c + 1),
                     "heading_rmse_deg": 5.0 + c, "time_in_tol": 0.99 - 0.1 * c}[m]
                r[m], r[f"{m}_lo"], r[f"{m}_hi"] = v, 0.9 * v, 1.05 * v
            rows.append(r)
    return rows


def test_bar_legend_covers_no_bar_and_no_panel():
    fig = bars_figure(_summary_rows(), ("return", "pos_rmse_m", "heading_rmse_deg",
                                        "time_in_tol"), "title")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    (legend,) = legends
    box = legend.get_window_extent(renderer)
    bars = [p for ax in fig.axes for p in ax.patches]
    assert len(bars) == 4 * 6
    for patch in bars:
        assert not box.overlaps(patch.get_window_extent(renderer))
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))
        assert not box.overlaps(ax.get_tightbbox(renderer))     # tick labels too
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == ["acting on truth, estimator kf", "acting on filtered, estimator kf"]
    _close(fig)


def _sweep_rows():
    summary, price = [], []
    for ctrl in ("pid", "lqg"):
        for level in (0.5, 1.0, 2.0):
            for obs in ("truth", "filtered"):
                summary.append({"task": "StationKeeping", "factor": "noise_scale",
                                "level": level, "controller": ctrl, "observation": obs,
                                "estimator": "kf", "n": 5, "return": level,
                                "return_lo": level - 1, "return_hi": level + 1})
            price.append({"task": "StationKeeping", "factor": "noise_scale", "level": level,
                          "controller": ctrl, "estimator": "kf", "n": 5, "return": -level,
                          "return_lo": -level - 1, "return_hi": -level + 1})
    return summary, price


def test_sweep_curves_legend_title_and_axis():
    fig = curves_figure(*_sweep_rows(), "noise_scale", "return")
    ax = fig.axes[0]
    handles = ax.get_legend().legend_handles
    by_label = {h.get_label(): h for h in handles}
    filt, truth = by_label["acting on filtered"], by_label["acting on truth"]
    assert filt.get_linestyle() == "-" and truth.get_linestyle() == "--"
    assert filt.get_markerfacecolor() != truth.get_markerfacecolor()
    assert {"pid, estimator kf", "lqg, estimator kf"} <= set(by_label)
    # the data lines follow the legend: solid with filled markers for filtered
    solid = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(solid) == len(dashed) == 2
    title = fig._suptitle.get_text()
    assert "StationKeeping" in title and "5 paired seeds" in title
    for a in fig.axes:
        assert "_" not in a.get_xlabel() and a.get_xlabel().count("(") <= 1
    _close(fig)


def test_summary_says_pos_rmse_is_depth_only_for_depth_heading(tmp_path):
    row = {"task": "DepthHeading", "controller": "pid", "observation": "truth",
           "estimator": "kf", "seed": 0, **{m: 1.0 for m in (
               "return", "pos_rmse_m", "heading_rmse_deg", "time_in_tol", "thrust_energy",
               "failed", "est_pos_rmse_m", "est_depth_rmse_m", "est_heading_rmse_deg",
               "nees", "nis")}}
    files = write_report(tmp_path, [{"rows": [row], "traces": {}, "labels": {}}], "t",
                         plots=False)
    text = " ".join(files["summary_md"].read_text().split())
    assert "pos RMSE is depth-only for DepthHeading" in text
