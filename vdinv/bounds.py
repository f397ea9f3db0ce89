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

Opposite-view bound (:func:`opposite_top_fraction`, :func:`shared_top_lengths`). Two orthographic
views A and C at opposite axis-aligned azimuths (elevations ``el_A``, ``el_C``, slopes
``s = tan(el)``) look along the same rows of bars from their two ends; with per-face colours a top
seen by both has one colour for both. Along a row (length ``L``, ``x`` from A's end) take the
envelope ``g(x) = max(h(x), sup_y c_y(x))`` of the shadow lines ``c_y(x) = h(y) - s_A (x - y)``
of the bars before ``x`` and ``h(y) - s_C (y - x)`` of those after it: a top point is seen by
both views exactly where ``g = h``. Elsewhere ``g`` is a max of falling lines (slope ``-s_A``)
and rising ones (``s_C``), which has no local maximum. So every peak of ``g`` is a flat run from
a bar's left edge to a bar's right edge, at least one pitch ``p`` long. Between two peaks ``g``
falls and rises by at most ``k_h`` each way, which takes at most ``W = k_h / s_A + k_h / s_C``
of row besides flat runs (seen by both); before the first peak it rises from ``g(0)``, after the
last it falls to ``g(L)``. With ``K`` peaks the tops seen by both are ``Z >= K p`` long and
``L <= Z + K W - g(0) / s_C - g(L) / s_A``. A's image of the row is ``L + g(L) / s_A`` long in
units of top length (C's ``L + g(0) / s_C``), plus ``d / s`` for the base plate's side of depth
``d``. With ``M`` the larger of ``g(L) / s_A`` and ``g(0) / s_C``, both views show tops seen by
both on at least

    F = min over K >= 1, 0 <= M <= k_h / min(s) of  max(K p, L - K W + M) / (L + M + d / min(s))

of their image of the bars; one-bar fins spaced so that the two views' shadows just meet between
them attain ``F``. The shared-top inequality above with ``f = F`` and the C view's solid target in
place of ``B_t`` then bounds ``max(E_A, E_C)``, the worse of two opposite views;
:func:`opposite_view_bound` sharpens it by keeping each view's own image length, and fins whose
tops take the compromise colour attain that bound.

Colours are linear RGB in [0, 1]; lengths in mm; angles in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vdinv.cameras import View, frame
from vdinv.colorimetry import delta_e_2000
from vdinv.errors import InputError, check_number

GRID_LEVELS = 17  # candidate colours per channel before the local refinement
REFINED_TOPS = 3  # local refinements per weight: the tops with the lowest grid minimum
REFINED_STARTS = 4  # and from each of its lowest local minima on the grid (the cost is not convex)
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


def _slopes(elevation_a_deg: float, elevation_c_deg: float) -> tuple[float, float]:
    """``tan`` of the two elevations: how far each view's rays fall per mm they travel."""
    return math.tan(math.radians(elevation_a_deg)), math.tan(math.radians(elevation_c_deg))


def _opposite_slopes(pitch_mm: float, max_height_mm: float, length_mm: float, elevation_a_deg: float,
                     elevation_c_deg: float, base_depth_mm: float) -> tuple[float, float]:
    """:func:`_slopes` of two opposite views, after checking the grid's numbers and the elevations."""
    for name, value in (("pitch_mm", pitch_mm), ("max_height_mm", max_height_mm), ("length_mm", length_mm)):
        check_number(name, value, 0.0, lo_open=True)
    check_number("base_depth_mm", base_depth_mm, 0.0)
    for name, value in (("elevation_a_deg", elevation_a_deg), ("elevation_c_deg", elevation_c_deg)):
        check_number(name, value, 0.0, 90.0, lo_open=True, hi_open=True)
    return _slopes(elevation_a_deg, elevation_c_deg)


def opposite_top_fraction(pitch_mm: float, max_height_mm: float, length_mm: float, elevation_a_deg: float,
                          elevation_c_deg: float, base_depth_mm: float = 0.0) -> float:
    """Least fraction ``F`` of either view's image of the bars that shows tops seen by both, for two
    orthographic views at opposite axis-aligned azimuths looking along rows ``length_mm`` long
    (module docstring); elevations in (0, 90)."""
    slopes = _opposite_slopes(pitch_mm, max_height_mm, length_mm, elevation_a_deg, elevation_c_deg, base_depth_mm)
    p, k_h, length = pitch_mm, max_height_mm, length_mm
    gap = k_h / slopes[0] + k_h / slopes[1]
    reach, base = k_h / min(slopes), base_depth_mm / min(slopes)
    best = 1.0
    for peaks in range(1, math.ceil(length / p) + 1):
        # max(K p, L - K W + M) / (L + M + base) falls with M up to M0 = K p - L + K W, then rises
        m = min(max(peaks * p - length + peaks * gap, 0.0), reach)
        best = min(best, max(peaks * p, length - peaks * gap + m) / (length + m + base))
    return best


def axis_aligned(azimuth_deg: float) -> bool:
    """Whether an azimuth (degrees) is a multiple of 90: a view that looks along rows or columns."""
    return math.isclose(azimuth_deg / 90.0, round(azimuth_deg / 90.0), abs_tol=1e-9)


def rows_from(heights: np.ndarray, azimuth_deg: float) -> np.ndarray:
    """The heights (ny, nx) as rows that run away from an orthographic camera at an axis-aligned
    ``azimuth_deg`` (method.md: azimuth 0 looks towards +x, 90 towards +y), for
    :func:`shared_top_lengths` with that camera as view A."""
    if not axis_aligned(azimuth_deg):
        raise InputError("azimuth_deg", f"the opposite-view bound needs a multiple of 90, got {azimuth_deg}")
    h = np.asarray(heights)
    return (h, h.T, h[:, ::-1], h.T[:, ::-1])[round(azimuth_deg / 90.0) % 4]


def shared_top_lengths(rows: np.ndarray, pitch_mm: float, elevation_a_deg: float, elevation_c_deg: float) -> np.ndarray:
    """Length (mm) of each row's tops seen by both opposite views, exactly: ``rows`` (R, n) are
    heights (mm) with index 0 at view A's end (A looks towards higher indices, C the other way)."""
    h = np.asarray(rows, dtype=np.float64)
    s_a, s_c = _slopes(elevation_a_deg, elevation_c_deg)
    n = h.shape[1]
    left = np.arange(n) * pitch_mm
    right = left + pitch_mm
    j, i = np.arange(n)[:, None], np.arange(n)[None, :]  # the top (j) and the bar that may hide it (i)
    rise = h[:, None, :] - h[:, :, None]  # (R, j, i): how far bar i stands above top j
    # A sees top j from x >= right_i + rise / s_A over every bar i before it; C up to left_i - rise / s_C
    start = np.where(i < j, right[None, None, :] + rise / s_a, -np.inf).max(axis=2)
    end = np.where(i > j, left[None, None, :] - rise / s_c, np.inf).min(axis=2)
    seen = np.minimum(end, right) - np.maximum(start, left)
    return np.clip(seen, 0.0, None).sum(axis=1)


def shadow_envelope(row: np.ndarray, pitch_mm: float, elevation_a_deg: float, elevation_c_deg: float,
                    x_mm: np.ndarray) -> np.ndarray:
    """The envelope ``g`` (mm; module docstring) of one row's heights (n,) at positions ``x_mm``
    along it (from view A's end): the highest of the bar there and every bar's shadow line, A's
    falling behind it, C's rising before it. Tops are seen by both views where it equals the bar."""
    h = np.asarray(row, dtype=np.float64)
    x = np.asarray(x_mm, dtype=np.float64)[:, None]
    s_a, s_c = _slopes(elevation_a_deg, elevation_c_deg)
    left = np.arange(h.size) * pitch_mm
    right = left + pitch_mm
    lines = np.where(x >= right, h - s_a * (x - right), np.where(x <= left, h - s_c * (left - x), h))
    return lines.max(axis=1)


def shared_top_shares(rows: np.ndarray, pitch_mm: float, elevation_a_deg: float, elevation_c_deg: float,
                      base_depth_mm: float = 0.0) -> tuple[float, float]:
    """Share of view A's and of view C's image of the bars (orthographic, resolved) that shows tops
    seen by both: what :func:`opposite_top_fraction` bounds from below. ``rows`` as for
    :func:`shared_top_lengths`."""
    h = np.asarray(rows, dtype=np.float64)
    shared = shared_top_lengths(h, pitch_mm, elevation_a_deg, elevation_c_deg).sum()
    n = h.shape[1]
    left = np.arange(n) * pitch_mm
    shares = []
    for s, far in zip(_slopes(elevation_a_deg, elevation_c_deg), (left + pitch_mm - n * pitch_mm, -left)):
        # the image of a row, in units of top length: the row, what stands above its far end, the base's side
        beyond = np.clip((h / s + far[None, :]).max(axis=1), 0.0, None)
        shares.append(float(shared / (h.shape[0] * n * pitch_mm + beyond.sum() + h.shape[0] * base_depth_mm / s)))
    return shares[0], shares[1]


def targets_over_tops(view: View, target: np.ndarray, shape: tuple[int, int], pitch_mm: float) -> np.ndarray:
    """The straight-down orthographic ``view``'s target (height, width, 3) at every pixel that
    overlaps the footprint of the ``shape = (ny, nx)`` grid (by a positive area), (k, 3). A top's
    colour meets the targets of every pixel it covers, so the shared-top bound, a minimum over
    tops, takes the minimum over all of them (the pixel under each top's centre alone overstates
    it where the target varies within a top)."""
    if view.projection != "orthographic" or view.elevation_deg < 90.0:
        raise InputError("view", "the shared-top bound needs a straight-down orthographic view (elevation 90)")
    ny, nx = shape
    size_mm = (nx * pitch_mm, ny * pitch_mm)
    f = frame(view, size_mm)
    size = view.extent_mm / view.width
    sx = (np.arange(view.width) + 0.5 - view.width / 2) * size
    sy = (view.height / 2 - np.arange(view.height) - 0.5) * size
    centres = (f.target + sx[None, :, None] * f.right + sy[:, None, None] * f.up)[..., :2]  # (height, width, 2)
    corners = np.array([[x, y] for x in (0.0, size_mm[0]) for y in (0.0, size_mm[1])])
    overlap = np.ones(centres.shape[:2], dtype=bool)
    # two convex shapes overlap by an area iff their projections on every edge direction overlap by a length
    for axis in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), f.right[:2], f.up[:2]):
        reach = 0.5 * size * (abs(f.right[:2] @ axis) + abs(f.up[:2] @ axis))  # the pixel's half-extent
        ends = corners @ axis
        centre = centres @ axis
        overlap &= (centre + reach > ends.min() + 1e-9) & (centre - reach < ends.max() - 1e-9)
    return np.asarray(target)[overlap]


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


CANDIDATES = _cube(np.linspace(0.0, 1.0, GRID_LEVELS))  # the colour grid every inner minimum starts from


def _to_each(reference: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """CIEDE2000 from ``reference`` (3,) to every candidate colour (K, 3)."""
    return delta_e_2000(np.broadcast_to(reference, candidates.shape), candidates)


def _zoom(refs: np.ndarray, weights, start: np.ndarray) -> tuple[float, np.ndarray]:
    """Local minimum of ``sum_i weights_i dE(refs_i, c)`` over ``c`` in [0, 1]^3 near ``start``:
    grids of ``ZOOM_LEVELS**3`` colours around the best so far, a third as wide each round."""
    best, value = start, np.inf
    half = 1.0 / (GRID_LEVELS - 1)
    offsets = _cube(np.linspace(-1.0, 1.0, ZOOM_LEVELS))
    for _ in range(ZOOM_ROUNDS):
        trial = np.clip(best + half * offsets, 0.0, 1.0)
        cost = sum(w * _to_each(r, trial) for r, w in zip(refs, weights) if w != 0.0)
        k = int(np.argmin(cost))
        best, value = trial[k], min(value, float(cost[k]))
        half /= 3.0
    return value, best


def _grid_minima(cost: np.ndarray) -> np.ndarray:
    """Indices of the lowest :data:`REFINED_STARTS` local minima (against the 6 neighbours) of a
    cost over the colours of :data:`CANDIDATES`."""
    cube = cost.reshape((GRID_LEVELS,) * 3)
    padded = np.pad(cube, 1, constant_values=np.inf)
    lowest = np.ones(cube.shape, dtype=bool)
    for axis in range(3):
        for shift in (-1, 1):
            lowest &= cube <= np.roll(padded, shift, axis)[1:-1, 1:-1, 1:-1]
    index = np.flatnonzero(lowest)
    return index[np.argsort(cost[index])][:REFINED_STARTS]


def _weighted_minimum(refs: np.ndarray, weights, on_grid: np.ndarray) -> tuple[float, np.ndarray]:
    """``min_c sum_i weights_i dE(refs_i, c)`` and its colour: the grid (``on_grid``: each
    reference's CIEDE2000 to the grid colours), then :func:`_zoom` from its lowest local minima."""
    cost = np.tensordot(np.asarray(weights, dtype=np.float64), on_grid, axes=1)
    return min((_zoom(refs, weights, CANDIDATES[start]) for start in _grid_minima(cost)), key=lambda r: r[0])


def shared_top_bound(color_a: np.ndarray, top_targets: np.ndarray, fraction: float) -> SharedTopBound:
    """The shared-top bound (module docstring) for a view of solid target ``color_a`` (3,) whose
    tops cover at least ``fraction`` of its bars' surface, against a straight-down view whose
    targets at the tops are ``top_targets`` (..., 3); colours in linear RGB.

    The inner minimum over colours is numerical: a grid of ``GRID_LEVELS**3`` colours, then local
    refinements (:func:`_zoom`) for the :data:`REFINED_TOPS` tops with the lowest grid minimum,
    each from its :data:`REFINED_STARTS` lowest local minima on the grid; a minimum missed would
    make the bound too high.
    """
    a = np.asarray(color_a, dtype=np.float64)
    tops = np.unique(np.asarray(top_targets, dtype=np.float64).reshape(-1, 3), axis=0)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or not np.all(np.isfinite(tops)):
        raise InputError("targets", "expected finite linear RGB colours")
    check_number("fraction", fraction, 0.0, 1.0)
    to_a, to_b = _to_each(a, CANDIDATES), np.stack([_to_each(t, CANDIDATES) for t in tops])
    best = SharedTopBound(0.0, 0.0, tuple(a))
    for lam in LAMBDAS:
        cost = to_a[None, :] + lam * to_b  # (T, K)
        mu, mu_c = np.inf, a
        for t in np.argsort(cost.min(axis=1))[:REFINED_TOPS]:
            value, color = _weighted_minimum((a, tops[t]), (1.0, lam), np.stack([to_a, to_b[t]]))
            if value < mu:
                mu, mu_c = value, color
        value = fraction * mu / (1.0 + lam)
        if value > best.bound:
            best = SharedTopBound(value, float(lam), tuple(float(v) for v in mu_c))
    return best


ENVELOPE_CELLS = 160  # cells per axis of the search over the far ends' envelopes (a lower bound on each cell)
CELL_LAMBDAS = np.concatenate([np.linspace(0.0, 4.0, 801), np.linspace(4.5, 10.0, 12)])  # each cell's weights
# where the colour minimum mu(rho) is sampled: interpolated linearly in between (mu is concave, so its
# chords lie below it, given samples at the minima: an independent search found them at most 1.3e-6 high)
# and held beyond the last (mu does not fall)
RHOS = np.concatenate([np.linspace(0.0, 2.0, 81), np.linspace(2.0, 10.0, 33)[1:], [20.0, 40.0]])


@lru_cache(maxsize=16)
def _colour_minima(color_a: tuple[float, ...], color_c: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``mu(rho) = min_c [dE(A, c) + rho dE(C, c)]`` at :data:`RHOS` and the colours (linear RGB)
    that give it, as in :func:`shared_top_bound`: the grid, then refinements from its lowest local minima."""
    a, c = np.array(color_a), np.array(color_c)
    on_grid = np.stack([_to_each(a, CANDIDATES), _to_each(c, CANDIDATES)])
    best = [_weighted_minimum((a, c), (1.0, rho), on_grid) for rho in RHOS]
    return np.array([b[0] for b in best]), np.array([b[1] for b in best])


def _least_shared_length(pitch_mm: float, length_mm: float, gap_mm: float, reach_mm: float):
    """The convex envelope (vertices, mm) of ``z(S) = min_K max(K p, L - K W + S)`` for ``S`` in
    ``[0, reach_mm]``: the least length of tops seen by both, averaged over rows whose far-end
    terms ``g(0) / s_C + g(L) / s_A`` average ``S`` (Jensen's inequality needs the convex envelope)."""
    peaks = np.arange(1, math.ceil(length_mm / pitch_mm) + 1)
    kinks = np.concatenate([peaks * pitch_mm - length_mm + peaks * gap_mm,
                            (peaks + 1) * pitch_mm - length_mm + peaks * gap_mm, [0.0, reach_mm]])
    s = np.unique(np.clip(kinks, 0.0, reach_mm))
    z = np.maximum(peaks[None, :] * pitch_mm, length_mm - peaks[None, :] * gap_mm + s[:, None]).min(axis=1)
    hull = [0]
    for k in range(1, s.size):  # lower convex hull, left to right (the points are sorted in s)
        while len(hull) >= 2:
            i, j = hull[-2], hull[-1]
            if (z[j] - z[i]) * (s[k] - s[i]) >= (z[k] - z[i]) * (s[j] - s[i]):
                hull.pop()
            else:
                break
        hull.append(k)
    return s[hull], z[hull]


def opposite_view_bound(color_a: np.ndarray, color_c: np.ndarray, pitch_mm: float, max_height_mm: float,
                        length_mm: float, elevation_a_deg: float, elevation_c_deg: float,
                        base_depth_mm: float = 0.0) -> SharedTopBound:
    """Least possible worse score ``max(E_A, E_C)`` of two opposite orthographic views with solid
    targets ``color_a`` and ``color_c`` (linear RGB, (3,); module docstring), each view with its
    own image length; lengths in mm, elevations in degrees.

    Per row, ``E_A + lambda E_C >= Z [dE(A, c) / (L + w + d_A) + lambda dE(C, c) / (L + u + d_C)]``
    with ``w = g(L) / s_A``, ``u = g(0) / s_C`` and ``Z >= z(u + w)`` (:func:`_least_shared_length`);
    over many rows the same holds for the rows' mean ``u`` and ``w`` with ``z``'s convex envelope.
    The minimum over ``u`` and ``w`` is taken on a grid whose cells are bounded from below (``z``
    grows and the bracket falls with each), each cell with its own best ``lambda`` (the design's
    mean lies in one cell); the minimum over colours ``mu(rho)`` of ``dE(A, c) + rho dE(C, c)``
    comes from :func:`_colour_minima`. The result's ``weight`` and ``compromise_top_color`` are
    those of the cell that gives the bound."""
    a, c = (np.asarray(x, dtype=np.float64) for x in (color_a, color_c))
    if a.shape != (3,) or c.shape != (3,) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(c))):
        raise InputError("targets", "expected finite linear RGB colours")
    s_a, s_c = _opposite_slopes(pitch_mm, max_height_mm, length_mm, elevation_a_deg, elevation_c_deg, base_depth_mm)
    length, k_h = length_mm, max_height_mm
    d_a, d_c = base_depth_mm / s_a, base_depth_mm / s_c
    u_max, w_max = k_h / s_c, k_h / s_a
    vertices = _least_shared_length(pitch_mm, length, k_h / s_a + k_h / s_c, u_max + w_max)
    u0, w0 = (np.linspace(0.0, top, ENVELOPE_CELLS + 1) for top in (u_max, w_max))
    lo_u, lo_w = np.meshgrid(u0[:-1], w0[:-1], indexing="ij")
    hi_u, hi_w = np.meshgrid(u0[1:], w0[1:], indexing="ij")
    shared = np.interp(lo_u + lo_w, *vertices)  # a lower bound of z over each cell
    image_a, image_c = length + hi_w + d_a, length + hi_u + d_c  # upper bounds of the images over each cell
    mus, colors = _colour_minima(tuple(a), tuple(c))
    # a design's rows' mean (u, w) lies in one cell, and each lambda bounds that cell: the bound is
    # the least over the cells of the best lambda for each (the best lambda for all cells at once
    # is lower: 2.011 against 2.029 for Figure 1's orthographic pair)
    per_cell, best_lambda = np.zeros(shared.shape), np.zeros(shared.shape)
    for lam in CELL_LAMBDAS:
        value = shared * np.interp(lam * image_a / image_c, RHOS, mus) / image_a / (1.0 + lam)
        better = value > per_cell
        per_cell[better], best_lambda[better] = value[better], lam
    k = np.unravel_index(int(np.argmin(per_cell)), per_cell.shape)
    lam = float(best_lambda[k])
    color = colors[int(np.argmin(np.abs(RHOS - lam * image_a[k] / image_c[k])))]
    return SharedTopBound(float(per_cell[k]), lam, tuple(float(v) for v in color))
