"""The captured control step the stage benchmarks replay (``benchmarks/_capture.py``,
used by ``benchmarks/step_stages.py`` and ``benchmarks/fusion.py``): it must keep
working when the env's internals move (it broke once, unnoticed, when the records
moved into ``env._rows``), and its premise must hold: the copies taken before the step,
stepped again with the same command, give the env's records after it."""

import numpy as np
import pytest

from benchmarks._capture import capture
from kambara_env.envs.step_kernel import step_serial


def test_capture_replays_to_the_envs_records():
    cap = capture(warm=3, seed=0)
    before, after = cap.before_vehicles[0], cap.vehicles[0]
    assert cap.t == pytest.approx(3 * cap.dt, abs=1e-12)  # three control periods done
    assert before["t"] == pytest.approx(cap.t, abs=1e-12)
    assert after["t"] == pytest.approx(4 * cap.dt, abs=1e-12)
    assert 0 < cap.n <= len(after["out_t"])
    assert np.all((after["out_t"][:cap.n] >= cap.t - 1e-12)
                  & (after["out_t"][:cap.n] < cap.t + cap.dt))  # the step's samples only
    vehicles, fstates = cap.before_vehicles.copy(), cap.before_fstates.copy()
    hstates = cap.before_hstates.copy()
    step_serial(vehicles, cap.setup, cap.tables, fstates, cap.htables, hstates, cap.hydro,
                cap.command[None, :], np.ones(1, np.bool_))
    assert vehicles[0]["code"] == 0
    for name in ("state", "obs", "est_x", "est_std", "counters"):
        np.testing.assert_array_equal(vehicles[0][name], after[name], err_msg=name)
    np.testing.assert_array_equal(fstates[0]["P"], cap.fstates[0]["P"])
    assert hstates.tobytes() == cap.hstates.tobytes()  # (its unused rows hold NaN)
