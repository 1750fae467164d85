"""Shared timing helper for the benchmark scripts: best of several repeats."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call_seconds(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` wall time of one call of ``fn``, each repeat ``n`` calls."""
    fn()  # warm-up (JIT, caches)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - start) / n)
    return best
