"""Rendering with Mitsuba 3: every view of a scene dict, in passes, composited and white-normalised.

A view's samples are split into passes (:func:`pass_plan`): pairs of passes of :data:`PASS_SPP`
samples per pixel, then the rest in two passes as equal as can be, each with its own seed (derived
from the run's seed, the view and the pass), and averaged: with a box pixel filter this equals one
render at the full sample count, keeps memory flat at any ``spp`` and drives the progress bar. The
environment is hidden from camera rays; the render's alpha (coverage) puts the scene's background
colour behind the object, as in the analytic model. Values are linear RGB (Rec. 709 primaries, D65
white).

A render of two passes or more (2 spp or more) also keeps the averages of its even and of its odd
passes (:attr:`Render.halves`): two independent renders of half the samples each (to one sample),
whose difference measures the render's Monte Carlo noise (the check's ``render_noise``). It keeps
the sums of its whole pairs too (:attr:`Render.pairs`), so that a render of the same view with more
samples goes on from them (``resume``) and equals, to the bit, a render of that many samples from
scratch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from vdinv.errors import InputError
from vdinv.mitsuba_env import mitsuba

PASS_SPP = 16


@dataclass(frozen=True)
class PairSums:
    """Where a render of more samples goes on from: the sums over the first ``pairs`` pairs of
    passes of :data:`PASS_SPP` of view ``index`` with ``seed``, of the even passes and of the odd
    ones (``sums``: image times samples per pixel, float64 (h, w, C) arrays, or 0.0 for no pairs)."""

    index: int
    seed: int
    pairs: int
    sums: tuple


@dataclass(frozen=True)
class Render:
    """One view: ``rgb`` (h, w, 3) linear, over a black background; ``alpha`` (h, w) coverage;
    ``halves`` the renders of its even and of its odd passes, ``None`` for a render of one pass;
    ``pairs`` the sums of its whole pairs of passes (``None`` for a render that is not
    :func:`render_view`'s)."""

    rgb: np.ndarray
    alpha: np.ndarray
    halves: tuple[Render, Render] | None = None
    pairs: PairSums | None = None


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


def pass_plan(spp: int) -> tuple[int, ...]:
    """The samples per pixel of each pass of a render of ``spp``: ``spp // 32`` pairs of passes of
    :data:`PASS_SPP` (16), then the rest in two passes that differ by one sample at most (one pass
    for a rest of one), so that the even passes and the odd ones hold half the samples each."""
    pairs, rest = divmod(spp, 2 * PASS_SPP)
    return (PASS_SPP,) * (2 * pairs) + tuple(n for n in (rest - rest // 2, rest // 2) if n)


def passes(spp: int, resume: Render | None = None) -> int:
    """How many passes :func:`render_view` makes for ``spp``, going on from ``resume`` if given."""
    return len(pass_plan(spp)) - (2 * resume.pairs.pairs if resume is not None else 0)


def render_view(mi_scene, index: int, spp: int, seed: int, *, on_pass: Callable[[], None] | None = None,
                resume: Render | None = None) -> Render:
    """Render sensor ``view_{index}`` of a loaded scene with ``spp`` samples per pixel, in the
    passes of :func:`pass_plan`. ``resume``: an earlier render of this view of this scene with as
    many samples or fewer and the same ``seed``, whose whole pairs of passes are not rendered again
    (the result is the same to the bit)."""
    mi = mitsuba()
    sensor = view_sensors(mi_scene)[index]
    plan = pass_plan(spp)
    whole_pairs = spp // (2 * PASS_SPP)
    start = resume.pairs if resume is not None else PairSums(index, seed, 0, (0.0, 0.0))
    if (start.index, start.seed) != (index, seed) or start.pairs > whole_pairs:
        raise ValueError(f"a render of view {start.index} with seed {start.seed} and {start.pairs} pairs of passes "
                         f"cannot go on to view {index} with seed {seed} at {spp} spp")
    sums, kept = list(start.sums), start
    for k in range(2 * start.pairs, len(plan)):
        image = np.asarray(mi.render(mi_scene, sensor=sensor, spp=plan[k], seed=_seed(seed, index, k)),
                           dtype=np.float64)
        sums[k % 2] = sums[k % 2] + image * plan[k]
        if k + 1 == 2 * whole_pairs:  # the last whole pair is in
            kept = PairSums(index, seed, whole_pairs, tuple(sums))
        if on_pass:
            on_pass()
    whole = replace(_render((sums[0] + sums[1]) / spp), pairs=kept)
    if len(plan) < 2:
        return whole
    return replace(whole, halves=(_render(sums[0] / sum(plan[0::2])), _render(sums[1] / sum(plan[1::2]))))


def _render(image: np.ndarray) -> Render:
    """The :class:`Render` of Mitsuba's image (h, w, C): RGBA, or RGBA and the albedo AOV after it."""
    rgb = image[..., 4:7] if image.shape[-1] >= 7 else image[..., :3]
    return Render(rgb, image[..., 3])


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
