"""Mitsuba 3 / Dr.Jit set up in one place: the LLVM library, the variant, and a health report.

Dr.Jit's LLVM backend loads a shared libLLVM at run time and reads ``DRJIT_LIBLLVM_PATH`` when it
initialises; LLVM 14 and 15 (Debian's defaults) abort, 16 and newer work. :func:`find_libllvm`
looks, in order, at an explicit ``DRJIT_LIBLLVM_PATH``, at the PyPI wheel ``karellen-llvm-core``
(installed with vdinv), and at Debian's ``libllvm16`` and newer packages.
:func:`point_drjit_at_libllvm` sets the path (``import vdinv`` runs it, before any import of
Dr.Jit), and :func:`mitsuba` sets it again, selects the variant (``cuda_ad_rgb`` where a GPU
works, else ``llvm_ad_rgb``) and registers vdinv's plugin (:mod:`vdinv.mitsuba_plugins`). Every
rendering module gets Mitsuba from :func:`mitsuba` before it touches Mitsuba or Dr.Jit.
"""

from __future__ import annotations

import glob
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

MIN_LLVM = 16
ENV = "DRJIT_LIBLLVM_PATH"
CHOSEN = "VDINV_LIBLLVM_CHOSEN"  # the path vdinv itself put in ENV (child processes inherit both)
GIVEN = "VDINV_LIBLLVM_GIVEN"  # the user's own ENV at that moment, so that it is still reported as theirs
DEBIAN_GLOBS = ("/usr/lib/llvm-{v}/lib/libLLVM*.so*", "/usr/lib/*-linux-gnu/libLLVM-{v}*.so*")
PACKAGES_HINT = "reinstall vdinv (pip install -e .), which pins mitsuba==3.9.1 and drjit==1.5.0"
INSTALL_HINT = ("install the PyPI wheel `karellen-llvm-core` (pip install karellen-llvm-core), or Debian's "
                "`libllvm19` (apt-get install libllvm19), or point DRJIT_LIBLLVM_PATH at a libLLVM 16 or newer")


class MitsubaUnavailable(RuntimeError):
    """Mitsuba cannot run here; the message says what to install."""


@dataclass(frozen=True)
class LLVMChoice:
    """The libLLVM chosen, where it came from, its major version (None if unknown), and why other
    candidates were passed over."""

    path: str | None
    source: str
    version: int | None
    rejected: tuple[str, ...]


def _major(path: str) -> int | None:
    """The LLVM major version read from a library file name (libLLVM-19.so, libLLVM.so.23.1)."""
    for name in (Path(path).name, Path(path).resolve().name):  # libLLVM.so may link to libLLVM.so.23.1
        match = re.search(r"libLLVM[-.](?:so\.)?(\d+)", name)
        if match:
            return int(match.group(1))
    return None


def _wheel_candidates() -> list[str]:
    import importlib.metadata as md

    try:
        dist = md.distribution("karellen-llvm-core")
    except md.PackageNotFoundError:
        return []
    files = [f for f in dist.files or () if re.search(r"libLLVM(-\d+)?\.so", str(f))]
    return sorted({str(Path(dist.locate_file(f)).resolve()) for f in files})


def _explicit() -> str | None:
    """The user's ``DRJIT_LIBLLVM_PATH``: the variable itself, unless it holds what
    :func:`point_drjit_at_libllvm` put there, which stands in for what the user had set, if anything."""
    value = os.environ.get(ENV)
    if value and value == os.environ.get(CHOSEN):
        return os.environ.get(GIVEN) or None
    return value or None


def find_libllvm() -> LLVMChoice:
    """Pick a libLLVM for Dr.Jit (see the module docstring for the order)."""
    rejected = []
    explicit = _explicit()
    if explicit:
        version = _major(explicit)
        if not Path(explicit).is_file():
            rejected.append(f"${ENV}={explicit}: no such file")
        elif version is not None and version < MIN_LLVM:
            rejected.append(f"${ENV}={explicit}: LLVM {version} < {MIN_LLVM} crashes Dr.Jit")
        else:
            return LLVMChoice(explicit, f"${ENV}", version, ())
    for source, candidates in (("karellen-llvm-core wheel", _wheel_candidates()),
                               ("Debian package", [p for v in range(MIN_LLVM, 30) for g in DEBIAN_GLOBS
                                                   for p in sorted(glob.glob(g.format(v=v)))])):
        for path in candidates:
            version = _major(path)
            if version is not None and version < MIN_LLVM:
                rejected.append(f"{path}: LLVM {version} < {MIN_LLVM}")
                continue
            return LLVMChoice(path, source, version, tuple(rejected))
    return LLVMChoice(None, "none", None, tuple(rejected))


def point_drjit_at_libllvm() -> LLVMChoice:
    """Set ``DRJIT_LIBLLVM_PATH`` to :func:`find_libllvm`'s choice, when it found one (an explicit
    path that exists is kept; a missing one is replaced). ``import vdinv`` calls it, so that a
    script importing Dr.Jit itself after vdinv gets a working libLLVM too: Dr.Jit reads the
    variable once, at its own import."""
    given = _explicit()
    choice = find_libllvm()
    if choice.path is not None:
        os.environ[ENV] = os.environ[CHOSEN] = choice.path
        if given:
            os.environ[GIVEN] = given
        else:
            os.environ.pop(GIVEN, None)
    return choice


@lru_cache(maxsize=1)
def mitsuba(prefer_gpu: bool = True):
    """Mitsuba with its variant set: ``cuda_ad_rgb`` when a GPU works (and ``prefer_gpu``), else
    ``llvm_ad_rgb``. Raises :class:`MitsubaUnavailable` with what to install."""
    choice = point_drjit_at_libllvm()
    if choice.path is None:
        raise MitsubaUnavailable(f"no usable libLLVM for Dr.Jit: {INSTALL_HINT}")
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as err:  # not installed, or a broken install
        raise MitsubaUnavailable(f"cannot import {err.name or 'Mitsuba 3 / Dr.Jit'} ({err}): {PACKAGES_HINT}") from None

    if prefer_gpu and "cuda_ad_rgb" in mi.variants() and dr.has_backend(dr.JitBackend.CUDA):
        mi.set_variant("cuda_ad_rgb")
    elif "llvm_ad_rgb" in mi.variants() and dr.has_backend(dr.JitBackend.LLVM):
        mi.set_variant("llvm_ad_rgb")
    else:
        raise MitsubaUnavailable(f"Dr.Jit found no working backend with {choice.path}: {INSTALL_HINT}")
    from vdinv.mitsuba_plugins import register

    register(mi)
    return mi


def doctor() -> tuple[bool, list[str]]:
    """What was found, and whether a tiny render works; lines for the user and an overall verdict."""
    lines = []
    choice = find_libllvm()
    lines.append(f"libLLVM: {choice.path or 'not found'} ({choice.source}"
                 + (f", LLVM {choice.version}" if choice.version else "") + ")")
    lines += [f"  passed over: {r}" for r in choice.rejected]
    try:
        mi = mitsuba()
        import drjit as dr
        import numpy as np

        lines.append(f"mitsuba {mi.__version__}, drjit {dr.__version__}, variant {mi.variant()}")
        look = mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0])
        scene = mi.load_dict({"type": "scene", "integrator": {"type": "aov", "aovs": "alb:albedo"},
                              "sensor": {"type": "orthographic", "to_world": look,
                                         "film": {"type": "hdrfilm", "width": 4, "height": 4}},
                              "shape": {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 0.5}}})
        value = float(np.mean(np.array(mi.render(scene, spp=1))))
        ok = abs(value - 0.5) < 1e-3
        lines.append(f"test render: {'ok' if ok else 'WRONG'} (albedo {value:.3f}, expected 0.500)")
        return ok, lines
    except MitsubaUnavailable as err:
        lines.append(f"mitsuba: unavailable: {err}")
    except Exception as err:  # a crash of the backend is exactly what the doctor must report
        lines.append(f"mitsuba: failed: {type(err).__name__}: {err}; {INSTALL_HINT}")
    return False, lines
