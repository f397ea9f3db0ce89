"""Fine-tuning in the physically based model: gradients of an image loss from Mitsuba, w.r.t. the
design's heights (mm) and colours (linear RGB), under the printer material model.

The print is the fixed-topology :mod:`vdinv.render_mesh` (closed boxes) under the ``surface``
tier's material, the scene's lights and one sensor per view. A step renders every view with ``prb`` (the full surface model: gloss, inter-reflections,
lateral bleed), divides by the white reference, puts the scene's background behind and evaluates
the loss by name (:data:`vdinv.losses.LOSSES`) in numpy; its image gradients are pulled back
through Mitsuba by a linear surrogate ``sum(image * dL/dimage)``:

- colours: through ``prb``'s adjoint into the ``face_color`` attribute, then through the bleed
  matrix (over the visible part of each face) onto the design's per-face colours;
- heights (optional, perspective views only): through ``direct_projective`` (visibility
  gradients, ``sppc = sppp = spp``, ``sppi = 0``) into the vertex positions, which gather the
  heights, so the gradient lands on the heights directly. Its boundary samples follow silhouettes
  only: where a bar's top and wall differ in colour, the colour edge between them moves with the
  height without any visibility change, and that term is missing (measured: a black-topped white
  bar's height gradient -0.003 against finite differences of 0.057); under gloss the top's edge
  is a shading edge too, and a bar at height 0 (walls of no area) gets no gradient (a view with no
  silhouette at all, which Mitsuba's sampler refuses, adds none). By default
  :mod:`vdinv.finetune_stage` therefore pulls the same image gradients through the analytic
  model's visibility Jacobian instead, which counts every colour edge (0.047 there).

Every render gets a fresh seed from the run's seed, the iteration and the view. Mitsuba comes
from :func:`vdinv.mitsuba_env.mitsuba`, which sets the variant, before anything touches Dr.Jit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdinv.bleed import bleed_among
from vdinv.heightfield import face_colors
from vdinv.losses import weighted_loss
from vdinv.materials import DIFFERENTIABLE_TIER, SURFACE_DEPTH
from vdinv.printers import Printer
from vdinv.render_mesh import BASE, RenderMesh, render_mesh, visible_patches
from vdinv.scenes import Scene

FACE_COLOR_KEY = "design.face_color"
POSITIONS_KEY = "design.vertex_positions"


@dataclass(frozen=True)
class StepResult:
    """One evaluation: the loss, the normalised images (h, w, 3) linear RGB with the loss's
    gradients w.r.t. them, and the gradients w.r.t. heights (ny, nx) mm (zeros when not asked
    for) and per-face colours (ny, nx, 5, 3)."""

    loss: float
    images: list[np.ndarray]
    image_grads: list[np.ndarray]
    grad_heights: np.ndarray
    grad_faces: np.ndarray


class DifferentiableScene:
    """The Mitsuba scene of one design grid for gradient steps (built once; parameters change)."""

    def __init__(self, scene: Scene, printer: Printer, *, spp: int, white: list[np.ndarray], loss: str = "mse"):
        from vdinv.mitsuba_env import mitsuba
        from vdinv.mitsuba_render import view_sensors
        from vdinv.mitsuba_scene import emitters, reach, sensor, surface_material

        mi = mitsuba()
        self.scene, self.printer, self.spp, self.white, self.loss_name = scene, printer, spp, white, loss
        ny, nx = scene.grid.ny, scene.grid.nx
        self.mesh: RenderMesh = render_mesh(ny, nx, scene.grid.pitch_mm, printer.base_thickness_mm)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(surface_material(DIFFERENTIABLE_TIER, printer))
        shape = mi.Mesh("design", len(self.mesh.positions), len(self.mesh.faces), props=props)
        shape.add_attribute("face_color", 3, np.full(3 * len(self.mesh.faces), 0.5, dtype=np.float32))
        params = mi.traverse(shape)
        params["vertex_positions"] = mi.Float(self.mesh.positions.astype(np.float32).ravel())
        params["faces"] = mi.UInt32(self.mesh.faces.astype(np.uint32).ravel())
        params.update()
        r = reach(scene, scene.grid.max_height_mm, printer.base_thickness_mm)
        d = {"type": "scene", "design": shape}
        d.update(emitters(scene.lighting, scene.size_mm))
        for i, v in enumerate(scene.views):
            d[f"view_{i}"] = sensor(v.camera(), scene.size_mm, r, spp=spp, sample_border=True)
        self.mi_scene = mi.load_dict(d)
        self.params = mi.traverse(self.mi_scene)
        self.sensors = view_sensors(self.mi_scene)
        self.prb = mi.load_dict({"type": "prb", "max_depth": SURFACE_DEPTH, "hide_emitters": True})
        self.projective = mi.load_dict({"type": "direct_projective", "sppc": spp, "sppp": spp, "sppi": 0,
                                        "hide_emitters": True})
        self.perspective = [i for i, v in enumerate(scene.views) if v.projection == "perspective"]
        self.targets = scene.targets()
        self._bleed_cache = None
        vertex_bar = self.mesh.vertex_bar
        self._gather = mi.UInt32(np.where(vertex_bar >= 0, vertex_bar, ny * nx).astype(np.uint32))
        self._fixed = mi.Float(self.mesh.positions.astype(np.float32).ravel())
        self._is_top = mi.Bool(vertex_bar >= 0)

    def _table(self, faces: np.ndarray) -> np.ndarray:
        """Colour sources (ny nx 5 + 1, 3): every face colour, then the base colour."""
        return np.concatenate([faces.reshape(-1, 3), self.printer.base_color[None]])

    def _bleed(self, heights: np.ndarray):
        """The bleed (F, F) among the visible triangles (hidden ones keep their colour,
        :func:`vdinv.bleed.bleed_among`), reused while the heights stay the same."""
        if self._bleed_cache is not None and np.array_equal(self._bleed_cache[0], heights):
            return self._bleed_cache[1]
        areas, centres = visible_patches(self.mesh, heights, self.scene.grid.pitch_mm)
        bleed = bleed_among(centres, areas, self.printer.lateral_bleed_mm, areas > 0)
        self._bleed_cache = (heights.copy(), bleed)
        return bleed

    def step(self, heights: np.ndarray, colors: np.ndarray, seed: int, *, with_heights: bool) -> StepResult:
        """Loss and gradients at ``heights`` (ny, nx) mm and ``colors`` (ny, nx, 3) or (ny, nx, 5, 3)
        linear RGB (already printable: no gamut mapping here)."""
        import drjit as dr
        import mitsuba as mi

        faces = face_colors(colors)
        table = self._table(faces)
        source_rows = np.where(self.mesh.source == BASE, len(table) - 1, self.mesh.source)
        bleed = self._bleed(heights)
        attribute = bleed @ table[source_rows]
        h = mi.Float(heights.astype(np.float32).ravel())  # no gradient through prb's shading: see below
        color_attr = mi.Float(attribute.astype(np.float32).ravel())
        dr.enable_grad(color_attr)
        self.params[FACE_COLOR_KEY] = color_attr
        self.params[POSITIONS_KEY] = self._positions(h)
        self.params.update()
        background = np.asarray(self.scene.render.background)
        renders, images = [], []
        for i in range(len(self.scene.views)):
            out = mi.render(self.mi_scene, self.params, sensor=self.sensors[i], integrator=self.prb,
                            seed=_seed(seed, i, 0), spp=self.spp)
            renders.append(out)
            rgba = np.asarray(out, dtype=np.float64)
            images.append(rgba[..., :3] / self.white[i] + (1.0 - rgba[..., 3:4]) * background)
        loss, grads = weighted_loss(self.loss_name, images, list(self.targets), self.scene.view_weights())
        surrogate = 0.0
        for i, (out, g) in enumerate(zip(renders, grads)):
            surrogate = surrogate + self._surrogate(out, g, i)
        dr.backward(surrogate)
        grad_attr = np.asarray(dr.grad(color_attr), dtype=np.float64).reshape(-1, 3)
        grad_table = np.zeros_like(table)
        np.add.at(grad_table, source_rows, bleed.T @ grad_attr)
        grad_h = np.zeros(heights.size)
        if with_heights and self.perspective:  # only the projective passes give the heights a gradient
            dr.disable_grad(color_attr)
            dr.enable_grad(h)
            for i in self.perspective:  # each backward pass consumes the graph from h to the positions
                self.params[POSITIONS_KEY] = self._positions(h)
                self.params.update()
                out = mi.render(self.mi_scene, self.params, sensor=self.sensors[i],
                                integrator=self.projective, seed=_seed(seed, i, 1))
                try:
                    dr.backward(self._surrogate(out, grads[i], i))
                except RuntimeError as err:  # Mitsuba's sampler of silhouettes finds none in this view
                    if "empty distribution" not in str(err):
                        raise
                    # then the boundary term, all that sppi = 0 leaves, is zero in this view
            grad_h = np.asarray(dr.grad(h), dtype=np.float64)
        return StepResult(loss, images, grads, grad_h.reshape(heights.shape), grad_table[:-1].reshape(faces.shape))

    def _positions(self, h):
        """Vertex positions (flat xyz) with top vertices at the gathered heights."""
        import drjit as dr
        import mitsuba as mi

        z_top = dr.gather(mi.Float, dr.concat([h, mi.Float(0.0)]), self._gather)
        fixed = dr.unravel(mi.Point3f, self._fixed)
        z = dr.select(self._is_top, z_top, fixed.z)
        return dr.ravel(mi.Point3f(fixed.x, fixed.y, z))

    def _surrogate(self, out, grad: np.ndarray, i: int):
        """``sum(image * dL/dimage)`` for the normalised image of render ``out`` (rgba tensor). Its
        alpha term (the background showing through) carries no gradient: colours do not move the
        coverage, and Mitsuba's projective sampling gives it none w.r.t. the geometry (which is why
        :class:`vdinv.scenes.Scene` refuses projective height gradients over a background)."""
        import drjit as dr
        import mitsuba as mi

        background = np.asarray(self.scene.render.background)
        weight = np.zeros(grad.shape[:2] + (4,), dtype=np.float32)
        weight[..., :3] = grad / self.white[i]
        weight[..., 3] = -np.sum(grad * background, axis=-1)
        return dr.sum(out * mi.TensorXf(weight), axis=None)


def _seed(seed: int, view: int, kind: int) -> int:
    """The sampler seed (32 bits) of one render: the step's seed, the view, and the integrator."""
    return (seed * 2_654_435_761 + view * 40_503 + kind * 97) % 2**32
