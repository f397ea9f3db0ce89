"""numba kernels compiled once across the processes of one machine.

The compiled kernels (``cache=True``) are kept on disk, with one index file per Python function
for all its specialisations. Processes that start together on a fresh install (test workers, a
sweep's Dask workers) would each compile the same kernels at the same time, and a process that
rewrites an index can drop the entry another one has just added. :func:`compile_once` makes the
first call of each kernel in a process hold one machine-wide lock file, so that no two of vdinv's
compiles overlap: a process that waits for the lock then finds the kernel in numba's cache and
loads it instead of compiling it again. Calls after the first take no lock.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

LOCK = Path(tempfile.gettempdir()) / "vdinv-numba-compile.lock"


def compile_once(dispatcher) -> Callable:
    """``dispatcher`` (a numba ``njit`` function), called under :data:`LOCK` until it holds a
    compiled signature (its kernels and the functions they call are compiled then)."""
    from filelock import FileLock

    lock = FileLock(LOCK)

    def call(*args):
        if dispatcher.signatures:
            return dispatcher(*args)
        with lock:
            return dispatcher(*args)

    return call
