"""Memory allocator settings for the analytic renderer's inner loop.

Every optimiser step allocates a few megabytes of images and gradient buffers and frees them again.
glibc's ``malloc`` serves blocks above its mmap threshold with fresh ``mmap`` pages and returns them
on ``free``, so every step pays for page faults and zero-filling of memory it had a moment ago (about
a third of a 256 x 256 bar step). :func:`retain_freed_memory` raises the mmap and trim thresholds
so that freed blocks stay in the heap and are reused. It is a no-op where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest accepted value on 64-bit systems
TRIM_THRESHOLD_BYTES = 1 << 30


@cache
def retain_freed_memory() -> bool:
    """Serves blocks up to 32 MiB from the heap and keeps up to 1 GiB of freed heap (process-wide,
    once); True where it took effect."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mmap = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))
    return bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and mmap
