"""A printer's colour gamut: the convex mixes of its palette (linear RGB), and mapping colours into it.

Mixing is modelled as linear in reflectance (a halftone of primaries), so the gamut is the convex
hull of the palette in linear RGB. Two mappings:

- :func:`nearest_printable`: the nearest mix in linear RGB (non-negative least squares);
- :func:`gamut_map`: hue-preserving minimum-CIEDE2000 clipping in CIELAB: colours inside the gamut
  are kept, others go to the mix with the smallest CIEDE2000 among those within
  :data:`HUE_TOLERANCE_DEG` of their hue (any hue for near-greys or when none is that close).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from vdinv.colorimetry import linear_rgb_to_lab

HUE_TOLERANCE_DEG = 10.0
CHROMA_FOR_HUE = 5.0  # below this CIELAB chroma a colour has no hue worth preserving
IN_GAMUT = 1e-4  # linear-RGB distance under which a colour counts as printable
MAX_SAMPLES = 60_000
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


def gamut_samples(primaries: np.ndarray) -> np.ndarray:
    """Mixes (n, 3) of ``primaries`` on a regular simplex lattice, as fine as :data:`MAX_SAMPLES`
    allows (weights in steps of ``1 / m``)."""
    k = len(primaries)
    m = 1
    while math.comb(m + 1 + k - 1, k - 1) <= MAX_SAMPLES and m < 64:
        m += 1
    weights = np.array([c for c in itertools.product(range(m + 1), repeat=k - 1) if sum(c) <= m], dtype=np.float64)
    weights = np.concatenate([weights, m - weights.sum(axis=1, keepdims=True)], axis=1) / m
    return weights @ primaries


def _hue(lab: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(lab[..., 2], lab[..., 1]))


def gamut_map(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """``colors`` (..., 3) linear RGB mapped into the gamut of ``primaries`` (k, 3) (see the module
    docstring); printable colours are returned unchanged."""
    import colour
    from scipy.spatial import cKDTree

    unique, inverse = np.unique(np.asarray(colors, dtype=np.float64).reshape(-1, 3), axis=0, return_inverse=True)
    inside = np.linalg.norm(nearest_printable(unique, primaries) - unique, axis=1) < IN_GAMUT
    out = unique.copy()
    todo = np.flatnonzero(~inside)
    if not todo.size:
        return out[inverse.ravel()].reshape(np.shape(colors))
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
    return out[inverse.ravel()].reshape(np.shape(colors))
