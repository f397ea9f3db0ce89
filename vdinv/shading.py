"""Diffuse light of a uniform sky on a bar heightfield: what each face's colour looks like once lit.

The physically based check lights the print with a uniform environment and divides every render by
that of a white diffuser under the same light (:mod:`vdinv.mitsuba_render`). In those units a
diffuse face ``f`` of albedo ``rho_f`` (linear RGB) and of radiosity ``B_f`` obeys

    B_f = rho_f (V_f + sum_g F_fg B_g)

where ``V_f`` is the share of its cosine-weighted hemisphere that sees the sky and ``F_fg`` the share
that meets face ``g`` first: an open face of albedo 1 gives ``B = 1``, a green wall in a channel
between a blue wall and a red floor far less. :func:`transport` estimates ``V`` and ``F`` per face
(the mean over the face's exposed area) by tracing rays with the analytic renderer's grid traversal
(:func:`vdinv.heightfield.first_hits`) from a scrambled Sobol set of points and cosine-weighted
directions, the same set on every face. :func:`solve` sums ``B`` over as many reflections as the
surface tier's paths allow (:data:`BOUNCES`), so that it estimates what that tier renders, and keeps
the irradiances that its :meth:`Radiosity.grad` runs back through for the gradient w.r.t. the
albedos. Light that leaves
the footprint reaches the sky, below the plate's top as well (nothing but the environment is there
in the physically based scene). The albedos are first mixed by the printer's lateral bleed, the
surface tier's blur (:func:`vdinv.bleed.bleed_among`) over the exposed faces' centres instead
of the mesh triangles' (a tall wall's centre lies beyond the blur's reach of its top, where the
mesh's upper triangle may not; the check, which has the printed triangles, lights their bled
colours instead: :func:`vdinv.check_stage.analytic_colors`). The rendered colour of a face is
``B_f``: the model is that of the ``surface`` tier without its gloss (which each view adds,
:mod:`vdinv.gloss`), with every face one radiosity (a wall's foot is darker
than its top in the print). ``V``, ``F`` and the bleed depend on the heights; their gradient w.r.t. the
heights is not taken (a design step moves the heights by what the views see, with the light held
at the current heights).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator
from scipy.stats import qmc

from vdinv.bleed import bleed_among
from vdinv.errors import InputError, check_number
from vdinv.heightfield import FACES, face_colors, first_hits
from vdinv.jit_cache import compile_once
from vdinv.materials import SURFACE_DEPTH

SOBOL_SEED = 0  # the scrambling of the rays' Sobol set: fixed, so that the light is a function of the heights
LIT_BLEED_REMEDY = ('design with render.shading = "none", a smaller print or a profile of less bleed (the lit '
                    "model bleeds the albedos as the surface tier does)")
OFFSET_MM = 1e-7  # rays start this far in front of their face, so that they do not meet it again
BOUNCES = SURFACE_DEPTH - 1  # reflections on a path: as many as the surface tier's paths of SURFACE_DEPTH segments


@dataclass(frozen=True, kw_only=True)
class SkyShading:
    """How :func:`transport` samples each face: ``samples`` rays (a power of two, for the Sobol
    set) from points spread over the face; the lateral bleed of the printer, ``bleed_mm``
    (:func:`vdinv.bleed.bleed_among` over the exposed faces' centres, as the surface tier blurs
    the mesh's triangles); and its surface, a GGX ``roughness_alpha`` and ``ior``, whose gloss
    :mod:`vdinv.gloss` adds per view (``ior = 1``: none, plain diffuse faces)."""

    samples: int = 32
    bleed_mm: float = 0.0
    roughness_alpha: float = 0.0
    ior: float = 1.0

    def __post_init__(self) -> None:
        check_number("render.shading_samples", self.samples, 1, 2**16, integer=True)
        if self.samples & (self.samples - 1):
            raise InputError("render.shading_samples", f"{self.samples}: a power of two from 1 to {2**16} is "
                                                       "required (the rays of a face are a Sobol set)")
        check_number("lateral_bleed_mm", self.bleed_mm, 0.0)
        check_number("surface.roughness", self.roughness_alpha, 0.0, 1.0)
        check_number("surface.ior", self.ior, 1.0, 3.0)


@dataclass(frozen=True)
class Transport:
    """Per face (``cell * 5 + face``, :data:`vdinv.heightfield.FACES` order) of a design: ``sky``
    (N,) the share of the hemisphere that sees the sky (1 for a face with no exposed area, which
    nothing sees), ``hits`` (N, N) the shares that meet each other face first, and ``bleed`` (N, N)
    the lateral bleed that mixes the albedos of neighbouring faces (a row-stochastic sparse matrix,
    or a ``LinearOperator`` where the exact matrix would not fit: :func:`vdinv.bleed.bleed_among`)."""

    sky: np.ndarray
    hits: sp.csr_matrix
    bleed: sp.csr_matrix | LinearOperator


def face_geometry(heights: np.ndarray, pitch: float) -> tuple[np.ndarray, ...]:
    """Every face's corner, its two edges (mm) and its outward normal, (N, 3) each, and whether
    any of it is exposed (N,): a wall from the neighbour's height (the plate's top, 0, at the
    grid's border) up to its bar's."""
    ny, nx = heights.shape
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x0, y0 = ix * pitch, iy * pitch
    padded = np.pad(heights, 1)  # the plate's top around the grid
    below = {"-x": padded[1:-1, :-2], "+x": padded[1:-1, 2:], "-y": padded[:-2, 1:-1], "+y": padded[2:, 1:-1]}
    zero, one = np.zeros_like(heights), np.ones_like(heights)
    corners, first, second, normals = [], [], [], []
    for face in FACES:
        if face == "top":
            corners.append((x0, y0, heights))
            first.append((pitch * one, zero, zero))
            second.append((zero, pitch * one, zero))
            normals.append((zero, zero, one))
            continue
        lo = np.minimum(below[face], heights)
        rise = heights - lo
        along_x = face[1] == "y"  # a +-y wall runs along x
        shift = pitch * (face[0] == "+")
        corners.append((x0 + (0 if along_x else shift), y0 + (shift if along_x else 0), lo))
        first.append((pitch * one, zero, zero) if along_x else (zero, pitch * one, zero))
        second.append((zero, zero, rise))
        sign = 1.0 if face[0] == "+" else -1.0
        normals.append((zero, sign * one, zero) if along_x else (sign * one, zero, zero))

    def stack(parts):
        return np.stack([np.stack(p, axis=-1) for p in parts], axis=2).reshape(-1, 3)

    corner, e1, e2, normal = stack(corners), stack(first), stack(second), stack(normals)
    exposed = np.linalg.norm(e2, axis=1) > 0.0
    return corner, e1, e2, normal, exposed


@nb.njit(parallel=True, cache=True)
def _rays(corner, e1, e2, normal, u):
    """Origins and directions (F * S, 3) of ``S`` rays per face (corners, edges and unit normals
    (F, 3)) from the points and cosine-weighted directions of the unit samples ``u`` (S, 4)."""
    faces, count = corner.shape[0], u.shape[0]
    origins, directions = np.empty((faces * count, 3)), np.empty((faces * count, 3))
    for f in nb.prange(faces):
        t1 = e1[f] / np.sqrt(np.sum(e1[f] ** 2))
        t2 = e2[f] / np.sqrt(np.sum(e2[f] ** 2))
        for k in range(count):
            r, phi, up = np.sqrt(u[k, 2]), 2.0 * np.pi * u[k, 3], np.sqrt(1.0 - u[k, 2])
            a, b = r * np.cos(phi), r * np.sin(phi)
            row = f * count + k
            for c in range(3):
                origins[row, c] = corner[f, c] + u[k, 0] * e1[f, c] + u[k, 1] * e2[f, c] + OFFSET_MM * normal[f, c]
                directions[row, c] = a * t1[c] + b * t2[c] + up * normal[f, c]
    return origins, directions


def heights_key(heights: np.ndarray) -> tuple[bytes, tuple[int, int]]:
    """The bars ``heights`` (ny, nx, mm) as the light's caches key them: their float64 bytes and
    shape, a bar below the plate's top (an optimiser's iterate without a clamp) level with it.
    Raises ``ValueError`` for heights that are not finite or not a 2D grid."""
    bars = np.asarray(heights, dtype=np.float64)
    if bars.ndim != 2 or not np.isfinite(bars).all():
        raise ValueError(f"heights must be a finite (ny, nx) grid, got shape {bars.shape}"
                         + ("" if bars.ndim != 2 else f" with {np.count_nonzero(~np.isfinite(bars))} non-finite"))
    return np.ascontiguousarray(np.maximum(bars, 0.0)).tobytes(), bars.shape


def transport(heights: np.ndarray, pitch_mm: float, settings: SkyShading) -> Transport:
    """:class:`Transport` of the bars ``heights`` (ny, nx, mm) of pitch ``pitch_mm``, as
    :func:`heights_key` takes them."""
    return _transport(*heights_key(heights), float(pitch_mm), settings)


@lru_cache(maxsize=4)  # a design step and the render after it share the transport of one set of heights
def _transport(key: bytes, shape: tuple[int, int], pitch: float, settings: SkyShading) -> Transport:
    heights = np.frombuffer(key).reshape(shape)
    corner, e1, e2, normal, exposed = face_geometry(heights, pitch)
    n, count = corner.shape[0], settings.samples
    live = np.flatnonzero(exposed)
    u = qmc.Sobol(4, scramble=True, seed=SOBOL_SEED).random(count)
    origins, directions = compile_once(_rays)(corner[live], e1[live], e2[live], normal[live], u)
    hit = first_hits(heights, origins, directions, pitch).reshape(live.size, count)
    found = hit < n
    sky = np.ones(n)
    sky[live] = 1.0 - found.mean(axis=1)
    per_face = np.zeros(n + 1, np.int64)  # rows of the faces' hits, in face order (duplicates sum in products)
    per_face[live + 1] = found.sum(axis=1)
    hits = sp.csr_matrix((np.full(per_face.sum(), 1.0 / count), hit[found], np.cumsum(per_face)), shape=(n, n))
    hits.sum_duplicates()
    centres, areas = corner + 0.5 * (e1 + e2), np.linalg.norm(np.cross(e1, e2), axis=1)
    bleed = bleed_among(centres, areas, settings.bleed_mm, exposed, items="the lit model's exposed faces",
                        remedy=LIT_BLEED_REMEDY)  # over the exposed faces; the others keep theirs
    return Transport(sky, hits, bleed)


def lit_faces(heights: np.ndarray, pitch_mm: float, settings: SkyShading, colors: np.ndarray) -> np.ndarray:
    """Each face's radiosity (ny, nx, 5, C) on the bars ``heights`` (mm) of pitch ``pitch_mm``, for
    albedos ``colors`` per bar (ny, nx, C) or per face (ny, nx, 5, C), linear RGB: what a lit
    analytic render shows."""
    return solve(transport(heights, pitch_mm, settings), face_colors(colors)).radiosity


@dataclass(frozen=True)
class Radiosity:
    """The light of :func:`solve`: ``radiosity`` (shaped like the albedos, (ny, nx, 5, C), linear
    RGB relative to a white diffuser under the same sky), with what its gradient needs: the
    transport, the bled albedos ``rho`` (N, C) and the irradiance before each reflection
    ``irradiance`` (:data:`BOUNCES` arrays (N, C): ``E_0 = V``, ``E_k = V + F B_{k-1}``)."""

    light: Transport
    rho: np.ndarray
    irradiance: tuple[np.ndarray, ...]
    radiosity: np.ndarray

    def grad(self, grad_b: np.ndarray) -> np.ndarray:
        """The gradient w.r.t. the albedos (shaped like them) of a scalar whose gradient w.r.t.
        :attr:`radiosity` is ``grad_b``: the reflections in reverse, through the stored
        irradiances (``B_k = rho E_k``)."""
        nc = self.rho.shape[-1]
        g = grad_b.reshape(-1, nc)
        transposed = self.light.hits.T.tocsr()
        out = np.zeros_like(self.rho)
        for e in self.irradiance[:0:-1]:
            out += g * e
            g = transposed @ (self.rho * g)
        out += g * self.irradiance[0]
        return (self.light.bleed.T @ out).reshape(self.radiosity.shape)


def solve(light: Transport, albedo: np.ndarray) -> Radiosity:
    """The faces' :class:`Radiosity` for albedos ``albedo`` ((ny, nx, 5, C) in [0, 1], linear RGB)
    after :data:`BOUNCES` reflections: ``B = sum_{k < BOUNCES} (R F)^k R V`` with ``R = diag(rho)``,
    the albedos mixed by the bleed."""
    rho = light.bleed @ albedo.reshape(-1, albedo.shape[-1])
    irradiance = [np.broadcast_to(light.sky[:, None], rho.shape)]
    for _ in range(BOUNCES - 1):
        irradiance.append(light.sky[:, None] + light.hits @ (rho * irradiance[-1]))
    return Radiosity(light, rho, tuple(irradiance), (rho * irradiance[-1]).reshape(albedo.shape))
