"""What the geometry of square bars allows any design to show: lower bounds on design quality.

Top-area bound (:func:`top_fraction_bound`). In an orthographic view whose azimuth is a multiple of
90 degrees, at elevation ``el`` below 90, every image column is one row of bars seen edge-on (the
2D strip model). Measured along the column, a bar whose near wall is visible shows at most its
height ``h <= k_h`` of wall, and then its whole top, of length ``p tan(el)`` (nothing in front can
hide a top whose near edge is seen: every ray over the top passes higher over the bars in front
than the ray over its near edge). Every visible wall comes with its top, other visible pieces are
tops, so in every column at least ``f = p tan(el) / (p tan(el) + k_h)`` of the bars' visible
surface is tops; straight down (``el = 90``) it is all tops.

Shared-top bound (:func:`shared_top_bound`). A second view straight down sees every top, and
each top's share of its image is at least the share the oblique view gives it (the oblique view's
image of the bars is at least the footprint's, each top at most the footprint cell's). With
per-face colours a top has one colour for both views. With ``E_A`` and ``E_B`` the two views'
mean CIEDE2000 over the bars' visible surface (pixels much smaller than a bar: the limit of
box-filtered renders as the resolution grows) and ``A`` the oblique view's solid target colour,
for every ``lambda >= 0``

    E_A + lambda E_B >= f * min_t min_c [dE(A, c) + lambda dE(B_t, c)],

the minimum over the tops ``t`` (their straight-down targets ``B_t``) and over all colours ``c``.
So ``max(E_A, E_B) >= f * mu(lambda) / (1 + lambda)`` for the best ``lambda``. Pixels that mix a
top and a wall can score below this bound at coarse resolutions: CIEDE2000 of a mixture is not
the mixture of CIEDE2000s.

Colours are linear RGB in [0, 1]; lengths in mm; angles in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vdinv.cameras import View, frame
from vdinv.colorimetry import delta_e_2000
from vdinv.errors import InputError, check_number

GRID_LEVELS = 17  # candidate colours per channel before the local refinement
REFINED_TOPS = 3  # local refinements per weight: the tops with the lowest grid minimum
ZOOM_LEVELS, ZOOM_ROUNDS = 7, 7  # the refinement's grids: colours per channel, rounds (last step ~2e-5)
LAMBDAS = np.concatenate([np.linspace(0.0, 2.0, 21), np.linspace(2.5, 10.0, 6)])  # the weights tried


def top_fraction_bound(pitch_mm: float, max_height_mm: float, elevation_deg: float) -> float:
    """Least fraction of the bars' visible surface that is tops, in every image column of an
    orthographic view at an axis-aligned azimuth and elevation ``elevation_deg`` in (0, 90]."""
    check_number("pitch_mm", pitch_mm, 0.0, lo_open=True)
    check_number("max_height_mm", max_height_mm, 0.0, lo_open=True)
    check_number("elevation_deg", elevation_deg, 0.0, 90.0, lo_open=True)
    if elevation_deg >= 90.0:
        return 1.0
    run = pitch_mm * math.tan(math.radians(elevation_deg))
    return run / (run + max_height_mm)


def targets_at_tops(view: View, target: np.ndarray, shape: tuple[int, int], pitch_mm: float) -> np.ndarray:
    """The straight-down orthographic ``view``'s target (height, width, 3) at the centre of every
    bar's top (ny, nx, 3): the pixel each top's centre falls in (clamped to the image)."""
    if view.projection != "orthographic" or view.elevation_deg < 90.0:
        raise InputError("view", "the shared-top bound needs a straight-down orthographic view (elevation 90)")
    ny, nx = shape
    f = frame(view, (nx * pitch_mm, ny * pitch_mm))
    size = view.extent_mm / view.width
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * pitch_mm, (np.arange(ny) + 0.5) * pitch_mm)
    offsets = np.stack([gx, gy, np.zeros_like(gx)], -1) - f.target
    col = np.floor(offsets @ f.right / size + view.width / 2).astype(int).clip(0, view.width - 1)
    row = np.floor(view.height / 2 - offsets @ f.up / size).astype(int).clip(0, view.height - 1)
    return np.asarray(target)[row, col]


@dataclass(frozen=True)
class SharedTopBound:
    """``bound``: least possible ``max(E_A, E_B)`` (CIEDE2000); ``lam``: the weight that gives it;
    ``color``: linear RGB of the compromise top colour at that weight (for the binding top)."""

    bound: float
    lam: float
    color: tuple[float, float, float]


def _cube(values: np.ndarray) -> np.ndarray:
    """Every RGB triple (K, 3) with each channel taking one of ``values``."""
    return np.stack(np.meshgrid(values, values, values, indexing="ij"), -1).reshape(-1, 3)


def _to_each(reference: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """CIEDE2000 from ``reference`` (3,) to every candidate colour (K, 3)."""
    return delta_e_2000(np.broadcast_to(reference, candidates.shape), candidates)


def _zoom(a: np.ndarray, b: np.ndarray, lam: float, start: np.ndarray) -> tuple[float, np.ndarray]:
    """Local minimum of ``dE(a, c) + lam dE(b, c)`` over ``c`` in [0, 1]^3 near ``start``: grids of
    ``ZOOM_LEVELS**3`` colours around the best so far, a third as wide each round."""
    best, value = start, np.inf
    half = 1.0 / (GRID_LEVELS - 1)
    offsets = _cube(np.linspace(-1.0, 1.0, ZOOM_LEVELS))
    for _ in range(ZOOM_ROUNDS):
        trial = np.clip(best + half * offsets, 0.0, 1.0)
        cost = _to_each(a, trial) + lam * _to_each(b, trial)
        k = int(np.argmin(cost))
        best, value = trial[k], min(value, float(cost[k]))
        half /= 3.0
    return value, best


def shared_top_bound(color_a: np.ndarray, top_targets: np.ndarray, fraction: float) -> SharedTopBound:
    """The shared-top bound (module docstring) for a view of solid target ``color_a`` (3,) whose
    tops cover at least ``fraction`` of its bars' surface, against a straight-down view whose
    targets at the tops are ``top_targets`` (..., 3).

    The inner minimum over colours is numerical: a grid of ``GRID_LEVELS**3`` colours, then a local
    refinement (:func:`_zoom`) for the :data:`REFINED_TOPS` tops with the lowest grid minimum; a
    minimum missed would make the bound too high.
    """
    a = np.asarray(color_a, dtype=np.float64)
    tops = np.unique(np.asarray(top_targets, dtype=np.float64).reshape(-1, 3), axis=0)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or not np.all(np.isfinite(tops)):
        raise InputError("targets", "expected finite linear RGB colours")
    check_number("fraction", fraction, 0.0, 1.0)
    candidates = _cube(np.linspace(0.0, 1.0, GRID_LEVELS))
    to_a, to_b = _to_each(a, candidates), np.stack([_to_each(t, candidates) for t in tops])
    best = SharedTopBound(0.0, 0.0, tuple(a))
    for lam in LAMBDAS:
        cost = to_a[None, :] + lam * to_b  # (T, K)
        mu, mu_c = np.inf, a
        for t in np.argsort(cost.min(axis=1))[:REFINED_TOPS]:
            value, color = _zoom(a, tops[t], lam, candidates[int(np.argmin(cost[t]))])
            if value < mu:
                mu, mu_c = value, color
        value = fraction * mu / (1.0 + lam)
        if value > best.bound:
            best = SharedTopBound(value, float(lam), tuple(float(v) for v in mu_c))
    return best
