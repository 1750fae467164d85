"""Compiled delivery of the sensor samples of one control step: the latency ring of each
sensor and the output arrays, sorted by time (:func:`~kambara_env.sensors._kernels.suite_kernel`
calls these after each sample's corruption chain).

Shapes: ``pend_t`` (n, cap) delivery times, ``pend_v`` (n, cap, MAX_DIM) values,
``pend_ok`` (n, cap) validity (1.0 / 0.0), ``pend_meta`` (n, 2) the ring's (head, count) per
sensor; ``out_sensor`` (k,) sensor index, ``out_t`` (k,) delivery time, ``out_value``
(k, MAX_DIM) the value (NaN past the sensor's ``m`` components and for an invalid sample),
``out_valid`` (k,).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def push_pending(i, t_deliver, y, m, valid, pend_t, pend_v, pend_ok, pend_meta) -> bool:
    """Queue sensor ``i``'s sample for delivery at ``t_deliver``; False if its ring is full."""
    head, cnt = pend_meta[i, 0], pend_meta[i, 1]
    if cnt >= pend_t.shape[1]:
        return False
    slot = (head + cnt) % pend_t.shape[1]
    pend_t[i, slot] = t_deliver
    pend_ok[i, slot] = 1.0 if valid else 0.0
    for j in range(m):
        pend_v[i, slot, j] = y[j]
    pend_meta[i, 1] = cnt + 1
    return True


@numba.njit(cache=True)
def emit(n_out, i, t, y, m, valid, out_sensor, out_t, out_value, out_valid) -> int:
    """Write one delivered sample at row ``n_out``; returns the next free row."""
    out_sensor[n_out] = i
    out_t[n_out] = t
    out_valid[n_out] = valid
    for j in range(out_value.shape[1]):
        out_value[n_out, j] = y[j] if j < m else np.nan
    return n_out + 1


@numba.njit(cache=True)
def release_pending(n_out, i, m, before, pend_t, pend_v, pend_ok, pend_meta,
                    out_sensor, out_t, out_value, out_valid) -> int:
    """Deliver, oldest first, every queued sample of sensor ``i`` due before ``before``;
    returns the next free output row."""
    cap = pend_t.shape[1]
    while pend_meta[i, 1] > 0:
        head = pend_meta[i, 0]
        if pend_t[i, head] >= before:
            break
        n_out = emit(n_out, i, pend_t[i, head], pend_v[i, head], m, pend_ok[i, head] > 0.5,
                     out_sensor, out_t, out_value, out_valid)
        pend_meta[i, 0] = (head + 1) % cap
        pend_meta[i, 1] -= 1
    return n_out


@numba.njit(cache=True)
def sort_by_time(n_out, out_sensor, out_t, out_value, out_valid) -> None:
    """Insertion sort of the first ``n_out`` rows by (time, sensor index): few samples per
    step, in nearly sorted runs (one run per sensor)."""
    for a in range(1, n_out):
        b = a
        while b > 0 and (out_t[b - 1] > out_t[b] or (
                out_t[b - 1] == out_t[b] and out_sensor[b - 1] > out_sensor[b])):
            out_t[b - 1], out_t[b] = out_t[b], out_t[b - 1]
            out_sensor[b - 1], out_sensor[b] = out_sensor[b], out_sensor[b - 1]
            out_valid[b - 1], out_valid[b] = out_valid[b], out_valid[b - 1]
            for j in range(out_value.shape[1]):
                tmp = out_value[b - 1, j]
                out_value[b - 1, j] = out_value[b, j]
                out_value[b, j] = tmp
            b -= 1
