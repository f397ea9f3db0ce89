"""Scene building for Mitsuba 3 as a pure function: design + scene + printer -> a ``load_dict`` dict.

The dict holds the printable mesh (heights snapped to the printer's layers, on its base plate; see
:mod:`vdinv.exports`) with its per-triangle colours, mapped into the printer's gamut as its colour
pipeline would, as the float attribute ``face_color`` (linear RGB), the material of the chosen tier (:mod:`vdinv.materials`), one sensor per view (``view_{i}``)
in the conventions of :mod:`vdinv.cameras`, and the scene's lighting. Sensors use a box pixel
filter, so many random samples converge to the pixel average the analytic ``box`` step computes;
``centred=True`` gives one sample through each pixel centre instead (the analytic ``hard`` step).

Building touches no renderer state besides creating Mitsuba objects; it renders nothing. Each
function gets Mitsuba from :func:`vdinv.mitsuba_env.mitsuba`, which sets the variant on first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vdinv.bleed import bleed_operator
from vdinv.cameras import View, frame, grid_centre
from vdinv.designs import Design
from vdinv.exports import printable_mesh
from vdinv.gamut import gamut_map
from vdinv.gloss import body_scale
from vdinv.heightfield import face_colors
from vdinv.materials import integrator, scattering_albedo, shell_colors, shell_voxel_mm, surface_bsdf
from vdinv.mesh import BarMesh
from vdinv.mitsuba_env import mitsuba
from vdinv.printers import Printer
from vdinv.scenes import LightingSpec, Scene


@dataclass(frozen=True)
class PrintedObject:
    """What the renderer sees: the printable mesh (mm) and its rendered per-triangle colours
    (linear RGB, after lateral bleed in the ``surface`` tier); the snapped ``heights`` (ny, nx) mm,
    the design's ``faces`` colours (ny, nx, 5, 3) and the plate's ``base_color``, linear RGB; the
    ``tier`` they are for."""

    mesh: BarMesh
    colors: np.ndarray
    heights: np.ndarray
    faces: np.ndarray
    base_color: np.ndarray
    tier: str

    def face_means(self) -> np.ndarray:
        """Per design face (ny, nx, 5, 3), linear RGB: the area-weighted mean of the rendered
        colours of the mesh's triangles that carry it (after the surface tier's bleed, the plate's
        side below a border bar included), or the face's own colour where no triangle does (a wall
        hidden by a neighbour as tall)."""
        areas, source, n = self.mesh.triangle_areas(), self.mesh.face_sources, self.faces.size // 3
        keep = source >= 0
        weight = np.bincount(source[keep], areas[keep], minlength=n)
        sums = np.stack([np.bincount(source[keep], areas[keep] * self.colors[keep, c], minlength=n)
                         for c in range(self.colors.shape[1])], -1)
        flat = self.faces.reshape(-1, 3)
        means = np.where(weight[:, None] > 0, sums / np.maximum(weight, 1e-300)[:, None], flat)
        return means.reshape(self.faces.shape)


def printed_object(design: Design, printer: Printer, tier: str) -> PrintedObject:
    """The printable mesh of ``design`` on ``printer`` with the colours ``tier`` renders: the
    design's colours as the printer reproduces them (mapped into its gamut, :func:`gamut_map`),
    then, in the ``surface`` tier, bled sideways."""
    from vdinv.printability import printed_heights

    mesh = printable_mesh(design, printer)
    faces = face_colors(design.render_colors)
    # one mapping for the design's faces and the mesh's triangles (their colours, and the base)
    mapped = gamut_map(np.concatenate([faces.reshape(-1, 3), mesh.face_colors]), printer.primaries)
    colors = mapped[faces.size // 3:]
    if tier == "surface":
        centroids = mesh.vertices[mesh.faces].mean(axis=1)
        colors = bleed_operator(centroids, mesh.triangle_areas(), printer.lateral_bleed_mm) @ colors
    return PrintedObject(mesh, colors, printed_heights(design.heights, printer),
                         mapped[:faces.size // 3].reshape(faces.shape), printer.base_color, tier)


def _look_at(mi, eye: np.ndarray, target: np.ndarray, up: np.ndarray):
    return mi.ScalarTransform4f().look_at(origin=[float(v) for v in eye], target=[float(v) for v in target],
                                          up=[float(v) for v in up])


def sensor(view: View, grid_size_mm: tuple[float, float], reach_mm: float, *, spp: int, centred: bool = False,
           sample_border: bool = False) -> dict:
    """The Mitsuba sensor of ``view``: image right, up and pixel rows as in :mod:`vdinv.cameras`
    (Mitsuba's film x runs along ``cross(forward, up)``, which is the view's right). ``reach_mm``
    bounds the print's size (mm); the clipping planes also take in how far the view's look-at point
    is from the grid's centre, so that a moved ``target_mm`` clips nothing. Projective gradients want
    ``sample_border``."""
    mi = mitsuba()

    f = frame(view, grid_size_mm)
    reach_mm += float(np.linalg.norm(f.target - grid_centre(grid_size_mm)))
    film = {"type": "hdrfilm", "width": view.width, "height": view.height, "pixel_format": "rgba",
            "rfilter": {"type": "box"}, "sample_border": sample_border}
    sampler = ({"type": "stratified", "sample_count": 1, "jitter": False} if centred
               else {"type": "independent", "sample_count": spp})
    if view.projection == "perspective":
        eye = f.back(view.distance_mm)
        return {"type": "perspective", "fov": float(view.fov_deg), "fov_axis": "x", "near_clip": 1e-2,
                "far_clip": float(view.distance_mm + 4.0 * reach_mm), "to_world": _look_at(mi, eye, f.target, f.up),
                "film": film, "sampler": sampler}
    back = 4.0 * reach_mm + 10.0
    half = 0.5 * float(view.extent_mm)
    to_world = _look_at(mi, f.target - back * f.forward, f.target, f.up) @ mi.ScalarTransform4f().scale([half, half, 1.0])
    return {"type": "orthographic", "near_clip": 1e-2, "far_clip": 2.0 * back + 4.0 * reach_mm, "to_world": to_world,
            "film": film, "sampler": sampler}


def emitters(lighting: LightingSpec, grid_size_mm: tuple[float, float]) -> dict:
    """The scene's lights: a uniform environment, or a square area light and an ambient term."""
    mi = mitsuba()

    radiance = [float(v) for v in lighting.radiance]
    if lighting.kind == "environment":
        return {"environment": {"type": "constant", "radiance": {"type": "rgb", "value": radiance}}}
    f = lighting.frame(grid_size_mm)
    centre, position = f.target, f.back(lighting.area("distance_mm"))
    half = 0.5 * lighting.area("size_mm")
    # a rectangle faces +z in its own frame; look_at points +z at the print
    to_world = _look_at(mi, position, centre, f.up) @ mi.ScalarTransform4f().scale([half, half, 1.0])
    out = {"light": {"type": "rectangle", "to_world": to_world, "flip_normals": False,
                     "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance}}}}
    ambient = lighting.area("ambient")
    if ambient > 0:
        out["environment"] = {"type": "constant", "radiance": {"type": "rgb", "value": [ambient * v for v in radiance]}}
    return out


def surface_material(tier: str, printer: Printer) -> dict:
    """The design surface's BSDF dictionary in ``tier`` for ``printer``'s surface: the surface tier's
    resin takes :func:`vdinv.gloss.body_scale` (sampled from Mitsuba once per profile), the other
    tiers need none."""
    surface = printer.surface
    scale = body_scale(surface.roughness, surface.ior) if tier == "surface" else 1.0
    return surface_bsdf(tier, surface.roughness, surface.ior, body_scale=scale)


def mesh_shape(obj: PrintedObject, bsdf: dict, interior: dict | None = None):
    """The printed object as a Mitsuba mesh with the ``face_color`` attribute, ``bsdf`` and an
    optional ``interior`` medium (both ``load_dict`` dicts)."""
    mi = mitsuba()

    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    if interior is not None:
        props["interior"] = mi.load_dict(interior)
    mesh = mi.Mesh("design", len(obj.mesh.vertices), len(obj.mesh.faces), props=props)
    mesh.add_attribute("face_color", 3, np.ascontiguousarray(obj.colors, dtype=np.float32).ravel())
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(obj.mesh.vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(obj.mesh.faces, dtype=np.uint32).ravel())
    params.update()
    return mesh


def _medium(obj: PrintedObject, printer: Printer, grid_size_mm: tuple[float, float]) -> dict:
    mi = mitsuba()

    pitch = grid_size_mm[0] / obj.heights.shape[1]
    voxel = shell_voxel_mm(pitch, printer.color_shell_mm)
    albedo = scattering_albedo(shell_colors(obj.heights, obj.faces, pitch, printer.base_thickness_mm, obj.base_color,
                                            printer.color_shell_mm, voxel), printer.surface.ior)
    box = mi.ScalarTransform4f().translate([0.0, 0.0, -printer.base_thickness_mm]).scale(
        [grid_size_mm[0], grid_size_mm[1], voxel * albedo.shape[0]])
    return {"type": "homogeneous", "sigma_t": 1.0 / printer.mean_free_path_mm, "scale": 1.0,
            "albedo": {"type": "gridvolume", "grid": mi.VolumeGrid(albedo.astype(np.float32)),
                       "filter_type": "nearest", "to_world": box}}


def reach(scene: Scene, tallest_mm: float, base_thickness_mm: float) -> float:
    """A length (mm) that bounds a print of bars up to ``tallest_mm`` on a plate ``base_thickness_mm``
    thick over the scene's grid, and its distance from the grid's centre (:func:`sensor` adds a
    moved look-at point's distance from there)."""
    w, d = scene.size_mm
    return float(math.hypot(w, d) + 2.0 * tallest_mm + base_thickness_mm)


def scene_dict(design: Design, scene: Scene, printer: Printer, tier: str, *, spp: int,
               centred: bool = False) -> dict:
    """The Mitsuba scene of the printed design: mesh, material, sensors ``view_{i}``, lights."""
    return object_dict(printed_object(design, printer, tier), scene, printer, spp=spp, centred=centred)


def object_dict(obj: PrintedObject, scene: Scene, printer: Printer, *, spp: int, centred: bool = False) -> dict:
    """:func:`scene_dict` of an already built :func:`printed_object` (in its tier)."""
    grid = scene.size_mm
    medium = _medium(obj, printer, grid) if obj.tier == "volume" else None
    out = {"type": "scene", "integrator": integrator(obj.tier),
           "design": mesh_shape(obj, surface_material(obj.tier, printer), medium)}
    out.update(emitters(scene.lighting, grid))
    r = reach(scene, float(obj.heights.max()), printer.base_thickness_mm)
    for i, v in enumerate(scene.views):
        out[f"view_{i}"] = sensor(v.camera(), grid, r, spp=spp, centred=centred)
    return out


def white_reference_dict(scene: Scene, tier: str, reach_mm: float, *, spp: int) -> dict:
    """The same sensors and lights over a reflectance-1 diffuse plane at ``z = 0`` (the base top),
    far larger than the print: the white that renders are divided by."""
    mi = mitsuba()

    w, d = scene.size_mm
    plane = mi.ScalarTransform4f().translate([w / 2, d / 2, 0.0]).scale([20.0 * reach_mm] * 3)
    out = {"type": "scene", "integrator": integrator(tier),
           "white": {"type": "rectangle", "to_world": plane, "bsdf": {"type": "diffuse", "reflectance": 1.0}}}
    out.update(emitters(scene.lighting, scene.size_mm))
    for i, v in enumerate(scene.views):
        out[f"view_{i}"] = sensor(v.camera(), scene.size_mm, reach_mm, spp=spp)
    return out
