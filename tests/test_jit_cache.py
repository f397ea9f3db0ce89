"""Kernels compile under one machine-wide lock, and only their first call takes it; an edit to
any of vdinv's source recompiles them."""

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numba as nb
import pytest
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


def test_an_edit_to_a_function_a_kernel_calls_from_another_module_recompiles_the_kernel(tmp_path):
    """gamut's kernel compiles in losses.ciede2000: doubling that function in a copy of the package
    doubles the kernel's result on the next run, though gamut.py itself is unchanged (numba's own
    stamps, the defining file's time and size, would load the stale kernel from its cache)."""
    package = Path(jit_cache.__file__).parent
    shutil.copytree(package, tmp_path / "vdinv", ignore=shutil.ignore_patterns("__pycache__"))
    script = ("import numpy as np; from vdinv.gamut import _delta_e_to; "
              "print(_delta_e_to(np.array([[50.0, 10.0, 0.0]]), np.array([[60.0, 0.0, 10.0]]), "
              "np.zeros((1, 1), np.int64))[0, 0])")

    def run() -> float:
        env = {**os.environ, "PYTHONPATH": str(tmp_path)}
        env.pop("NUMBA_CACHE_DIR", None)
        out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, check=True, capture_output=True,
                             text=True)
        return float(out.stdout.split()[-1])

    first = run()
    losses = tmp_path / "vdinv" / "losses.py"
    text = losses.read_text()
    marker = "    return _ciede2000_terms(l1, a1, b1, l2, a2, b2)[0]\n"
    assert text.count(marker) == 1
    losses.write_text(text.replace(marker, "    return 2.0 * _ciede2000_terms(l1, a1, b1, l2, a2, b2)[0]\n"))
    assert list((tmp_path / "vdinv" / "__pycache__").glob("gamut._delta_e_to*.nbi"))  # the first run cached it
    assert run() == pytest.approx(2.0 * first, rel=1e-12)
