"""The printer material model of the physically based renderer, in tiers selected by name.

Every tier reads the design's colours from the mesh attribute ``face_color`` (linear RGB, one per
triangle) and takes its other parameters from the printer profile (:mod:`vdinv.printers`):

- ``albedo``: a diffuse surface whose first-hit albedo is the face colour, rendered as that albedo
  (an AOV): what the analytic model computes, for exactness checks.
- ``surface``: glossy resin: Mitsuba's ``roughplastic`` (linear, ``nonlinear = false``), a
  diffuse body of the face colour under a rough dielectric interface: GGX of the profile's
  ``surface.roughness`` (alpha) and ``surface.ior``. Its diffuse light passes the interface twice
  and is renormalised for the light the interface reflects back inside; the face colours are
  scaled by :func:`vdinv.gloss.body_scale` (1.078 on PolyJet) so that a white body returns all
  the light the interface lets in. It conserves energy: an all-white print renders at the white
  reference's level, inter-reflections included. (Mitsuba's ``principled``, used until session 28,
  adds its specular lobe to a full diffuse one and gains energy: an all-white print rendered at
  1.2 times the reference, some pixels at 48.) Light that spreads sideways in the resin is
  modelled as a blur of the colours over the surface with a Gaussian of standard deviation
  ``lateral_bleed_mm`` (:mod:`vdinv.bleed`). A profile with ``ior = 1`` has no interface: plain
  ``diffuse``.
- ``volume``: resin with subsurface scattering: a (rough) dielectric boundary of the same ior and
  roughness around a homogeneous medium (``sigma_t = 1 / mean_free_path_mm``, scene units mm)
  whose single-scattering albedo varies per bar column (a ``gridvolume``) so that a thick slab of
  it reflects the colour a full-colour printer deposits there (:func:`shell_colors`: each exposed
  face's colour in a shell ``color_shell_mm`` deep, the base colour inside) through the boundary
  (:func:`scattering_albedo`). Rendered by ``volpath`` with unbounded depth, and Russian roulette
  only after :data:`VOLUME_RR_DEPTH` interactions. volpath's roulette keeps a path with probability
  at most 0.95 and divides its weight by that, so in a medium of albedo ``a`` above 0.95 a
  surviving path's weight grows by ``a / 0.95`` per scattering: in a thick print, whose light can
  take very many scatterings to get out, the estimate has infinite variance, and a render is
  darker than its expectation but for rare bright pixels. With the roulette from the 5th
  interaction (volpath's default) a thick slab of body colour 0.8 (albedo 0.998) rendered at 0.674
  at 64 samples per pixel, some pixels at 7 to 29, against 0.767 without any roulette; from the
  1000th it renders at 0.765, and Figure 1's print (bars 0.5 mm wide, which light soon leaves)
  checks the same from the 1000th and from the 10,000th.

These functions build plain dictionaries for ``mitsuba.load_dict``; nothing here imports Mitsuba.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from vdinv.mitsuba_plugins import FACE_COLOR_TEXTURE

TIERS = ("albedo", "surface", "volume")
DIFFERENTIABLE_TIER = "surface"  # the tier fine-tuning differentiates, and checks before and after
FACE_COLOR = {"type": "mesh_attribute", "name": "face_color"}
SURFACE_DEPTH = 32  # path length of the surface tier (segments), its inter-reflections between bars converged:
# the shipped Figure 1 ridges all in white render 5.8% darker at 8 (0.4775 against 0.5069 for the image's mean,
# 64 spp), 0.3% at 16, and the same at 32 and 64; a view costs 15% more than at 8
VOLUME_RR_DEPTH = 1000  # interactions before volpath's Russian roulette: see the module docstring
MAX_REFLECTANCE = 0.995  # keeps the volume tier's albedo below 1, so every path ends
FRESNEL_NODES = 400  # Gauss-Legendre nodes of the boundary's hemispherical averages
H_NODES = 64  # ... of the H-function
H_NEWTON_STEPS = 50  # at most, for the H-function: from H = 1 it takes about 10 to 1e-14, albedos up to 1 - 1e-12
ALBEDO_TABLE = 400  # albedos tabulated for the inversion


def surface_bsdf(tier: str, roughness_alpha: float, ior: float, *, body_scale: float = 1.0,
                 color: dict | None = None) -> dict:
    """The BSDF of the design's surface for ``tier`` (a GGX ``roughness_alpha`` and ``ior`` from
    the profile). ``color``: the albedo's texture, by default the face colours (:data:`FACE_COLOR`,
    or for ``roughplastic`` the :mod:`vdinv.mitsuba_plugins` texture of the same attribute, times
    ``body_scale``: :func:`vdinv.gloss.body_scale`)."""
    if tier == "albedo" or (tier == "surface" and ior == 1.0):
        return {"type": "diffuse", "reflectance": color or FACE_COLOR}
    if tier == "surface":
        return {"type": "roughplastic", "distribution": "ggx", "alpha": roughness_alpha, "int_ior": ior,
                "ext_ior": 1.0, "nonlinear": False,
                "diffuse_reflectance": color or {"type": FACE_COLOR_TEXTURE, "scale": body_scale}}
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
    return {"type": "volpath", "max_depth": -1, "rr_depth": VOLUME_RR_DEPTH, "hide_emitters": True}


def diffuse_fresnel(ior: float) -> tuple[float, float]:
    """The boundary's reflectances of diffuse light (unpolarised Fresnel, averaged over the
    cosine-weighted hemisphere) between air and a medium of index ``ior``: ``r_e`` for light from
    outside, and ``r_i = 1 - (1 - r_e) / ior**2`` for light from inside (total internal reflection
    included). 0.092 and 0.596 for ``ior = 1.5``; 0 and 0 for 1."""
    cos, weights = np.polynomial.legendre.leggauss(FRESNEL_NODES)
    cos, weights = 0.5 * (cos + 1.0), 0.5 * weights  # Gauss-Legendre on [0, 1]
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - (1.0 - cos * cos) / (ior * ior)))
    r_s = (cos - ior * cos_t) / (cos + ior * cos_t)
    r_p = (ior * cos - cos_t) / (ior * cos + cos_t)
    r_e = float(np.sum(weights * 2.0 * cos * 0.5 * (r_s * r_s + r_p * r_p)))
    return r_e, 1.0 - (1.0 - r_e) / (ior * ior)


def chandrasekhar_h(albedo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chandrasekhar's H-function of isotropic scattering with single-scattering ``albedo``: the
    Gauss-Legendre nodes ``mu`` and weights on [0, 1] and ``H(mu)`` (``albedo.shape + mu.shape``),
    solving ``H(mu) (sqrt(1 - a) + (a / 2) int_0^1 mu' H(mu') / (mu + mu') dmu') = 1`` on the
    nodes by Newton's method (a fixed-point iteration slows down without bound as ``a`` nears 1)."""
    mu, weights = np.polynomial.legendre.leggauss(H_NODES)
    mu, weights = 0.5 * (mu + 1.0), 0.5 * weights
    a = np.asarray(albedo, dtype=np.float64).reshape(-1, 1)
    kernel = weights * mu / (mu[:, None] + mu[None, :])  # (nodes, nodes): the integral's weights but for H
    root = np.sqrt(1.0 - a)
    h = np.ones((len(a), len(mu)))
    eye = np.eye(len(mu))
    for _ in range(H_NEWTON_STEPS):
        inner = root + 0.5 * a * (h @ kernel.T)  # (albedos, nodes)
        residual = h * inner - 1.0
        jacobian = inner[:, :, None] * eye + 0.5 * a[:, :, None] * h[:, :, None] * kernel
        h = h - np.linalg.solve(jacobian, residual[..., None])[..., 0]
        if np.abs(residual).max() < 1e-14:
            break
    return mu, weights, h.reshape(np.shape(albedo) + mu.shape)


def half_space_albedo(albedo: np.ndarray) -> np.ndarray:
    """The share of diffuse light (in [0, 1]) that a half-space of an isotropically scattering
    medium of single-scattering ``albedo`` reflects, without a boundary: ``1 - 2 sqrt(1 - a)
    int_0^1 H(mu) mu dmu`` (:func:`chandrasekhar_h`). 0.147 for ``a = 0.5``, 0.795 for 0.99; the
    Kubelka-Munk two-flux value overstates it (0.172, 0.818)."""
    mu, weights, h = chandrasekhar_h(albedo)
    return 1.0 - 2.0 * np.sqrt(1.0 - np.asarray(albedo, dtype=np.float64)) * np.sum(weights * mu * h, axis=-1)


def scattering_albedo(reflectance: np.ndarray, ior: float) -> np.ndarray:
    """The single-scattering albedo (same shape) of the volume tier's medium under a boundary of
    index ``ior``, such that a thick slab of it reflects ``reflectance`` (linear, in [0, 1]) of
    diffuse light as the body colour, on top of what the boundary itself reflects: ``c (1 - r_e)``,
    so that a white print's body takes the light the boundary lets in. Saunderson's correction
    for the boundary (:func:`diffuse_fresnel`: light that enters, ``1 - r_e``, and reaches the
    inside of the boundary after each pass through the medium leaves with ``1 - r_i``) turns that
    into the reflectance of the medium alone, ``A = c / (1 - r_i + r_i c)``, which
    :func:`half_space_albedo` inverts (interpolated on a table dense near albedo 1). Reflectances
    above :data:`MAX_REFLECTANCE` take it, so that every path ends. Against Mitsuba's ``volpath``
    (PolyJet boundary, 45 degrees under a uniform sky, no Russian roulette) the body reflectance
    of albedos 0.5 to 0.9999 comes out 0.013-0.024 darker than this model says."""
    r_e, r_i = diffuse_fresnel(ior)
    c = np.clip(np.asarray(reflectance, dtype=np.float64), 0.0, MAX_REFLECTANCE)
    target = c / (1.0 - r_i + r_i * c)
    albedos, reflected = _albedo_table()
    return np.interp(target, reflected, albedos)


@lru_cache(maxsize=1)
def _albedo_table() -> tuple[np.ndarray, np.ndarray]:
    """Albedos and their :func:`half_space_albedo`, increasing, on ``1 - a`` spaced geometrically
    from 1 down to 1e-12 (so that reflectances near 1 are resolved)."""
    albedos = np.concatenate([[0.0], 1.0 - np.geomspace(1.0, 1e-12, ALBEDO_TABLE)[1:]])
    return albedos, half_space_albedo(albedos)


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
