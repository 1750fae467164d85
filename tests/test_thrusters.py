"""Thrusters: deadband, limits, lag, clipping counts and failure injection."""

import math

import numpy as np
import pytest

from kambara_env.vehicle.params import VehicleParams
from kambara_env.vehicle.thrusters import Thrusters

P = VehicleParams.thesis()


def settled(thr, command):
    return thr.step(command, 100.0)


def test_full_command_gives_the_limits_and_deadband_gives_zero():
    thr = Thrusters(P)
    out = settled(thr, [1.0, -1.0, 0.01, -0.015, 0.0])
    np.testing.assert_allclose(out, [20.0, -15.0, 0.0, 0.0, 0.0])


def test_command_is_rescaled_past_the_deadband():
    thr = Thrusters(P)
    out = settled(thr, [0.51, -0.51, 0, 0, 0])
    frac = (0.51 - 0.02) / 0.98
    np.testing.assert_allclose(out[:2], [frac * 20.0, -frac * 15.0])


def test_first_order_lag_matches_the_exponential():
    thr = Thrusters(P)
    # Two half-steps equal one full step: the lag is integrated exactly.
    thr.set_command([1, 1, 1, 1, 1])
    thr.advance(0.05)
    half = thr.advance(0.05).copy()
    expected = 20.0 * (1 - math.exp(-0.1 / 0.1))
    np.testing.assert_allclose(half, expected)


def test_out_of_range_commands_are_clipped_and_counted():
    thr = Thrusters(P)
    out = settled(thr, [2.0, -7.0, 1.0, 0, 0])
    assert thr.n_clipped == 2
    np.testing.assert_allclose(out[:2], [20.0, -15.0])
    thr.reset()
    assert thr.n_clipped == 0


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], np.zeros((5, 1)), [0, np.nan, 0, 0, 0]])
def test_bad_commands_raise(bad):
    with pytest.raises(ValueError, match="command"):
        Thrusters(P).step(bad, 0.05)


def test_failures_dead_stuck_scaled():
    thr = Thrusters(P)
    thr.set_failure(0, "dead")
    thr.set_failure(1, "stuck", 3.0)
    thr.set_failure(2, "scaled", 0.5)
    thr.set_failure(3, "stuck", 500.0)  # beyond the limit: saturates
    out = settled(thr, [1, -1, 1, 0, 1])
    np.testing.assert_allclose(out, [0.0, 3.0, 10.0, 20.0, 20.0])
    thr.clear_failures()
    np.testing.assert_allclose(settled(thr, [1, -1, 1, 0, 1]), [20, -15, 20, 0, 20])


def test_bad_failure_requests_raise():
    thr = Thrusters(P)
    with pytest.raises(ValueError, match="thruster"):
        thr.set_failure(5, "dead")
    with pytest.raises(ValueError, match="mode"):
        thr.set_failure(0, "melted")
    with pytest.raises(ValueError, match="needs a finite value"):
        thr.set_failure(0, "stuck")
