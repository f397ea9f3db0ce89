"""A printer's colour gamut: the convex mixes of its palette (linear RGB), and mapping colours into it.

Mixing is modelled as linear in reflectance (a halftone of primaries), so the gamut is the convex
hull of the palette in linear RGB. Two mappings:

- :func:`nearest_printable`: the nearest mix in linear RGB (non-negative least squares);
- :func:`gamut_map`: hue-preserving minimum-CIEDE2000 clipping in CIELAB: colours inside the gamut
  are kept, others go to the mix with the smallest CIEDE2000 among those within
  :data:`HUE_TOLERANCE_DEG` of their hue (any hue for near-greys or when none is that close);
- :func:`distance_to_gamut`: the CIEDE2000 to the nearest printable colour, whatever its hue.

Both search the mixes of :func:`gamut_samples` (weights in steps of ``1 / m``). ``gamut_map`` takes
the least CIEDE2000 among the :data:`CANDIDATES` samples nearest in CIELAB within the hue window
(within about 0.1 of the window's least on average, measured against every sample);
``distance_to_gamut`` searches coarse to fine over every hue, since CIEDE2000 discounts chroma and
its nearest mix can lie far from the nearest in CIELAB.
"""

from __future__ import annotations

import math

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
    docstring); printable colours are returned unchanged."""
    import colour
    from scipy.spatial import cKDTree

    unique, inverse, todo = _outside(colors, primaries)
    out = unique.copy()
    if not todo.size:
        return out[inverse].reshape(np.shape(colors))
    samples = gamut_samples(primaries)
    lab_s = linear_rgb_to_lab(samples)
    lab_t = linear_rgb_to_lab(unique[todo])
    # samples sorted by hue, repeated a turn below and above, so a hue window is one slice
    order = np.argsort(_hue(lab_s))
    hues = np.concatenate([_hue(lab_s)[order] + turn for turn in (-360.0, 0.0, 360.0)])
    ring = np.tile(order, 3)
    tree = cKDTree(lab_s)
    for j, (lab, hue, chroma) in enumerate(zip(lab_t, _hue(lab_t), np.hypot(lab_t[:, 1], lab_t[:, 2]))):
        lo, hi = np.searchsorted(hues, [hue - HUE_TOLERANCE_DEG, hue + HUE_TOLERANCE_DEG])
        window = ring[lo:hi]
        if chroma >= CHROMA_FOR_HUE and window.size:
            near = np.linalg.norm(lab_s[window] - lab, axis=1)
            cand = window[np.argsort(near)[:CANDIDATES]]
        else:
            cand = np.atleast_1d(tree.query(lab, k=min(CANDIDATES, len(samples)))[1])
        de = colour.delta_E(np.broadcast_to(lab, (len(cand), 3)), lab_s[cand], method="CIE 2000")
        out[todo[j]] = samples[cand[np.argmin(de)]]
    return out[inverse].reshape(np.shape(colors))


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


def distance_to_gamut(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """CIEDE2000 (...) from each of ``colors`` (..., 3, linear RGB, the reference) to the nearest
    printable mix of ``primaries`` (k, 3), of any hue; 0 for printable colours.

    Coarse to fine: every mix of a lattice of at most :data:`COARSE_SAMPLES` (weights in steps of
    a divisor of :func:`gamut_samples`' step); then from each of its :data:`STARTS` best, up to
    :data:`DESCENT_ROUNDS` moves to the best of the :data:`CANDIDATES` mixes of the fine lattice
    nearest in CIELAB to the best so far."""
    from scipy.spatial import cKDTree

    unique, inverse, todo = _outside(colors, primaries)
    out = np.zeros(len(unique))
    if not todo.size:
        return out[inverse].reshape(np.shape(colors)[:-1])
    k = len(primaries)
    fine_m = _lattice_step(k, MAX_SAMPLES)  # gamut_samples' step: the coarse lattice's points are among its
    coarse_m = max(d for d in range(1, fine_m + 1)
                   if fine_m % d == 0 and math.comb(d + k - 1, k - 1) <= COARSE_SAMPLES)
    coarse = linear_rgb_to_lab(lattice_weights(k, coarse_m) @ primaries)
    fine = linear_rgb_to_lab(gamut_samples(primaries))
    tree = cKDTree(fine)
    starts = min(STARTS, len(coarse))
    for block in np.array_split(todo, -(-todo.size // QUERY_BLOCK)):
        refs = linear_rgb_to_lab(unique[block])
        de = _delta_e_to(refs, coarse, np.broadcast_to(np.arange(len(coarse)), (len(refs), len(coarse))))
        least = de.min(axis=1)
        for start in np.argpartition(de, starts - 1, axis=1)[:, :starts].T:
            centre, active = coarse[start], np.arange(len(refs))
            for _ in range(DESCENT_ROUNDS):  # move to the best of the fine mixes around the best so far
                near = tree.query(centre, k=min(CANDIDATES, len(fine)))[1].reshape(len(active), -1)
                d = _delta_e_to(refs[active], fine, near)
                least[active] = np.minimum(least[active], d.min(axis=1))
                moved = fine[near[np.arange(len(active)), np.argmin(d, axis=1)]]
                going = np.any(moved != centre, axis=1)
                centre, active = moved[going], active[going]
                if not active.size:
                    break
        out[block] = least
    return out[inverse].reshape(np.shape(colors)[:-1])
