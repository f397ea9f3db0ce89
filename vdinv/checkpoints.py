"""Checkpoints of long runs: arrays and a JSON header in one ``.npz``, written atomically, tied to
the run's key so that a checkpoint of another run is never resumed."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from vdinv.errors import InputError
from vdinv.io import read_npz, write_npz


def save_checkpoint(path: Path, key: str, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` and the JSON-able ``meta`` (with the run's ``key``) to ``path``."""
    header = json.dumps({"key": key, **meta})
    write_npz(path, meta=header, **arrays)


def damaged(path: Path, what: str) -> InputError:
    """The error for a checkpoint of this run whose contents are not what the run writes; it names
    the file (``--resume`` of ``vdinv design`` and ``finetune``, or a ``vdinv run`` that resumes a stage)."""
    return InputError(str(path), f"a damaged checkpoint ({what}); remove it to start afresh")


def load_checkpoint(path: Path, key: str, shapes: dict[str, tuple[int, ...]] | None = None,
                    meta_types: dict[str, type | tuple[type, ...]] | None = None,
                    ranges: dict[str, tuple[float, float]] | None = None
                    ) -> tuple[dict, dict[str, np.ndarray]] | None:
    """``(meta, arrays)`` of the checkpoint at ``path``, or None when there is none; a checkpoint
    of another run (another key), or one without the arrays of ``shapes`` in those shapes, values
    within ``ranges`` (inclusive) or the header entries of ``meta_types`` of those types, is an
    error naming the file."""
    if not path.is_file():
        return None
    try:
        arrays = read_npz(path)
        meta = json.loads(str(arrays.pop("meta")))
        found = meta.pop("key")
    except (OSError, ValueError, KeyError, EOFError, TypeError, AttributeError, zipfile.BadZipFile) as err:
        raise InputError(str(path), f"not a readable checkpoint ({type(err).__name__}: {err}); "
                                    "remove it to start afresh") from None
    if found != key:
        raise InputError(str(path), "a checkpoint of another run (scene, settings, design or printer); "
                                    "remove it to start afresh")
    check_arrays(path, arrays, shapes or {}, ranges)
    for name, kind in (meta_types or {}).items():
        if not isinstance(meta.get(name), kind) or isinstance(meta.get(name), bool):
            raise damaged(path, f"{name}: missing or of the wrong type")
    return meta, arrays


def check_arrays(path: Path, arrays: dict[str, np.ndarray], shapes: dict[str, tuple[int, ...]],
                 ranges: dict[str, tuple[float, float]] | None = None) -> None:
    """Raise the :func:`damaged` error of ``path`` unless ``arrays`` holds the finite float arrays
    of ``shapes``, each named in ``ranges`` within its ``(low, high)``; those named ``v*`` (Adam's
    second moments) must also be at least 0."""
    for name, shape in shapes.items():
        if name not in arrays or arrays[name].shape != shape or arrays[name].dtype.kind != "f":
            raise damaged(path, f"{name}: expected a float array of shape {shape}")
        if not np.isfinite(arrays[name]).all():
            raise damaged(path, f"{name}: contains NaN or infinite values")
        if name.startswith("v") and arrays[name].min(initial=0.0) < 0.0:
            raise damaged(path, f"{name}: negative values in a second moment, which is at least 0")
    for name, (low, high) in (ranges or {}).items():
        values = arrays[name]
        if values.size and (values.min() < low or values.max() > high):
            raise damaged(path, f"{name}: values from {values.min():g} to {values.max():g}, outside the run's "
                                f"[{low:g}, {high:g}]")
