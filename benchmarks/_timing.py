"""Shared timing helper for the benchmark scripts: best of several repeats."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call_seconds(fn: Callable[[], object], n: int, repeats: int = 5,
                     clock: Callable[[], float] = time.perf_counter) -> float:
    """Best-of-``repeats`` time of one call of ``fn``, each repeat ``n`` calls: wall time,
    or with ``clock=time.process_time`` this process's CPU time (other load on a shared
    machine not counted)."""
    fn()  # warm-up (JIT, caches)
    best = float("inf")
    for _ in range(repeats):
        start = clock()
        for _ in range(n):
            fn()
        best = min(best, (clock() - start) / n)
    return best


def median_per_call(loop: Callable[[int], object], reps: int, repeats: int = 7,
                    clock: Callable[[], float] = time.perf_counter) -> float:
    """Median over ``repeats`` of the time per repetition of ``loop(reps)`` (a compiled
    loop that repeats one call ``reps`` times): wall time, or with
    ``clock=time.process_time`` this process's CPU time."""
    loop(1)  # warm-up (JIT, caches)
    times = []
    for _ in range(repeats):
        start = clock()
        loop(reps)
        times.append((clock() - start) / reps)
    times.sort()
    return times[len(times) // 2]
