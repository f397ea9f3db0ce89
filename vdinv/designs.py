"""Design files: ``design.npz`` with ``heights`` (ny, nx) mm, ``colors`` (ny, nx, 3) linear RGB in
[0, 1], ``pitch_mm``, and optionally ``face_colors`` (ny, nx, 5, 3) in the order top, -x, +x, -y, +y."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv.config import array_digest
from vdinv.errors import InputError, check_array, check_number
from vdinv.io import read_npz, write_npz

KEYS = ("heights", "colors", "pitch_mm", "face_colors")
MAX_PITCH_MM = 100.0  # bars 10 cm wide are a typo, not a design (and the printers' pixel counts overflow)
MAX_HEIGHT_MM = 10_000.0  # bars 10 m tall likewise (and their numbers would fill a message)


@dataclass(frozen=True)
class Design:
    """A validated bar heightfield: ``heights`` (ny, nx) in mm, ``colors`` (ny, nx, 3) per bar and
    ``face_colors`` (ny, nx, 5, 3) per face (top, -x, +x, -y, +y) when present, linear RGB in
    [0, 1]; ``pitch_mm`` is the bars' width in mm."""

    heights: np.ndarray
    colors: np.ndarray
    pitch_mm: float
    face_colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        h = check_array("heights", self.heights, ndim=2, lo=0.0, hi=MAX_HEIGHT_MM)
        if h.size == 0:
            raise InputError("heights", "the grid needs at least one bar")
        ny, nx = h.shape
        c = check_array("colors", self.colors, ndim=3, lo=0.0, hi=1.0, shape={0: ny, 1: nx, 2: 3})
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "colors", c)
        object.__setattr__(self, "pitch_mm", check_number("pitch_mm", self.pitch_mm, 0.0, MAX_PITCH_MM, lo_open=True))
        if self.face_colors is not None:
            f = check_array("face_colors", self.face_colors, ndim=4, lo=0.0, hi=1.0, shape={0: ny, 1: nx, 2: 5, 3: 3})
            object.__setattr__(self, "face_colors", f)

    @property
    def render_colors(self) -> np.ndarray:
        """What the renderer takes: per-face colours if present, else per-bar colours."""
        return self.colors if self.face_colors is None else self.face_colors

    def digest(self) -> str:
        """A hash of the design's pitch, heights and rendered colours: what ties a run or a check to
        the design it started from."""
        return array_digest(np.float64(self.pitch_mm).tobytes(), (self.heights, self.render_colors))


def save(design: Design, path: str | Path) -> Path:
    """Write ``design.npz`` atomically."""
    arrays = {"heights": design.heights, "colors": design.colors, "pitch_mm": np.float64(design.pitch_mm)}
    if design.face_colors is not None:
        arrays["face_colors"] = design.face_colors
    return write_npz(path, **arrays)


def load(path: str | Path) -> Design:
    """Read and validate a design file; every problem names the file and the key."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "a folder, not a design file" if p.is_dir() else "design file not found")
    if not zipfile.is_zipfile(p):
        raise InputError(str(path), "not an .npz design file (a zip archive of .npy arrays)")
    try:
        arrays = read_npz(p)
    except (OSError, ValueError, EOFError, TypeError, AttributeError, zipfile.BadZipFile) as err:
        raise InputError(str(path), f"not a readable .npz design file ({type(err).__name__}: {err})") from None
    unknown = sorted(set(arrays) - set(KEYS))  # (a member that is no .npy array at all, such as a readme, too)
    if unknown:
        raise InputError(f"{path}: {unknown[0]}", f"unknown key; valid keys: {', '.join(KEYS)}")
    damaged = [k for k, v in arrays.items() if not isinstance(v, np.ndarray)]  # members that are not .npy arrays
    if damaged:
        raise InputError(f"{path}: {damaged[0]}", "not a numpy array (.npy) inside the .npz file: the file is damaged")
    for key in KEYS[:3]:
        if key not in arrays:
            raise InputError(f"{path}: {key}", "missing")
    pitch = arrays["pitch_mm"]
    if pitch.shape != () or pitch.dtype.kind not in "iuf":
        raise InputError(f"{path}: pitch_mm", f"expected a real number (mm), got {pitch.dtype} of shape {pitch.shape}")
    try:
        return Design(arrays["heights"], arrays["colors"], float(pitch), arrays.get("face_colors"))
    except InputError as err:
        raise err.within(f"{path}:") from None
