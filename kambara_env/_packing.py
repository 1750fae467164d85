"""Packed buffers: many small arrays as views into one float64 and one int64 array, so a
compiled kernel takes two arguments instead of dozens (the sensor suite and the vector
env's stacked rows use this layout; the fusion passes named records instead,
:mod:`kambara_env.fusion.records`)."""

from __future__ import annotations

import numpy as np


def layout(shapes: dict[str, tuple[int, ...]], f_fields, i_fields, i_head: int):
    """Offsets of ``f_fields`` in the float buffer and of ``i_fields`` in the int buffer
    (after an ``i_head``-long header); returns (f_offsets, i_offsets, f_len, i_len)."""
    sizes = {k: int(np.prod(v)) for k, v in shapes.items()}
    f_off = np.cumsum([0] + [sizes[k] for k in f_fields])
    i_off = i_head + np.cumsum([0] + [sizes[k] for k in i_fields])
    return f_off[:-1], i_off[:-1], int(f_off[-1]), int(i_off[-1])


def views(F: np.ndarray, I: np.ndarray, shapes, f_fields, i_fields, offsets) -> dict:
    """The named views into ``F``/``I``; ``offsets`` lists the float fields' offsets,
    then the int fields'."""
    out = {}
    for j, name in enumerate(f_fields):
        size = int(np.prod(shapes[name]))
        out[name] = F[offsets[j]:offsets[j] + size].reshape(shapes[name])
    for j, name in enumerate(i_fields):
        o = int(offsets[len(f_fields) + j])
        size = int(np.prod(shapes[name]))
        out[name] = I[o:o + size].reshape(shapes[name])
    return out
