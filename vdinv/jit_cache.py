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

import getpass
import tempfile
from collections.abc import Callable
from pathlib import Path

LOCK = Path(tempfile.gettempdir()) / f"vdinv-numba-compile-{getpass.getuser()}.lock"  # one per user


def compile_once(dispatcher) -> Callable:
    """``dispatcher`` (a numba ``njit`` function), called under :data:`LOCK` until it holds a
    compiled signature (its kernels and the functions they call are compiled then). Where the lock
    file cannot be made, the kernel compiles without it: the lock saves time, nothing depends on it."""
    from filelock import FileLock

    lock = FileLock(LOCK)
    ready = False  # a call has returned: the kernel is compiled (asking numba for its signatures costs 30 us a call)

    def call(*args):
        nonlocal ready
        if ready or dispatcher.signatures:
            ready = True
            return dispatcher(*args)
        try:
            lock.acquire()
        except OSError:
            return dispatcher(*args)
        try:
            result = dispatcher(*args)
        finally:
            lock.release()
        ready = True
        return result

    return call
