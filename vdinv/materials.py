"""The printer material model of the physically based renderer, in tiers selected by name.

Every tier reads the design's colours from the mesh attribute ``face_color`` (linear RGB, one per
triangle) and takes its other parameters from the printer profile (:mod:`vdinv.printers`):

- ``albedo``: a diffuse surface whose first-hit albedo is the face colour, rendered as that albedo
  (an AOV): what the analytic model computes, for exactness checks.
- ``surface``: glossy resin: Mitsuba's ``principled`` BSDF with the face colour as base colour,
  ``eta`` = the profile's ``surface.ior`` (Fresnel) and roughness ``sqrt(surface.roughness)``
  (``principled`` squares its roughness into the GGX alpha; the profile stores alpha). Light that
  spreads sideways in the resin is modelled as a blur of the colours over the surface with a
  Gaussian of standard deviation ``lateral_bleed_mm`` (:func:`bleed_matrix`). A profile with
  ``ior = 1`` has no interface: plain ``diffuse``.
- ``volume``: resin with subsurface scattering: a (rough) dielectric boundary of the same ior and
  roughness around a homogeneous medium (``sigma_t = 1 / mean_free_path_mm``, scene units mm)
  whose single-scattering albedo varies per bar column (a ``gridvolume``) so that a thick slab of
  it reflects the colour a full-colour printer deposits there (:func:`shell_colors`: each exposed
  face's colour in a shell ``color_shell_mm`` deep, the base colour inside) through
  :func:`scattering_albedo`. Rendered by ``volpath`` with unbounded depth.

These functions build plain dictionaries for ``mitsuba.load_dict``; nothing here imports Mitsuba.
"""

from __future__ import annotations

import math

import numpy as np

TIERS = ("albedo", "surface", "volume")
DIFFERENTIABLE_TIER = "surface"  # the tier fine-tuning differentiates, and checks before and after
FACE_COLOR = {"type": "mesh_attribute", "name": "face_color"}
SURFACE_DEPTH = 8  # path length of the surface tier: glossy inter-reflections between bars
MAX_REFLECTANCE = 0.995  # keeps the volume tier's albedo below 1, so every path ends


def surface_bsdf(tier: str, roughness_alpha: float, ior: float) -> dict:
    """The BSDF of the design's surface for ``tier`` (a GGX ``roughness_alpha`` and ``ior`` from
    the profile)."""
    if tier == "albedo" or (tier == "surface" and ior == 1.0):
        return {"type": "diffuse", "reflectance": FACE_COLOR}
    if tier == "surface":
        return {"type": "principled", "base_color": FACE_COLOR, "roughness": math.sqrt(roughness_alpha),
                "eta": ior, "metallic": 0.0}
    if ior == 1.0:
        return {"type": "null"}
    if roughness_alpha == 0.0:
        return {"type": "dielectric", "int_ior": ior, "ext_ior": 1.0}
    return {"type": "roughdielectric", "distribution": "ggx", "alpha": roughness_alpha, "int_ior": ior,
            "ext_ior": 1.0}


def integrator(tier: str) -> dict:
    """The integrator for ``tier``; every one returns an alpha channel (coverage), and the
    environment is hidden from camera rays so the scene's background can be put behind."""
    if tier == "albedo":
        # the inner one-bounce path tracer only supplies alpha (hidden emitters: RGB is 0)
        return {"type": "aov", "aovs": "albedo:albedo",
                "inner": {"type": "path", "max_depth": 1, "hide_emitters": True}}
    if tier == "surface":
        return {"type": "path", "max_depth": SURFACE_DEPTH, "hide_emitters": True}
    return {"type": "volpath", "max_depth": -1, "hide_emitters": True}


def scattering_albedo(reflectance: np.ndarray) -> np.ndarray:
    """Single-scattering albedo whose semi-infinite, isotropically scattering slab reflects
    ``reflectance`` (linear, in [0, 1]) of diffuse light: the Kubelka-Munk two-flux inversion
    ``1 - ((1 - R) / (1 + R))**2``. The dielectric boundary's internal reflection makes the render
    a little darker; the fidelity check measures by how much."""
    r = np.clip(reflectance, 0.0, MAX_REFLECTANCE)
    return 1.0 - ((1.0 - r) / (1.0 + r)) ** 2


def shell_voxel_mm(pitch_mm: float, shell_mm: float) -> float:
    """Voxel size (mm) of the volume tier's colour grid: a whole number (2 to 8) per bar pitch, at
    most half the colour shell."""
    return pitch_mm / min(8, max(2, math.ceil(2.0 * pitch_mm / shell_mm)))


def shell_colors(heights: np.ndarray, faces: np.ndarray, pitch_mm: float, base_thickness_mm: float,
                 base_color: np.ndarray, shell_mm: float, voxel_mm: float) -> np.ndarray:
    """The colour (linear RGB) of every voxel of the printed object as a full-colour printer
    deposits it: within ``shell_mm`` of an exposed face, the colour of the nearest one (the plate's
    sides continue the border bars' outer walls, as :mod:`vdinv.mesh` prints them); deeper inside,
    and at the plate's bottom, the base colour.

    ``heights`` (ny, nx) mm; ``faces`` (ny, nx, 5, 3) per face (top, -x, +x, -y, +y). Returns
    (nz, ny s, nx s, 3) for cubic voxels of ``voxel_mm`` (``s = pitch_mm / voxel_mm`` per bar) from
    ``z = -base_thickness_mm`` up to the tallest bar; voxels outside the object take the nearest
    face's colour too (the mesh boundary decides what is inside)."""
    ny, nx = heights.shape
    s = int(round(pitch_mm / voxel_mm))
    nz = max(1, int(math.ceil((heights.max() + base_thickness_mm) / voxel_mm)))
    z = (-base_thickness_mm + (np.arange(nz) + 0.5) * voxel_mm)[:, None, None]
    x = ((np.arange(nx * s) + 0.5) * voxel_mm)[None, None, :]
    y = ((np.arange(ny * s) + 0.5) * voxel_mm)[None, :, None]
    ix, iy = np.arange(nx * s) // s, np.arange(ny * s) // s
    ux, uy = x - ix * pitch_mm, y - iy[:, None] * pitch_mm  # position inside the bar, from its low side
    pad = np.pad(heights, 1, constant_values=-base_thickness_mm)  # outside the grid: the plate's sides are exposed
    h = heights[iy][:, ix][None]
    near = [pad[1:-1, :-2], pad[1:-1, 2:], pad[:-2, 1:-1], pad[2:, 1:-1]]  # -x, +x, -y, +y neighbours
    offsets = [ux, pitch_mm - ux, uy, pitch_mm - uy]
    plate = np.broadcast_to(z + base_thickness_mm, (nz, ny * s, nx * s))  # to the plate's bottom
    dist = [np.broadcast_to(h - z, plate.shape)]
    for nb, off in zip(near, offsets):
        dist.append(np.where(z > nb[iy][:, ix][None], np.broadcast_to(off, plate.shape), np.inf))
    dist.append(plate)
    dist = np.stack(np.broadcast_arrays(*dist), axis=-1).astype(np.float32)
    face = np.argmin(dist, axis=-1)
    palette = np.concatenate([faces[iy][:, ix][None].repeat(1, 0), np.broadcast_to(base_color, (1, ny * s, nx * s, 1, 3))],
                             axis=3)  # (1, NY, NX, 6, 3)
    colour = np.take_along_axis(palette, face[..., None, None], axis=3)[..., 0, :]
    inside = np.take_along_axis(dist, face[..., None], axis=-1)[..., 0] > shell_mm
    return np.where(inside[..., None], np.asarray(base_color), colour)


def bleed_matrix(centroids: np.ndarray, areas: np.ndarray, sigma_mm: float):
    """Row-stochastic sparse matrix (F, F) that blurs per-triangle colours over the surface with a
    Gaussian of standard deviation ``sigma_mm`` (triangle centroids (F, 3) and areas (F,) in mm,
    Euclidean distance between centroids, cut at 3 sigma); the identity for ``sigma_mm = 0``.
    Linear, so gradients through it are its transpose."""
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    n = len(centroids)
    if sigma_mm <= 0.0:
        return sp.identity(n, format="csr")
    pairs = cKDTree(centroids).query_pairs(3.0 * sigma_mm, output_type="ndarray")
    rows = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
    dist2 = np.sum((centroids[rows] - centroids[cols]) ** 2, axis=1)
    weights = areas[cols] * np.exp(-0.5 * dist2 / sigma_mm ** 2)
    matrix = sp.csr_matrix((weights, (rows, cols)), shape=(n, n))
    return sp.diags(1.0 / np.asarray(matrix.sum(axis=1)).ravel()) @ matrix
