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
  it reflects the bar's top colour (:func:`scattering_albedo`); the base plate scatters with the
  base colour. Rendered by ``volpath`` with unbounded depth. Wall colours of per-face designs are
  not represented in this tier (each column takes its top colour).

These functions build plain dictionaries for ``mitsuba.load_dict``; nothing here imports Mitsuba.
"""

from __future__ import annotations

import math

import numpy as np

TIERS = ("albedo", "surface", "volume")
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


def column_albedo(top_colors: np.ndarray, base_color: np.ndarray, max_height_mm: float,
                  base_thickness_mm: float) -> tuple[np.ndarray, float]:
    """The volume tier's albedo grid (nz, ny, nx, 3) and its layer thickness (mm): the first layer
    is the base plate ``[-t, 0]``, the others each bar's column, up to ``max_height_mm``."""
    ny, nx = top_colors.shape[:2]
    layers = 1 + max(1, math.ceil(max_height_mm / base_thickness_mm - 1e-9))
    grid = np.empty((layers, ny, nx, 3))
    grid[0] = scattering_albedo(np.asarray(base_color))
    grid[1:] = scattering_albedo(top_colors)[None]
    return grid, base_thickness_mm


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
