"""The surface tier's gloss in the lit analytic model: what a lit face shows from one view (in
design and predict, :class:`vdinv.design3d.HeightfieldProblem`, and in the check's analytic images).

The surface tier's ``roughplastic`` BSDF (:func:`vdinv.materials.surface_bsdf`) reflects light in
two lobes: a diffuse one, scaled by the face's albedo, and a white specular one (GGX, Fresnel of
the profile's ior). Under the check's uniform sky, relative to a white diffuser under the same
light, an open flat face of albedo ``rho`` seen at ``theta`` from its normal renders as
``D(theta) rho + S(theta)``: :func:`lobes` tabulates ``D`` and ``S`` over ``cos(theta)`` by
sampling Mitsuba's own BSDF, its albedo scaled by :func:`body_scale` (on PolyJet, ``S`` is 0.040
head-on, 0.088 at 60 degrees and 0.28 at 80; ``D`` is 0.96 head-on, 0.91 at 60 and 0.67 at 80, so
that ``D + S`` is 1.000, 0.996 and 0.952: a white body returns the light, less the rough
interface's own loss towards grazing).

In a heightfield the lobes see other light. :func:`glossy_faces` shows each exposed face of
radiosity ``B`` (:func:`vdinv.shading.radiosity`) from a view as ``D B + S M``, where ``M`` is the
radiance along the face's mirror direction of that view: 1 where it reaches the sky, else the
radiosity of the face it meets, averaged over :data:`MIRROR_SAMPLES` points of the face. That is
linear in ``B`` (:class:`Mirror`), so the design's colour gradient runs back through it. Left out:
the specular lobe's width (mirror rays only), the gloss of the faces those rays meet, and the
diffuse lobe's dependence on where its light comes from (``D`` is its response to the whole sky).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from scipy.stats import qmc

from vdinv.cameras import View, frame
from vdinv.heightfield import first_hits
from vdinv.materials import surface_bsdf
from vdinv.shading import OFFSET_MM, SOBOL_SEED, SkyShading, face_geometry, heights_key

COSINES = 65  # the tables' nodes over cos(theta) in [0, 1]
LOBE_SAMPLES = 1 << 14  # BSDF samples per node
MIRROR_SAMPLES = 8  # points per face whose mirror rays are traced (a power of two: a Sobol set)


@dataclass(frozen=True)
class Lobes:
    """The directional albedos under a uniform sky, relative to a white diffuser: ``diffuse``
    (``D``, per unit albedo) and ``specular`` (``S``), at ``cosines`` of the angle between the
    view and the normal (K,) each."""

    cosines: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray

    def at(self, cos_theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``D`` and ``S`` at ``cos_theta`` (clipped to [0, 1]), linearly interpolated."""
        c = np.clip(cos_theta, 0.0, 1.0)
        return np.interp(c, self.cosines, self.diffuse), np.interp(c, self.cosines, self.specular)


@lru_cache(maxsize=8)
def _sampled(roughness_alpha: float, ior: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean sample weights (:data:`COSINES`,) of the surface tier's ``roughplastic`` with
    albedo 0 and 1 (unscaled), at the nodes of :class:`Lobes` (the same stratified samples at
    every node)."""
    import drjit as dr

    from vdinv.mitsuba_env import mitsuba

    mi = mitsuba()
    nodes = np.maximum(np.linspace(0.0, 1.0, COSINES), 1e-4)  # grazing (the first node): just above the surface
    cos_v = np.repeat(nodes, LOBE_SAMPLES)
    u = qmc.Sobol(3, scramble=True, seed=SOBOL_SEED).random(LOBE_SAMPLES)
    u = np.tile(u, (COSINES, 1))
    si = dr.zeros(mi.SurfaceInteraction3f, cos_v.size)
    si.wi = mi.Vector3f(np.sqrt(1.0 - cos_v ** 2), np.zeros_like(cos_v), cos_v)  # towards the viewer, local frame
    albedo = []
    for base in (0.0, 1.0):
        bsdf = mi.load_dict(surface_bsdf("surface", roughness_alpha, ior, color={"type": "rgb", "value": [base] * 3}))
        _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(u[:, 0]), mi.Point2f(u[:, 1], u[:, 2]))
        albedo.append(np.asarray(weight.x).reshape(COSINES, LOBE_SAMPLES).mean(axis=1))
    return albedo[0], albedo[1]


def body_scale(roughness_alpha: float, ior: float) -> float:
    """The factor on the face colours that makes the surface tier's body return all the light its
    interface lets in when its colour is 1: ``(1 - S) / D`` head-on, from Mitsuba's own
    ``roughplastic`` (1 for ``ior = 1``). Its linear mode renormalises the diffuse light for the
    interface's internal reflection so that a white body shows 0.928 of that light (PolyJet), at
    every angle up to 60 degrees; the scale, 1.078 there, brings it to all of it."""
    if ior == 1.0:
        return 1.0
    dark, white = _sampled(roughness_alpha, ior)
    return float((1.0 - dark[-1]) / (white[-1] - dark[-1]))


@lru_cache(maxsize=8)
def lobes(roughness_alpha: float, ior: float) -> Lobes:
    """:class:`Lobes` of the surface tier's BSDF for a profile's GGX ``roughness_alpha`` and
    ``ior``: the mean sample weight of Mitsuba's ``roughplastic`` with albedo 0 (``S``) and the
    difference to albedo 1, times :func:`body_scale` (``D``); ``ior = 1`` is plain diffuse, ``D =
    1`` and ``S = 0``."""
    cosines = np.linspace(0.0, 1.0, COSINES)
    if ior == 1.0:
        return Lobes(cosines, np.ones(COSINES), np.zeros(COSINES))
    dark, white = _sampled(roughness_alpha, ior)
    return Lobes(cosines, (white - dark) * body_scale(roughness_alpha, ior), dark)


@dataclass(frozen=True, eq=False)
class Mirror:
    """How one view sees the lit faces (N of them, ``cell * 5 + face``): ``diffuse`` and
    ``specular`` (N,), the lobes at each face's viewing angle, ``hits`` (N, N) the shares of its
    mirror rays that meet each face and ``sky`` (N,) the share that meets the sky (a face with no
    exposed area: ``D = 1``, ``S = 0``, so that it keeps its radiosity, but for a border bar's
    outer wall, which the plate's side continues: the lobes, and the sky)."""

    diffuse: np.ndarray
    specular: np.ndarray
    hits: sp.csr_matrix
    sky: np.ndarray

    def apply(self, radiosity: np.ndarray) -> np.ndarray:
        """What the view sees of faces of radiosity ``radiosity`` (N, C): ``D B + S M``."""
        met = self.hits @ radiosity + self.sky[:, None]
        return self.diffuse[:, None] * radiosity + self.specular[:, None] * met

    def grad(self, grad_shown: np.ndarray) -> np.ndarray:
        """The gradient w.r.t. the radiosity (N, C) of a scalar whose gradient w.r.t. what
        :meth:`apply` shows is ``grad_shown`` (N, C)."""
        return self.diffuse[:, None] * grad_shown + self.hits.T @ (self.specular[:, None] * grad_shown)


def mirror(heights: np.ndarray, pitch_mm: float, view: View, settings: SkyShading) -> Mirror:
    """:class:`Mirror` of ``view`` over the bars ``heights`` (ny, nx, mm) of pitch ``pitch_mm``,
    with the gloss of ``settings`` (:func:`lobes` of its roughness and ior). The view's direction
    at each face is that through the face's centre; each face's mirror rays start from
    :data:`MIRROR_SAMPLES` points of a scrambled Sobol set over it; the heights as
    :func:`vdinv.shading.heights_key` takes them."""
    return _mirror(*heights_key(heights), float(pitch_mm), view, settings.roughness_alpha, settings.ior)


def _directions(view: View, grid_mm: tuple[float, float], points: np.ndarray) -> np.ndarray:
    """Unit directions (P, 3) of ``view``'s rays through ``points`` (P, 3, mm): from the eye of a
    perspective view, its forward direction for an orthographic one."""
    f = frame(view, grid_mm)
    if view.projection == "orthographic":
        return np.broadcast_to(f.forward, points.shape)
    d = points - f.back(view.distance_mm)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@lru_cache(maxsize=32)  # a design step's views and the render after it share the mirrors of one set of heights
def _mirror(key: bytes, shape: tuple[int, int], pitch: float, view: View, roughness_alpha: float, ior: float
            ) -> Mirror:
    heights = np.frombuffer(key).reshape(shape)
    corner, e1, e2, normal, exposed = face_geometry(heights, pitch)
    n_faces, live = corner.shape[0], np.flatnonzero(exposed)
    grid_mm = (shape[1] * pitch, shape[0] * pitch)
    d = _directions(view, grid_mm, corner[live] + 0.5 * (e1[live] + e2[live]))
    n = normal[live]
    cos = -np.sum(d * n, axis=1)
    u = qmc.Sobol(2, scramble=True, seed=SOBOL_SEED).random(MIRROR_SAMPLES)
    origins = (corner[live, None] + u[None, :, :1] * e1[live, None] + u[None, :, 1:] * e2[live, None]
               + OFFSET_MM * n[:, None])
    directions = np.repeat(d + 2.0 * cos[:, None] * n, MIRROR_SAMPLES, axis=0)
    hit = first_hits(heights, origins.reshape(-1, 3), directions, pitch).reshape(live.size, MIRROR_SAMPLES)
    found = hit < n_faces
    rows = np.repeat(live, MIRROR_SAMPLES).reshape(hit.shape)[found]
    hits = sp.csr_matrix((np.full(rows.size, 1.0 / MIRROR_SAMPLES), (rows, hit[found])), shape=(n_faces, n_faces))
    sky = np.zeros(n_faces)
    sky[live] = 1.0 - found.mean(axis=1)
    diffuse, specular = np.ones(n_faces), np.zeros(n_faces)
    table = lobes(roughness_alpha, ior)
    diffuse[live], specular[live] = table.at(cos)
    # a border bar's outer wall of no height is still seen where the plate's side continues it
    # (vdinv.heightfield.Canvas.plate_sides = "walls"): facing out, its mirror rays reach the sky
    side = np.flatnonzero(_outer_walls(shape) & ~exposed)
    towards = _directions(view, grid_mm, corner[side] + 0.5 * e1[side])
    diffuse[side], specular[side] = table.at(-np.sum(towards * normal[side], axis=1))
    sky[side] = 1.0
    return Mirror(diffuse, specular, hits, sky)


def _outer_walls(shape: tuple[int, int]) -> np.ndarray:
    """Which faces (``cell * 5 + face``, flat) are the grid's outer walls: -x of the first column,
    +x of the last, -y of the first row and +y of the last."""
    ny, nx = shape
    outer = np.zeros((ny, nx, 5), bool)
    outer[:, 0, 1] = outer[:, -1, 2] = outer[0, :, 3] = outer[-1, :, 4] = True
    return outer.ravel()


def glossy_faces(heights: np.ndarray, pitch_mm: float, radiosity: np.ndarray, view: View, settings: SkyShading
                 ) -> np.ndarray:
    """What each face of the bars ``heights`` (ny, nx, mm) of pitch ``pitch_mm`` shows from ``view``
    (ny, nx, 5, C, linear RGB relative to the white diffuser): ``D B + S M`` of the module
    docstring for the faces' radiosity ``radiosity`` (ny, nx, 5, C), with the gloss of ``settings``
    (none where its ior is 1: the radiosity itself)."""
    if settings.ior == 1.0:
        return radiosity
    b = radiosity.reshape(-1, radiosity.shape[-1])
    return mirror(heights, pitch_mm, view, settings).apply(b).reshape(radiosity.shape)
