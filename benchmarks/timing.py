"""Shared timing of the benchmark scripts (imported from ``benchmarks/`` as a sibling module)."""
from __future__ import annotations

import time


def macro_step_times(master, H: float, warm: int, repeats: int, n: int) -> list[float]:
    """Mean wall time [s] of ``n`` macro steps ``master.step(H)``, ``repeats`` times, after
    ``warm`` steps (compiled kernels, first factorisations)."""
    for _ in range(warm):
        master.step(H)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            master.step(H)
        times.append((time.perf_counter() - t0) / n)
    return times
