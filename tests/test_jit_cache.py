"""Kernels compile under one machine-wide lock, and only their first call takes it."""

import threading

import numba as nb
from filelock import FileLock

from vdinv import jit_cache


def test_the_first_call_waits_for_the_lock_and_later_calls_take_none(tmp_path, monkeypatch):
    monkeypatch.setattr(jit_cache, "LOCK", tmp_path / "compile.lock")

    @nb.njit
    def add(a, b):
        return a + b

    call = jit_cache.compile_once(add)
    held = FileLock(tmp_path / "compile.lock")  # another holder: its own descriptor, as another process has
    results = []
    with held:
        worker = threading.Thread(target=lambda: results.append(call(1, 2)))
        worker.start()
        worker.join(1.0)
        assert worker.is_alive() and not results and not add.signatures  # waiting, not compiling
    worker.join(60.0)
    assert results == [3] and add.signatures
    with held:  # compiled: the lock is not taken again
        assert call(2, 3) == 5


def test_a_lock_file_that_cannot_be_made_only_costs_the_lock(tmp_path, monkeypatch):
    (tmp_path / "a-file").write_text("")  # the lock's folder is a file: no lock can be made there
    monkeypatch.setattr(jit_cache, "LOCK", tmp_path / "a-file" / "compile.lock")

    @nb.njit
    def twice(a):
        return 2 * a

    assert jit_cache.compile_once(twice)(21) == 42
