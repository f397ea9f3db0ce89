"""The timing loop the benchmarks share."""

from __future__ import annotations

import time
from collections.abc import Callable


def timings(run: Callable[[int], object], repeats: int) -> list[float]:
    """Seconds of each of ``repeats`` calls ``run(k)``, ``k`` = 1 .. ``repeats`` (a fresh seed for
    the runs that take one)."""
    out = []
    for k in range(1, repeats + 1):
        start = time.perf_counter()
        run(k)
        out.append(time.perf_counter() - start)
    return out
