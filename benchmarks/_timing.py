"""Shared timing helper of the benchmark scripts."""

from __future__ import annotations

import time


def best_time(function, repeats: int) -> float:
    """Minimum wall time in seconds of ``repeats`` calls, after one warm-up call."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)
