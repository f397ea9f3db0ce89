"""Lateral bleed: light that spreads sideways in the printed resin, modelled as a blur of
per-triangle colours (linear RGB) over the print's surface with a Gaussian of standard deviation
``sigma_mm`` of the Euclidean distance between triangle centres (mm), cut at 3 sigma and weighted
by the triangles' areas (mm^2). Every colour is replaced by the area-weighted Gaussian mean of its
neighbours' colours, so the blur is linear, keeps a uniform colour and its gradients go through
its transpose.

Two ways of applying it, one the other's reference:

- :func:`bleed_matrix`, exact: the row-stochastic sparse matrix of every pair of centres within
  the cut. Its entries grow with the square of the triangles' density, so it is refused beyond
  :data:`MAX_BLEED_PAIRS` pairs (0.125 mm bars under a 0.3 mm bleed: 2.4e8 pairs, about 24 GB).
- :func:`bleed_grid`, a normalised convolution: the area-weighted colours are splatted onto a
  voxel grid of spacing :data:`GRID_SPACING` sigma (trilinear weights), blurred there with a
  separable Gaussian and read back with the same weights, then divided by the blurred areas read
  back the same way. Splatting and reading back each widen the kernel by a tent of variance
  ``h^2 / 6`` per axis (spacing ``h``), so the grid blurs with ``sqrt(sigma^2 - h^2 / 3)`` and the
  whole keeps the exact blur's variance. Its memory grows with the print's volume, not with the
  triangles' density; it is within 0.012 of the exact blur on colours in [0, 1] (measured on 20,000
  centres of a corrugated surface, ``tests/test_bleed.py``).

:func:`bleed_operator` takes the exact matrix where it fits and the grid otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from vdinv.errors import InputError

CUT_SIGMAS = 3.0  # the blur's reach, in standard deviations
MAX_BLEED_PAIRS = 2e7  # pairs of triangles the exact matrix may couple (about 2 GB; Figure 1's: 5.6e5)
BLEED_PAIR_SAMPLES = 2000  # triangles whose neighbours estimate the pairs' count
GRID_SPACING = 0.5  # the grid's voxel edge, in standard deviations of the bleed
MAX_BLEED_VOXELS = 5e7  # voxels the grid may hold (about 400 MB a channel; 0.125 mm Figure 1: 2.6e6)
SURFACE_BLEED_REMEDY = ("use a profile with less bleed (ideal has none), a smaller print or the albedo or volume "
                        "tier, which do not bleed")


def bleed_pairs(tree, centroids: np.ndarray, radius_mm: float, rng: np.random.Generator) -> float:
    """About how many pairs of ``centroids`` (F, 3) mm lie within ``radius_mm`` of each other: the
    mean neighbour count of up to :data:`BLEED_PAIR_SAMPLES` of them (``tree``: their
    ``cKDTree``) times F / 2."""
    n = len(centroids)
    sample = centroids[rng.choice(n, min(n, BLEED_PAIR_SAMPLES), replace=False)]
    return n * (float(tree.query_ball_point(sample, radius_mm, return_length=True).mean()) - 1.0) / 2.0


def _pairs_estimate(centroids: np.ndarray, sigma_mm: float):
    """The centres' ``cKDTree`` and about how many pairs the exact matrix would hold."""
    from scipy.spatial import cKDTree

    tree = cKDTree(centroids)
    return tree, bleed_pairs(tree, centroids, CUT_SIGMAS * sigma_mm, np.random.default_rng(0))


def bleed_matrix(centroids: np.ndarray, areas: np.ndarray, sigma_mm: float):
    """The exact bleed (the module docstring) as a row-stochastic sparse matrix (F, F), for
    triangle centres (F, 3) mm and areas (F,) mm^2; the identity for ``sigma_mm = 0``: the
    reference the grid is tested against. A bleed that would couple more than
    :data:`MAX_BLEED_PAIRS` pairs is refused (``InputError`` on ``lateral_bleed_mm``) before the
    memory runs out; :func:`bleed_operator` takes the grid there instead."""
    import scipy.sparse as sp

    n = len(centroids)
    if sigma_mm <= 0.0:
        return sp.identity(n, format="csr")
    tree, estimate = _pairs_estimate(centroids, sigma_mm)
    if estimate > MAX_BLEED_PAIRS:
        raise InputError("lateral_bleed_mm", f"a bleed of {sigma_mm:g} mm (cut at {CUT_SIGMAS * sigma_mm:g} mm) "
                                             f"couples about {estimate:.2e} pairs of the print's triangles ({n}), "
                                             f"over the {MAX_BLEED_PAIRS:.2e} its matrix may hold (about 100 bytes "
                                             f"each): {SURFACE_BLEED_REMEDY}")
    return _exact(tree, centroids, areas, sigma_mm)


def _exact(tree, centroids: np.ndarray, areas: np.ndarray, sigma_mm: float):
    import scipy.sparse as sp

    n = len(centroids)
    pairs = tree.query_pairs(CUT_SIGMAS * sigma_mm, output_type="ndarray")
    rows = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
    dist2 = np.sum((centroids[rows] - centroids[cols]) ** 2, axis=1)
    weights = areas[cols] * np.exp(-0.5 * dist2 / sigma_mm ** 2)
    matrix = sp.csr_matrix((weights, (rows, cols)), shape=(n, n))
    return sp.diags(1.0 / np.asarray(matrix.sum(axis=1)).ravel()) @ matrix


def bleed_grid(centroids: np.ndarray, areas: np.ndarray, sigma_mm: float, *, items: str = "the print's triangles",
               remedy: str = SURFACE_BLEED_REMEDY):
    """The bleed (the module docstring) as a normalised convolution on a voxel grid: a
    ``scipy.sparse.linalg.LinearOperator`` (F, F) for triangle centres (F, 3) mm and areas (F,)
    mm^2 (``sigma_mm > 0``), applied to colours (F,) or (F, C) and, through ``.T``, to their
    gradients. A print whose grid would hold more than :data:`MAX_BLEED_VOXELS` voxels is refused
    (``InputError`` on ``lateral_bleed_mm``, naming ``items`` and ``remedy``)."""
    import scipy.sparse as sp
    from scipy.ndimage import gaussian_filter
    from scipy.sparse.linalg import LinearOperator

    n = len(centroids)
    areas = np.asarray(areas, np.float64)
    spacing = GRID_SPACING * sigma_mm
    reach = CUT_SIGMAS * sigma_mm
    low = centroids.min(axis=0) - reach - spacing
    shape = tuple(int(k) for k in np.ceil((np.ptp(centroids, axis=0) + 2.0 * reach) / spacing) + 3)
    voxels = math.prod(shape)
    if voxels > MAX_BLEED_VOXELS:
        raise InputError("lateral_bleed_mm", f"a bleed of {sigma_mm:g} mm over {items} ({n}) needs a grid of "
                                             f"{voxels:.2e} voxels of {spacing:g} mm, over the "
                                             f"{MAX_BLEED_VOXELS:.2e} it may hold: {remedy}")
    position = (centroids - low) / spacing
    corner = np.floor(position).astype(np.int64)
    frac = position - corner
    offsets = np.array([[(c >> axis) & 1 for axis in range(3)] for c in range(8)])  # the cell's 8 corners
    weights = np.prod(np.where(offsets[None] == 1, frac[:, None], 1.0 - frac[:, None]), axis=-1)  # (F, 8)
    columns = np.ravel_multi_index(tuple(np.moveaxis(corner[:, None] + offsets[None], -1, 0)), shape)
    read = sp.csr_matrix((weights.ravel(), (np.repeat(np.arange(n), 8), columns.ravel())), shape=(n, voxels))
    splat = read.T.tocsr()
    width = math.sqrt(sigma_mm ** 2 - spacing ** 2 / 3.0) / spacing  # the grid's blur, in voxels

    def blur(values: np.ndarray) -> np.ndarray:
        """Splat (F,), blur, read back (F,)."""
        field = gaussian_filter((splat @ values).reshape(shape), width, mode="constant", truncate=reach / (width * spacing))
        return read @ field.ravel()

    norm = blur(areas)

    def forward(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64).reshape(n, -1)
        return np.stack([blur(areas * x[:, k]) for k in range(x.shape[1])], axis=1) / norm[:, None]

    def adjoint(y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, np.float64).reshape(n, -1) / norm[:, None]
        return areas[:, None] * np.stack([blur(y[:, k]) for k in range(y.shape[1])], axis=1)

    return LinearOperator((n, n), matvec=forward, rmatvec=adjoint, matmat=forward, rmatmat=adjoint, dtype=np.float64)


def bleed_operator(centroids: np.ndarray, areas: np.ndarray, sigma_mm: float, *, items: str = "the print's triangles",
                   remedy: str = SURFACE_BLEED_REMEDY):
    """The bleed of triangle centres (F, 3) mm and areas (F,) mm^2 as a linear operator (F, F)
    (``@`` and ``.T``): the exact sparse matrix (:func:`bleed_matrix`) where it holds at most
    :data:`MAX_BLEED_PAIRS` pairs, else the voxel grid (:func:`bleed_grid`); the identity for
    ``sigma_mm = 0``."""
    import scipy.sparse as sp

    if sigma_mm <= 0.0:
        return sp.identity(len(centroids), format="csr")
    tree, estimate = _pairs_estimate(centroids, sigma_mm)
    if estimate > MAX_BLEED_PAIRS:
        return bleed_grid(centroids, areas, sigma_mm, items=items, remedy=remedy)
    return _exact(tree, centroids, areas, sigma_mm)


def bleed_among(centroids: np.ndarray, areas: np.ndarray, sigma_mm: float, among: np.ndarray, *,
                items: str = "the print's triangles", remedy: str = SURFACE_BLEED_REMEDY):
    """The bleed (:func:`bleed_operator`) among the points where ``among`` (N,) is true, centres
    (N, 3) mm and areas (N,) mm^2; the others keep their colour. A sparse matrix (N, N) where the
    bleed is, else a ``LinearOperator``: either takes ``@`` and ``.T``."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import aslinearoperator

    n, seen = len(among), np.flatnonzero(among)
    pick = sp.csr_matrix((np.ones(seen.size), (np.arange(seen.size), seen)), shape=(seen.size, n))
    keep = sp.diags((~np.asarray(among, bool)).astype(np.float64))
    inner = bleed_operator(centroids[seen], areas[seen], sigma_mm, items=items, remedy=remedy)
    if sp.issparse(inner):
        return (pick.T @ inner @ pick + keep).tocsr()
    return aslinearoperator(pick.T) @ aslinearoperator(inner) @ aslinearoperator(pick) + aslinearoperator(keep)
