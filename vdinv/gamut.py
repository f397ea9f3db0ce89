"""A printer's colour gamut: the convex mixes of its palette (linear RGB), and mapping colours into it.

Mixing is modelled as linear in reflectance (a halftone of primaries), so the gamut is the convex
hull of the palette in linear RGB. Two mappings and a distance:

- :func:`nearest_printable`: the nearest mix in linear RGB (non-negative least squares);
- :func:`gamut_map`: hue-preserving minimum-CIEDE2000 clipping in CIELAB: colours inside the gamut
  are kept, others go to the mix with the smallest CIEDE2000 among those within
  :data:`HUE_TOLERANCE_DEG` of their hue (any hue for near-greys or when none is that close);
- :func:`distance_to_gamut`: the CIEDE2000 to the nearest printable colour, whatever its hue.

The last two search the mixes of :func:`gamut_samples` (weights in steps of ``1 / m``).
``gamut_map`` takes the least CIEDE2000 among every sample within the hue window;
``distance_to_gamut`` (and ``gamut_map`` where no hue is kept) searches coarse to fine over every
hue, since CIEDE2000 discounts chroma and its nearest mix can lie far from the nearest in CIELAB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from vdinv.colorimetry import linear_rgb_to_lab
from vdinv.losses import ciede2000

HUE_TOLERANCE_DEG = 10.0
CHROMA_FOR_HUE = 5.0  # below this CIELAB chroma a colour has no hue worth preserving
IN_GAMUT = 1e-4  # linear-RGB distance under which a colour counts as printable
MAX_SAMPLES = 60_000  # mixes of the lattice that colours are mapped to
COARSE_SAMPLES = 1_000  # mixes of the coarse lattice of distance_to_gamut's first pass
DESCENT_ROUNDS = 20  # its moves on the fine lattice at most
STARTS = 8  # the coarse lattice's best mixes it descends from
QUERY_BLOCK = 2048  # colours searched at once (a block's coarse distances take 16 MB)
CANDIDATES = 64


def nearest_weights(colors: np.ndarray, primaries: np.ndarray, *, weight: float = 1e4) -> np.ndarray:
    """Convex weights (..., k) over ``primaries`` (k, 3) of the nearest mix to each colour (..., 3),
    linear RGB, by non-negative least squares with the sum-to-one constraint as a heavily weighted
    extra equation (its residual is below 1e-4 of a colour unit)."""
    from scipy.optimize import nnls

    a = np.vstack([primaries.T, np.full((1, len(primaries)), np.sqrt(weight))])
    unique, inverse = np.unique(np.reshape(colors, (-1, 3)), axis=0, return_inverse=True)
    weights = np.array([nnls(a, np.concatenate([c, [np.sqrt(weight)]]))[0] for c in unique])
    return weights[inverse.ravel()].reshape(np.shape(colors)[:-1] + (len(primaries),))


def nearest_printable(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """The nearest convex mix of ``primaries`` (k, 3) to each colour (..., 3), linear RGB
    (:func:`nearest_weights`)."""
    return nearest_weights(colors, primaries) @ primaries


def lattice_weights(parts: int, m: int) -> np.ndarray:
    """Every ``(w_1, ..., w_parts)`` of non-negative multiples of ``1 / m`` summing to 1, (n, parts),
    with ``n = C(m + parts - 1, parts - 1)``, in lexicographic order of the first ``parts - 1``; the
    work grows with ``n``, not with ``(m + 1)^(parts - 1)``."""
    counts = np.zeros((1, 0), dtype=np.int64)
    left = np.array([m], dtype=np.int64)  # what each row has yet to give out
    for _ in range(parts - 1):
        choices = left + 1
        row = np.repeat(np.arange(len(left)), choices)
        value = np.arange(choices.sum()) - np.repeat(np.cumsum(choices) - choices, choices)
        counts, left = np.column_stack([counts[row], value]), left[row] - value
    return np.column_stack([counts, left]).astype(np.float64) / m


def _lattice_step(parts: int, budget: int) -> int:
    """The largest ``m`` up to 64 (at least 1) whose lattice of ``parts`` weights has at most
    ``budget`` points."""
    m = 1
    while math.comb(m + 1 + parts - 1, parts - 1) <= budget and m < 64:
        m += 1
    return m


def gamut_samples(primaries: np.ndarray) -> np.ndarray:
    """Mixes (n, 3) of ``primaries`` (k, 3) on a regular simplex lattice, as fine as
    :data:`MAX_SAMPLES` allows (weights in steps of ``1 / m``, ``m`` at most 64, at least 1)."""
    return lattice_weights(len(primaries), _lattice_step(len(primaries), MAX_SAMPLES)) @ primaries


def _hue(lab: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(lab[..., 2], lab[..., 1]))


def _outside(colors: np.ndarray, primaries: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct colours (u, 3) of ``colors`` (..., 3), which of them each colour is, and the
    indices of those outside the gamut (more than :data:`IN_GAMUT` from their nearest mix)."""
    unique, inverse = np.unique(np.asarray(colors, dtype=np.float64).reshape(-1, 3), axis=0, return_inverse=True)
    inside = np.linalg.norm(nearest_printable(unique, primaries) - unique, axis=1) < IN_GAMUT
    return unique, inverse.ravel(), np.flatnonzero(~inside)


def gamut_map(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """``colors`` (..., 3) linear RGB mapped into the gamut of ``primaries`` (k, 3) (see the module
    docstring); printable colours are returned unchanged. A colour of chroma at least
    :data:`CHROMA_FOR_HUE` goes to the mix of least CIEDE2000 among every sample of
    :func:`gamut_samples` within :data:`HUE_TOLERANCE_DEG` of its hue; a near-grey, or a colour
    with no sample that close in hue, to the mix of least CIEDE2000 of any hue (the search of
    :func:`distance_to_gamut`)."""
    unique, inverse, todo = _outside(colors, primaries)
    out = unique.copy()
    if not todo.size:
        return out[inverse].reshape(np.shape(colors))
    lattices = _lattices(primaries)
    lab_t = linear_rgb_to_lab(unique[todo])
    # the samples sorted by hue, repeated a turn below and above, so that a hue window is one slice
    hue_s = _hue(lattices.fine_lab)
    order = np.argsort(hue_s)
    hues = np.concatenate([hue_s[order] + turn for turn in (-360.0, 0.0, 360.0)])
    ring = np.tile(order, 3)
    hue_t = _hue(lab_t)
    lo = np.searchsorted(hues, hue_t - HUE_TOLERANCE_DEG)
    hi = np.searchsorted(hues, hue_t + HUE_TOLERANCE_DEG)
    in_window = (np.hypot(lab_t[:, 1], lab_t[:, 2]) >= CHROMA_FOR_HUE) & (hi > lo)
    out[todo[in_window]] = lattices.fine_rgb[_least_in_windows(lab_t[in_window], lattices.fine_lab, ring,
                                                               lo[in_window], hi[in_window])]
    out[todo[~in_window]] = _nearest_any_hue(lab_t[~in_window], lattices)[1]
    return out[inverse].reshape(np.shape(colors))


@nb.njit(parallel=True, cache=True)
def _least_in_windows(refs: np.ndarray, labs: np.ndarray, ring: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray) -> np.ndarray:
    """For each CIELAB reference ``refs[j]`` (t, 3), the index into ``labs`` (n, 3) of the colour of
    least CIEDE2000 among ``labs[ring[lo[j]:hi[j]]]`` (every window non-empty)."""
    best = np.empty(refs.shape[0], np.int64)
    for j in nb.prange(refs.shape[0]):
        least, arg = np.inf, ring[lo[j]]
        for q in range(lo[j], hi[j]):
            i = ring[q]
            d = ciede2000(refs[j, 0], refs[j, 1], refs[j, 2], labs[i, 0], labs[i, 1], labs[i, 2])
            if d < least:
                least, arg = d, i
        best[j] = arg
    return best


@nb.njit(parallel=True, cache=True)
def _delta_e_to(refs: np.ndarray, labs: np.ndarray, among: np.ndarray) -> np.ndarray:
    """CIEDE2000 (t, c) from each CIELAB reference ``refs[j]`` (t, 3) to the colours
    ``labs[among[j]]`` (``labs`` (n, 3), ``among`` (t, c) indices)."""
    out = np.empty(among.shape)
    for j in nb.prange(refs.shape[0]):
        for c in range(among.shape[1]):
            i = among[j, c]
            out[j, c] = ciede2000(refs[j, 0], refs[j, 1], refs[j, 2], labs[i, 0], labs[i, 1], labs[i, 2])
    return out


@dataclass(frozen=True)
class _Lattices:
    """The mixes that the searches take, linear RGB and CIELAB: the fine lattice of
    :func:`gamut_samples` (with a k-d tree of its CIELAB colours) and a coarse one of at most
    :data:`COARSE_SAMPLES` mixes, whose step divides the fine one's (its mixes are among the
    fine ones)."""

    coarse_rgb: np.ndarray
    coarse_lab: np.ndarray
    fine_rgb: np.ndarray
    fine_lab: np.ndarray
    tree: object


def _lattices(primaries: np.ndarray) -> _Lattices:
    from scipy.spatial import cKDTree

    k = len(primaries)
    fine_m = _lattice_step(k, MAX_SAMPLES)  # gamut_samples' step
    coarse_m = max(d for d in range(1, fine_m + 1)
                   if fine_m % d == 0 and math.comb(d + k - 1, k - 1) <= COARSE_SAMPLES)
    coarse = lattice_weights(k, coarse_m) @ primaries
    fine = gamut_samples(primaries)
    fine_lab = linear_rgb_to_lab(fine)
    return _Lattices(coarse, linear_rgb_to_lab(coarse), fine, fine_lab, cKDTree(fine_lab))


def _nearest_any_hue(refs: np.ndarray, lattices: _Lattices) -> tuple[np.ndarray, np.ndarray]:
    """The least CIEDE2000 (t,) from each CIELAB reference of ``refs`` (t, 3) to a mix of any hue,
    and that mix (t, 3, linear RGB). Coarse to fine: every mix of the coarse lattice; then from
    each of its :data:`STARTS` best, up to :data:`DESCENT_ROUNDS` moves to the best of the
    :data:`CANDIDATES` mixes of the fine lattice nearest in CIELAB to the best so far."""
    least, best = np.empty(len(refs)), np.empty((len(refs), 3))
    if not len(refs):
        return least, best
    coarse, fine, tree = lattices.coarse_lab, lattices.fine_lab, lattices.tree
    starts = min(STARTS, len(coarse))
    for block in np.array_split(np.arange(len(refs)), -(-len(refs) // QUERY_BLOCK)):
        ref = refs[block]
        de = _delta_e_to(ref, coarse, np.broadcast_to(np.arange(len(coarse)), (len(ref), len(coarse))))
        low, mix = de.min(axis=1), lattices.coarse_rgb[de.argmin(axis=1)]
        for start in np.argpartition(de, starts - 1, axis=1)[:, :starts].T:
            centre, active = coarse[start], np.arange(len(ref))
            for _ in range(DESCENT_ROUNDS):  # move to the best of the fine mixes around the best so far
                near = tree.query(centre, k=min(CANDIDATES, len(fine)), workers=-1)[1].reshape(len(active), -1)
                d = _delta_e_to(ref[active], fine, near)
                nearest = np.argmin(d, axis=1)
                arg, d_min = near[np.arange(len(active)), nearest], d[np.arange(len(active)), nearest]
                better = d_min < low[active]
                low[active[better]] = d_min[better]
                mix[active[better]] = lattices.fine_rgb[arg[better]]
                moved = fine[arg]
                going = np.any(moved != centre, axis=1)
                centre, active = moved[going], active[going]
                if not active.size:
                    break
        least[block], best[block] = low, mix
    return least, best


def distance_to_gamut(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """CIEDE2000 (...) from each of ``colors`` (..., 3, linear RGB, the reference) to the nearest
    printable mix of ``primaries`` (k, 3), of any hue (the search of :func:`_nearest_any_hue`); 0
    for printable colours."""
    unique, inverse, todo = _outside(colors, primaries)
    out = np.zeros(len(unique))
    if todo.size:
        out[todo] = _nearest_any_hue(linear_rgb_to_lab(unique[todo]), _lattices(primaries))[0]
    return out[inverse].reshape(np.shape(colors)[:-1])
