"""numba kernels compiled once across the processes of one machine.

The compiled kernels (``cache=True``) are kept on disk, with one index file per Python function
for all its specialisations. Processes that start together on a fresh install (test workers, a
sweep's Dask workers) would each compile the same kernels at the same time, and a process that
rewrites an index can drop the entry another one has just added. :func:`compile_once` makes the
first call of each kernel in a process hold one machine-wide lock file, so that no two of vdinv's
compiles overlap: a process that waits for the lock then finds the kernel in numba's cache and
loads it instead of compiling it again. Calls after the first take no lock.

numba judges a cached kernel fresh by the time stamp and size of the file that defines it, but a
kernel compiles in the functions and constants it calls from other modules (the fused pass of
:mod:`vdinv.heightfield` inlines :func:`vdinv.losses.pixel_loss`): an edited loss would go on
running its old code. So every kernel of vdinv is stamped instead with the digest of all of vdinv's
source (:func:`vdinv.config.source_digest`, which also keys cached runs): any edit to the package
recompiles its kernels once, where they are kept as before (numba's own cache locations, in the
same order). Functions outside vdinv keep numba's stamps.
"""

from __future__ import annotations

import getpass
import tempfile
from collections.abc import Callable
from pathlib import Path

from numba.core import caching

from vdinv.config import source_digest

LOCK = Path(tempfile.gettempdir()) / f"vdinv-numba-compile-{getpass.getuser()}.lock"  # one per user
PACKAGE = Path(__file__).resolve().parent


def _stamped(locator: type) -> type:
    """numba's cache ``locator`` class, for vdinv's files only, with vdinv's source digest for stamp."""

    class SourceStamped(locator):
        @classmethod
        def from_function(cls, py_func, py_file):
            if PACKAGE not in Path(py_file).resolve().parents:
                return None
            return super().from_function(py_func, py_file)

        def get_source_stamp(self):
            return source_digest()

    SourceStamped.__name__ = f"SourceStamped{locator.__name__}"
    return SourceStamped


def _install_locators() -> None:
    """Puts the stamped locators ahead of numba's own (once per process). A numba whose caching
    module has other names keeps its own stamps (tests/test_jit_cache.py then fails, not vdinv)."""
    try:
        classes = caching.CacheImpl._locator_classes
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)
    except AttributeError:
        return
    if not any(c.__name__.startswith("SourceStamped") for c in classes):
        classes[:0] = [_stamped(c) for c in bases]


_install_locators()  # before any kernel of vdinv is defined: each module that has kernels imports this one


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
