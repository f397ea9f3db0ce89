"""Rendering with Mitsuba 3: every view of a scene dict, in passes, composited and white-normalised.

A view's samples are split into passes of at most :data:`PASS_SPP` samples per pixel, each with
its own seed (derived from the run's seed, the view and the pass), and averaged: with a box pixel
filter this equals one render at the full sample count, keeps memory flat at any ``spp`` and
drives the progress bar. The environment is hidden from camera rays; the render's alpha
(coverage) puts the scene's background colour behind the object, as in the analytic model.
Values are linear RGB (Rec. 709 primaries, D65 white).

A render of two passes or more also keeps the averages of its even and of its odd passes
(:attr:`Render.halves`): two independent renders of about half the samples each, whose difference
measures the render's Monte Carlo noise (the check's ``render_noise``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from vdinv.errors import InputError
from vdinv.mitsuba_env import mitsuba

PASS_SPP = 16


@dataclass(frozen=True)
class Render:
    """One view: ``rgb`` (h, w, 3) linear, over a black background; ``alpha`` (h, w) coverage;
    ``halves`` the renders of its even and of its odd passes, ``None`` for a render of one pass."""

    rgb: np.ndarray
    alpha: np.ndarray
    halves: tuple[Render, Render] | None = None


def view_sensors(mi_scene) -> list:
    """The sensors of a scene of :mod:`vdinv.mitsuba_scene`, in view order: its dictionaries list
    ``view_{i}`` in that order, and Mitsuba keeps it, but gives two identical sensors (two views of
    one camera) the first one's id, so an id names no view for sure."""
    sensors = list(mi_scene.sensors())
    if not all(s.id().startswith("view_") for s in sensors):
        raise ValueError(f"expected only view sensors, got {[s.id() for s in sensors]}")
    return sensors


def _seed(seed: int, index: int, k: int) -> int:
    """The sampler seed of pass ``k`` of view ``index`` (a 32-bit integer)."""
    return (seed * 1_000_003 + index * 7_919 + k * 104_729) % 2**32


def render_view(mi_scene, index: int, spp: int, seed: int, *, on_pass: Callable[[], None] | None = None) -> Render:
    """Render sensor ``view_{index}`` of a loaded scene with ``spp`` samples per pixel."""
    mi = mitsuba()
    sensor = view_sensors(mi_scene)[index]
    passes = [PASS_SPP] * (spp // PASS_SPP) + ([spp % PASS_SPP] if spp % PASS_SPP else [])
    sums, counts = [0.0, 0.0], [0, 0]  # the even passes' and the odd ones'
    for k, n in enumerate(passes):
        image = np.asarray(mi.render(mi_scene, sensor=sensor, spp=n, seed=_seed(seed, index, k)),
                           dtype=np.float64)
        sums[k % 2] = sums[k % 2] + image * n
        counts[k % 2] += n
        if on_pass:
            on_pass()
    whole = _render((sums[0] + sums[1]) / spp)
    if len(passes) < 2:
        return whole
    return replace(whole, halves=(_render(sums[0] / counts[0]), _render(sums[1] / counts[1])))


def _render(image: np.ndarray) -> Render:
    """The :class:`Render` of Mitsuba's image (h, w, C): RGBA, or RGBA and the albedo AOV after it."""
    rgb = image[..., 4:7] if image.shape[-1] >= 7 else image[..., :3]
    return Render(rgb, image[..., 3])


def passes(spp: int) -> int:
    """How many passes :func:`render_view` makes for ``spp``."""
    return -(-spp // PASS_SPP)


def normalised(render: Render, white: np.ndarray, background: np.ndarray, view: str) -> np.ndarray:
    """The render of ``view`` (its name in messages) divided by the white level ``white`` (3,), over
    a uniform ``background`` (linear RGB); a render that is not finite is an error naming the view."""
    image = render.rgb / np.asarray(white) + (1.0 - render.alpha)[..., None] * np.asarray(background)
    if not np.all(np.isfinite(image)):
        raise InputError(view, "the Mitsuba render holds values that are not finite (is the eye inside the "
                               "print, or a printer length degenerate?)")
    return image


def white_level(white: Render, mask: np.ndarray, view: str) -> np.ndarray:
    """Per-channel level (3,) of the white-reference render of ``view`` (its name in messages) over
    the object's pixels (all pixels where ``mask`` is empty); one that is black or not finite is an
    error naming the view, as nothing could be divided by it."""
    pixels = white.rgb[mask] if mask.any() else white.rgb.reshape(-1, 3)
    level = pixels.mean(axis=0)
    if not (np.all(np.isfinite(level)) and level.min() > 0.0):
        raise InputError(view, f"the white reference renders {[float(v) for v in level]} under the scene's light; "
                               "every channel must be lit (see lighting and the view's elevation)")
    return level
