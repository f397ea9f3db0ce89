"""Two opposite perspective views: a lower bound on the worse of them, through the planes that
hold both eyes.

The orthographic opposite-view bound of :mod:`vdinv.bounds` follows a row of bars from both ends.
Perspective rays cross rows, but for two views at azimuths 0 (A, eye on the -x side) and 180 (C)
whose eyes ``(a, y_e, H)`` and ``(c, y_e, H)`` share height and ``y``, every plane through both
eyes, ``y - y_e = eta (H - z)``, holds rays of both; the argument runs plane by plane
(``reports/design-quality/`` has it at length). Lengths in mm, colours linear RGB.

- **Image measure.** A's ray through ``(x, y, z)`` has ``k = (x - a) / (H - z)`` and ``eta``; its
  image point (unit image plane, elevation ``e``) moves across the epipolar lines with ``eta`` and
  along them with ``k``, so that ``dA = j(k) dk deta`` with ``j(k) = (k cos e + sin e)^-3``
  (:meth:`EyePair.density`); C's likewise with ``k = (c - x) / (H - z)``.
- **Straightening.** In a plane, ``X = (x - x_m) / (H - z)`` and ``Z = D / (H - z)`` (``x_m``,
  ``D``: the eyes' midpoint and half distance) make A's rays the lines ``X + Z = k_A`` and C's
  ``Z - X = k_C``: both pencils parallel. Tops stay level (a column top at height ``z`` is
  ``p Z / D`` long in ``X``); walls lean, ``X = xi Z`` with ``xi = (x - x_m) / D``; on a top
  ``dk_A = dk_C = dX``. For the planes whose slice of the grid keeps within its rows at every
  height (the central band of ``eta``) this picture is the same in every plane.
- **One row again.** Keep the slice's upper envelope, one height per grid column (caves only add
  visibility, and what both eyes see of the envelope they see in 3D, on one face, in one colour).
  The envelope ``g`` of both views' shadow lines has slopes -1, 0 and +1 in ``(X, Z)``, the flat
  pieces being the tops both see; it has no local maximum off them, so its peaks are runs of whole
  columns at one height. Between two peaks it falls to at least ``Z0 = D / H`` and rises again, so
  the gap holds at most ``(Z_i - Z0) + (Z_j - Z0)`` of ``X`` that is not shared; before the first
  peak it rises from its height at the row's start (on the leaning end wall), after the last it
  falls to its height at the end. Each view's object pixels in the plane are at most those of
  ``k`` between the near corner at the base and the far end's shadow line.
- **Separation.** If for one weight ``w`` every design has ``w (Num_A - B N_A) + (1 - w) (Num_C -
  B N_C) >= 0``, with ``Num`` the CIEDE2000 summed over the tops both see and ``N`` the object
  pixels, then ``max(E_A, E_C) >= B``. A shared top of colour ``c`` pays at least ``psi = alpha
  mu(beta / alpha)`` per unit ``X``, ``alpha = w j_A``, ``beta = (1 - w) j_C``, with ``mu(rho) =
  min_c [dE(A, c) + rho dE(C, c)]`` (:func:`vdinv.bounds._colour_minima`, less
  :data:`COLOUR_MARGIN`). Planes of the two outer bands count with no shared tops and the image of
  the grid's bounding box there.
- **The plane's minimum** (:func:`plane_minimum`) is a dynamic programme over column edges and
  cells of height, every quantity rounded the safe way (lengths and ``psi`` down, budgets and
  images up), so that every design's plane costs at least its value.

Validity: base without visible sides (``render.base_depth_mm = 0``), solid targets, heights in
``[0, k_h]``, the grid's bounding box inside both images. It ignores that a face partly shared
has one colour for all of it, which is most of the gap to the best design found (fins).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from vdinv.bounds import RHOS, _colour_minima
from vdinv.cameras import View, frame

Z_CELLS = 64  # cells of height (of Z) in the plane's dynamic programme
X_CELLS = 2400  # cells of X over which the least psi of a gap's extra shared length is taken
COARSE = (24, 1200)  # (Z_CELLS, X_CELLS) of the first scan over the weights
GAP_BLOCK = 8  # end edges of the gaps' table built at once (its temporaries: GAP_BLOCK / (n + 1) of the table each)
WEIGHTS = np.linspace(0.3, 0.7, 9)  # the first scan's weights of view A; then those of REFINE from the best
REFINE = np.linspace(-0.02, 0.02, 5)
COLOUR_MARGIN = 1e-5  # taken off mu: its samples lie up to 2.3e-6 above the true minimum
EDGE_PLANES = 4001  # planes of each outer band in the upper sum of their image
EYE_TOLERANCE_MM = 1e-9  # the eyes' heights and y must agree (rounding only): the planes hold both
BISECTION_TOL = 1e-4  # of the bound, CIEDE2000 (the value returned is proven, the next one up not)


@dataclass(frozen=True)
class EyePair:
    """The eyes of two opposite perspective views over a grid: ``a`` and ``c`` (x, mm) of A (on
    the -x side) and C, their common ``y_e`` and height ``H``, the views' elevations (radians),
    the grid's size ``lx`` x ``ly``, its pitch and ``k_h`` (mm)."""

    a: float
    c: float
    y_e: float
    H: float
    el_a: float
    el_c: float
    lx: float
    ly: float
    pitch: float
    k_h: float

    @property
    def x_m(self) -> float:
        return 0.5 * (self.a + self.c)

    @property
    def D(self) -> float:
        return 0.5 * (self.c - self.a)

    @property
    def z0(self) -> float:
        """``Z`` of the base (z = 0)."""
        return self.D / self.H

    @property
    def z1(self) -> float:
        """``Z`` of the tallest bar (z = k_h)."""
        return self.D / (self.H - self.k_h)

    @property
    def lam_s(self) -> float:
        """The row's start (x = 0) is the line ``X = -lam_s Z``."""
        return self.x_m / self.D

    @property
    def lam_e(self) -> float:
        """The row's end (x = lx) is the line ``X = lam_e Z``."""
        return (self.lx - self.x_m) / self.D

    @property
    def band(self) -> float:
        """Width in ``eta`` of the central band of planes, whose slice of the grid keeps within its
        rows at every height."""
        return self.ly / self.H

    def density(self, view: str, k) -> np.ndarray:
        """``j(k)``: the image measure per ``dk deta`` of view ``"a"`` or ``"c"``."""
        el = self.el_a if view == "a" else self.el_c
        return (np.asarray(k) * math.cos(el) + math.sin(el)) ** -3.0

    def measure(self, view: str, k0, k1) -> np.ndarray:
        """The integral of :meth:`density` over ``[k0, k1]``."""
        el = self.el_a if view == "a" else self.el_c
        cos, sin = math.cos(el), math.sin(el)
        return 0.5 / cos * ((np.asarray(k0) * cos + sin) ** -2.0 - (np.asarray(k1) * cos + sin) ** -2.0)


def eye_pair(view_a: View, view_c: View, shape: tuple[int, int], pitch_mm: float, max_height_mm: float
             ) -> EyePair | None:
    """The :class:`EyePair` of ``view_a`` (azimuth 0) and ``view_c`` (azimuth 180) over a grid of
    ``shape`` (ny, nx) bars, or None where the bound does not apply: not both perspective at those
    azimuths, eyes not at one height and ``y`` (:data:`EYE_TOLERANCE_MM`), not beyond the grid's ends and above its
    tallest bar, or a bounding box of the grid not inside both images."""
    ny, nx = shape
    size = (nx * pitch_mm, ny * pitch_mm)
    if any(v.projection != "perspective" for v in (view_a, view_c)):
        return None
    if view_a.azimuth_deg % 360.0 != 0.0 or view_c.azimuth_deg % 360.0 != 180.0:
        return None
    frames = [frame(v, size) for v in (view_a, view_c)]
    eyes = [f.back(v.distance_mm) for f, v in zip(frames, (view_a, view_c))]
    if abs(eyes[0][1] - eyes[1][1]) > EYE_TOLERANCE_MM or abs(eyes[0][2] - eyes[1][2]) > EYE_TOLERANCE_MM:
        return None
    pair = EyePair(float(eyes[0][0]), float(eyes[1][0]), float(eyes[0][1]), float(eyes[0][2]),
                   math.radians(view_a.elevation_deg), math.radians(view_c.elevation_deg), *size, pitch_mm,
                   max_height_mm)
    if not (pair.a < 0.0 < size[0] < pair.c and pair.H > max_height_mm and 0.0 <= pair.y_e <= size[1]):
        return None
    corners = np.array([[x, y, z] for x in (0.0, size[0]) for y in (0.0, size[1]) for z in (0.0, max_height_mm)])
    for view, f, eye in zip((view_a, view_c), frames, eyes):
        d = corners - eye
        depth = d @ f.forward
        half_width = math.tan(math.radians(view.fov_deg) / 2.0)
        if np.any(depth <= 0.0) or np.any(np.abs(d @ f.right / depth) >= half_width) or \
                np.any(np.abs(d @ f.up / depth) >= half_width * view.height / view.width):
            return None
    return pair


def transposed(view: View) -> View:
    """``view`` in the world with ``x`` and ``y`` swapped (a mirror, which no measure of an image
    sees): azimuth 90 becomes 0 and 270 becomes 180, so that a pair of views along ``y`` is bounded
    as one along ``x`` over the transposed grid."""
    target = None if view.target_mm is None else (view.target_mm[1], view.target_mm[0], view.target_mm[2])
    return replace(view, azimuth_deg=(90.0 - view.azimuth_deg) % 360.0, target_mm=target)


def edge_measure(pair: EyePair, view: str) -> float:
    """An upper bound on the view's image of the grid in the planes of the two outer bands, where
    the slice meets the grid only above ``z_min = H - reach / |eta|``: per plane the measure of
    ``k`` from the near end at ``z_min`` to the far end at ``k_h``, summed from above (it falls
    with ``|eta|``: left sums)."""
    total = 0.0
    for reach in (pair.ly - pair.y_e, pair.y_e):
        if reach <= 0.0:
            continue
        eta = np.linspace(reach / pair.H, reach / (pair.H - pair.k_h), EDGE_PLANES)
        below = reach / eta  # H - z_min
        if view == "a":
            k0, k1 = -pair.a / below, (pair.lx - pair.a) / (pair.H - pair.k_h)
        else:
            k0, k1 = (pair.c - pair.lx) / below, pair.c / (pair.H - pair.k_h)
        total += float(np.sum(np.maximum(pair.measure(view, k0, k1), 0.0)[:-1]) * (eta[1] - eta[0]))
    return total


def central_measure(pair: EyePair, view: str, far) -> np.ndarray:
    """An upper bound on the view's object pixels per unit ``eta`` in a central plane whose
    envelope stands ``Z0 + far`` at the view's far end (``x = lx`` for A, 0 for C): ``k`` from the
    base's near corner to that shadow line."""
    if view == "a":
        return pair.measure("a", (1.0 - pair.lam_s) * pair.z0, (1.0 + pair.lam_e) * (pair.z0 + far))
    return pair.measure("c", (1.0 - pair.lam_e) * pair.z0, (1.0 + pair.lam_s) * (pair.z0 + far))


@dataclass(frozen=True)
class PlaneTables:
    """The costs of the plane's pieces at one weight, in ``z_cells`` cells of height ``[lo[s],
    hi[s]]`` (of ``Z``) and ``n + 1`` column edges: ``peaks[i, s]`` the summed cost of columns
    before edge ``i`` at cell ``s`` (a run ``[i, e)`` costs ``peaks[e] - peaks[i]``), ``gaps[e, s, b,
    t]`` from a peak ending at edge ``e`` (cell ``s``) to one starting at edge ``b`` (cell ``t``),
    ``starts[r, b, t]`` from the row's start at cell ``r`` to the first peak, ``ends[e, s, r]``
    from the last peak to the row's end at cell ``r``."""

    lo: np.ndarray
    hi: np.ndarray
    peaks: np.ndarray
    gaps: np.ndarray
    starts: np.ndarray
    ends: np.ndarray


def _least_over(pair: EyePair, psi, x_cells: int):
    """A function ``least(x1, x2)``: a lower bound on ``psi`` over ``X`` in ``[x1, x2]`` at every
    height (at the tallest, where the densities are least), from ``x_cells`` cells rounded outwards."""
    x_lo, x_hi = -pair.lam_s * pair.z1, pair.lam_e * pair.z1
    t = np.linspace(x_lo, x_hi, x_cells + 1)
    cell = psi(pair.density("a", t[1:] + pair.z1), pair.density("c", pair.z1 - t[:-1]))
    table = np.full((x_cells + 1, x_cells + 1), np.inf)  # table[i, j]: least of cells i .. j - 1
    for i in range(x_cells):
        table[i, i + 1:] = np.minimum.accumulate(cell[i:])
    step = t[1] - t[0]

    def least(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        i = np.clip(np.floor((x1 - x_lo) / step).astype(int), 0, x_cells - 1)
        j = np.maximum(np.clip(np.ceil((x2 - x_lo) / step).astype(int), 1, x_cells), i + 1)
        return table[i, j]

    return least


def plane_tables(pair: EyePair, mus: np.ndarray, weight: float, z_cells: int, x_cells: int) -> PlaneTables:
    """:class:`PlaneTables` for view A's ``weight`` (C's ``1 - weight``), ``mus`` the colour
    minimum at :data:`vdinv.bounds.RHOS`. Where a gap (or the row's start or end) is longer in
    ``X`` than the envelope's fall and rise allow, the rest is shared and pays the least ``psi``
    over its ``X``; every length takes its least over the cells' corners, every budget its most."""
    def psi(j_a, j_c):
        alpha, beta = weight * j_a, (1.0 - weight) * j_c
        return alpha * np.interp(beta / alpha, RHOS, mus)

    least = _least_over(pair, psi, x_cells)
    n = int(round(pair.lx / pair.pitch))
    xi = (np.arange(n + 1) * pair.pitch - pair.x_m) / pair.D  # column edge i is the line X = xi Z
    edges = np.linspace(pair.z0, pair.z1, z_cells + 1)
    lo, hi = edges[:-1], edges[1:]

    def left(x: np.ndarray, z_lo: np.ndarray, z_hi: np.ndarray) -> np.ndarray:  # the least X of X = x Z
        return np.where(x >= 0.0, x * z_lo, x * z_hi)

    def right(x: np.ndarray, z_lo: np.ndarray, z_hi: np.ndarray) -> np.ndarray:  # the most
        return np.where(x >= 0.0, x * z_hi, x * z_lo)

    # a column's top: p Z / D long, its densities at its largest k
    x1, x2 = left(xi[:-1, None], lo, hi), right(xi[1:, None], lo, hi)
    column = pair.pitch * lo / pair.D * psi(pair.density("a", x2 + hi), pair.density("c", hi - x1))
    peaks = np.vstack([np.zeros((1, z_cells)), np.cumsum(column, axis=0)])
    # gaps[e, s, b, t], (n + 1, z_cells) ** 2: built a block of end edges at a time, so that its
    # temporaries take a block's memory, not the table's (2.2 GB for 256 columns and 64 cells)
    gaps = np.empty((n + 1, z_cells, n + 1, z_cells))
    order = np.arange(n + 1)
    b, t = xi[None, None, :, None], np.arange(z_cells)[None, None, None, :]
    s = np.arange(z_cells)[None, :, None, None]
    for first in range(0, n + 1, GAP_BLOCK):
        block = slice(first, first + GAP_BLOCK)
        e = xi[block, None, None, None]
        extra = np.maximum(left(b, lo[t], hi[t]) - right(e, lo[s], hi[s]) - (hi[s] - pair.z0) - (hi[t] - pair.z0),
                           0.0)
        part = np.where(extra > 0.0, extra * least(left(e, lo[s], hi[s]), right(b, lo[t], hi[t])), 0.0)
        gaps[block] = np.where(order[None, None, :, None] >= order[block, None, None, None], part, np.inf)  # no overlap
    r, b, t = np.arange(z_cells)[:, None, None], xi[None, :, None], np.arange(z_cells)[None, None, :]
    extra = np.maximum(left(b, lo[t], hi[t]) + pair.lam_s * lo[r] - np.maximum(hi[t] - lo[r], 0.0), 0.0)
    starts = np.where(extra > 0.0, extra * least(-pair.lam_s * hi[r], right(b, lo[t], hi[t])), 0.0)
    e, s, r = xi[:, None, None], np.arange(z_cells)[None, :, None], np.arange(z_cells)[None, None, :]
    extra = np.maximum(pair.lam_e * lo[r] - right(e, lo[s], hi[s]) - np.maximum(hi[s] - lo[r], 0.0), 0.0)
    ends = np.where(extra > 0.0, extra * least(left(e, lo[s], hi[s]), pair.lam_e * hi[r]), 0.0)
    return PlaneTables(lo, hi, peaks, gaps, starts, ends)


def plane_minimum(pair: EyePair, tables: PlaneTables, weight: float, bound: float) -> tuple[float, list[int]]:
    """The least of ``(shared tops' psi) - bound (weight N_A + (1 - weight) N_C)`` over every
    envelope of one central plane (at least one peak), and the first column of each peak that gives
    it. States: ``ending[e, s]``, the least cost so far of a peak that ends at edge ``e`` at cell
    ``s``; ``arriving[b, s]``, of reaching a peak that starts at edge ``b`` at cell ``s``."""
    n1, cells = tables.peaks.shape
    image_c = -bound * (1.0 - weight) * central_measure(pair, "c", tables.hi - pair.z0)  # per start cell
    image_a = -bound * weight * central_measure(pair, "a", tables.hi - pair.z0)  # per end cell
    start = (image_c[:, None, None] + tables.starts).min(axis=0)
    ending, arriving = np.full((n1, cells), np.inf), np.full((n1, cells), np.inf)
    run_from = np.zeros((n1, cells), dtype=int)
    came_from = np.full((n1, cells), -1)
    index = np.arange(cells)
    for b in range(n1 - 1):
        through = (ending[:b + 1, :, None] + tables.gaps[:b + 1, :, b, :]).reshape(-1, cells)
        k = through.argmin(axis=0)
        fresh = start[b] <= through[k, index]
        arriving[b] = np.where(fresh, start[b], through[k, index])
        came_from[b] = np.where(fresh, -1, k)
        runs = arriving[:b + 1] + (tables.peaks[b + 1][None, :] - tables.peaks[:b + 1])
        i = runs.argmin(axis=0)
        ending[b + 1], run_from[b + 1] = runs[i, index], i
    total = ending[:, :, None] + tables.ends + image_a[None, None, :]
    e, s, r = np.unravel_index(int(np.argmin(total)), total.shape)
    value, starts_at = float(total[e, s, r]), []
    while True:  # back along the peaks
        i = int(run_from[e, s])
        starts_at.append(i)
        if came_from[i, s] < 0:
            break
        e, s = divmod(int(came_from[i, s]), cells)
    return value, starts_at[::-1]


@dataclass(frozen=True)
class PerspectiveBound:
    """``bound``: least possible ``max(E_A, E_C)`` (CIEDE2000); ``weight``: view A's weight that
    proves it; ``peaks``: the first column of each peak of the binding plane's envelope (fins
    there come closest)."""

    bound: float
    weight: float
    peaks: tuple[int, ...]


def _bound_at(pair: EyePair, mus: np.ndarray, weight: float, cells: tuple[int, int]) -> tuple[float, list[int]]:
    """The largest bound (to :data:`BISECTION_TOL`) that ``weight`` proves, and its plane's peaks."""
    tables = plane_tables(pair, mus, weight, *cells)
    edges = weight * edge_measure(pair, "a") + (1.0 - weight) * edge_measure(pair, "c")

    def margin(bound: float) -> float:  # falls with the bound; the bound holds where it is >= 0
        return pair.band * plane_minimum(pair, tables, weight, bound)[0] - bound * edges

    low, high = 0.0, 10.0
    while margin(high) >= 0.0:
        high *= 2.0
    while high - low > BISECTION_TOL:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if margin(mid) >= 0.0 else (low, mid)
    return low, plane_minimum(pair, tables, weight, low)[1]


SEARCH_STEPS = len(WEIGHTS) + len(REFINE)  # weights tried by perspective_opposite_bound (for a progress bar)


def perspective_opposite_bound(pair: EyePair, color_a: np.ndarray, color_c: np.ndarray, *,
                               cells: tuple[int, int] = (Z_CELLS, X_CELLS), coarse: tuple[int, int] = COARSE,
                               on_weight: Callable[[], None] | None = None) -> PerspectiveBound:
    """The bound (module docstring) for solid targets ``color_a`` and ``color_c`` (linear RGB):
    the best of :data:`WEIGHTS` with ``coarse`` cells, then the weights :data:`REFINE` away from it
    with ``cells`` (any weight proves its bound: the search only makes it tighter). ``on_weight``
    is called after each of the :data:`SEARCH_STEPS` weights."""
    mus = np.maximum(_colour_minima(tuple(map(float, color_a)), tuple(map(float, color_c)))[0] - COLOUR_MARGIN, 0.0)
    tick = on_weight or (lambda: None)

    def coarse_bound(weight: float) -> float:
        value = _bound_at(pair, mus, float(weight), coarse)[0]
        tick()
        return value

    first = max(WEIGHTS, key=coarse_bound)
    best = PerspectiveBound(0.0, 0.5, ())
    for weight in first + REFINE:
        if 0.0 < weight < 1.0:
            value, peaks = _bound_at(pair, mus, float(weight), cells)
            if value > best.bound:
                best = PerspectiveBound(value, float(weight), tuple(peaks))
        tick()
    return best
