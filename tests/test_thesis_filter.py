"""The thesis' filter experiment (python -m kambara_env.thesis filter)."""

import re

import numpy as np

from kambara_env.thesis.filter import R_DIAG, main, run_filter_experiment


def test_filter_command_writes_figures_and_a_finite_table(tmp_path, capsys):
    assert main(["--out", str(tmp_path / "out"), "--samples", "300"]) == 0
    printed = capsys.readouterr().out
    assert "x, y" in printed and "rank 10 of 12" in printed
    assert "no steady-state Kalman gain" in printed
    pngs = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert len(pngs) == 3
    assert not list((tmp_path / "out").glob("*.tmp"))
    rows = [line for line in printed.splitlines() if line.startswith("| script")
            or line.startswith("| consistent")]
    assert len(rows) == 6  # noise-free (the script's data) and with v ~ N(0, R)
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")[1:]]
        values = [float(c) for c in cells]
        assert len(values) == 13 and np.all(np.isfinite(values))
    assert re.search(r"RMSE per state", (tmp_path / "out" / "filter.md").read_text())


def test_noise_free_data_is_tracked_closely():
    # The thesis' own run (no measurement noise, the script's late start): the only error
    # is the missed first thrust sample, so the measured states are tracked far better
    # than with noise, and the error is not zero (the thesis' Figure 22 shows it in z).
    clean = run_filter_experiment(script_compat=False, q=1.0, measurement_noise=False,
                                  start_like_script=True)
    noisy = run_filter_experiment(script_compat=False, q=1.0, seed=3)
    z, phi, theta, psi = 4, 6, 8, 10
    assert np.all(clean.rmse[[z, phi, theta, psi]] < 0.2 * noisy.rmse[[z, phi, theta, psi]])
    assert clean.rmse[z] > 1e-6


def test_consistent_filter_beats_the_raw_measurement_noise():
    run = run_filter_experiment(script_compat=False, q=1.0, seed=3)
    std = np.sqrt(R_DIAG)
    z, phi, theta, psi = 4, 6, 8, 10
    assert run.rmse[z] < std[6]
    for i, s in zip((phi, theta, psi), std[3:6], strict=True):
        assert run.rmse[i] < s
    # raw measurement error of the same run, as an independent reference
    raw = np.sqrt(np.mean((run.measurements[:, [3, 4, 5, 6]]
                           - run.truth[:, [phi, theta, psi, z]]) ** 2, axis=0))
    assert np.all(run.rmse[[phi, theta, psi, z]] < raw)
    assert np.all(np.isfinite(run.rmse)) and run.n_resets == 0
