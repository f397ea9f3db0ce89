"""3D design as an optimisation problem: the heightfield renderer with a loss against target images."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vdinv.cameras import View
from vdinv.errors import InputError, check_choice
from vdinv.gloss import glossy_faces, mirror
from vdinv.heightfield import Canvas, face_colors, render_view, render_views_loss_grad
from vdinv.losses import LOSSES, view_scales, weighted_loss
from vdinv.shading import Radiosity, SkyShading, solve, transport
from vdinv.steps import Step


GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  # the golden ratio's fractional part: the most evenly spread sequence


def jitter_shift(sample: int) -> float:
    """The lateral shift of optimiser step ``sample``, as a fraction of the sub-samples' spacing in
    [-1/2, 1/2): ``frac(1/2 + sample g) - 1/2`` with ``g`` the golden ratio's fractional part, a
    low-discrepancy sequence that any run of consecutive steps spreads over the whole spacing (0
    for step 0, the centred sub-samples)."""
    return (0.5 + sample * GOLDEN) % 1.0 - 0.5


@dataclass(frozen=True)
class HeightfieldProblem:
    """Target images (one (height, width, C) linear-RGB array per view) for a grid of fixed size.

    ``size_mm`` is the grid's extent (x, y) in mm; the pitch follows from the resolution the
    optimiser works at (coarse to fine keeps the grid's size). ``canvas`` gives the base and
    background; its pitch is ignored. ``loss_name`` selects the loss of :data:`vdinv.losses.LOSSES`;
    ``view_weights`` (one per view, None: all 1) weigh the views in it (:func:`vdinv.losses.weighted_loss`).
    With ``shading`` the colours are albedos and every face shows its radiosity under the uniform
    sky (:mod:`vdinv.shading`), with the gloss each view sees of it (:mod:`vdinv.gloss`, where
    the shading's ior is above 1); without it, its colour as it is. With ``jitter`` the
    optimiser's step ``sample`` of :meth:`loss_grad` moves every view's lateral sub-samples across
    their pixels by :func:`jitter_shift` of their spacing, so that no design is scored by one fixed
    set of sample columns: features narrower than their spacing (thin ridges seen end on) cannot
    hide between them. Only the lateral position moves: the ``box`` step integrates each
    sub-column along the vertical, while the point-sampled steps (``hard``, ``logistic``) and
    straight-down views keep their rows. :meth:`render` and :meth:`loss` keep the centred
    sub-samples.
    """

    views: tuple[View, ...]
    targets: tuple[np.ndarray, ...]
    size_mm: tuple[float, float]
    max_height_mm: float
    canvas: Canvas
    lateral_samples: int = 4
    loss_name: str = "mse"
    view_weights: tuple[float, ...] | None = None
    shading: SkyShading | None = None
    jitter: bool = False

    def __post_init__(self) -> None:
        check_choice("loss", self.loss_name, tuple(LOSSES))
        if len(self.views) != len(self.targets):
            raise InputError("targets", f"expected one target per view ({len(self.views)}), got {len(self.targets)}")
        if self.view_weights is not None and len(self.view_weights) != len(self.views):
            raise InputError("view_weights", f"expected one weight per view ({len(self.views)}), "
                                             f"got {len(self.view_weights)}")
        for i, (view, target) in enumerate(zip(self.views, self.targets)):
            if np.shape(target)[:2] != (view.height, view.width):
                raise InputError(f"views[{i}].target", f"expected {view.height} x {view.width} pixels, got {np.shape(target)}")

    def canvas_for(self, heights: np.ndarray) -> Canvas:
        """The canvas at the resolution of ``heights`` (ny, nx): square bars over ``size_mm``."""
        ny, nx = heights.shape
        pitch = self.size_mm[0] / nx
        if not math.isclose(pitch, self.size_mm[1] / ny, rel_tol=1e-5, abs_tol=1e-8):
            raise InputError("grid", f"{nx} x {ny} bars over {self.size_mm} mm are not square")
        return replace(self.canvas, pitch_mm=pitch)

    def shown(self, heights: np.ndarray, colors: np.ndarray) -> list[np.ndarray]:
        """Per view, the colours it sees (linear RGB): ``colors`` itself, or with ``shading`` each
        face's radiosity (ny, nx, 5, C) with the gloss that view sees (:mod:`vdinv.gloss`)."""
        return self._lit(heights, colors)[0]

    def _lit(self, heights: np.ndarray, colors: np.ndarray) -> tuple[list[np.ndarray], Radiosity | None]:
        """:meth:`shown`, and the :class:`vdinv.shading.Radiosity` it came from (None without
        ``shading``), whose gradient :meth:`loss_grad` takes."""
        if self.shading is None:
            return [colors] * len(self.views), None
        pitch = self.canvas_for(heights).pitch_mm
        light = solve(transport(heights, pitch, self.shading), face_colors(colors))
        return [glossy_faces(heights, pitch, light.radiosity, v, self.shading) for v in self.views], light

    def render(self, heights: np.ndarray, colors: np.ndarray, step: Step) -> list[np.ndarray]:
        canvas = self.canvas_for(heights)
        return [render_view(heights, shown, v, canvas, step, lateral_samples=self.lateral_samples)
                for v, shown in zip(self.views, self.shown(heights, colors))]

    def loss(self, heights: np.ndarray, colors: np.ndarray, step: Step) -> float:
        """The loss over all views' pixels, without gradients."""
        return weighted_loss(self.loss_name, self.render(heights, colors, step), list(self.targets),
                             self.view_weights)[0]

    def loss_grad(self, heights: np.ndarray, colors: np.ndarray, step: Step, *, sample: int = 0
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """The loss and its gradients w.r.t. heights (mm) and colours, in one fused pass per view
        (:func:`vdinv.heightfield.render_views_loss_grad`), with the sub-samples of optimiser step
        ``sample`` (see the class). With ``shading`` the light and the gloss are held at the
        current heights: their gradient is what the views see of the lit faces, and the colours'
        runs back through the gloss and the radiosity."""
        canvas = self.canvas_for(heights)
        shown, light = self._lit(heights, colors)
        shift = jitter_shift(sample) if self.jitter else 0.0
        if self.shading is None or self.shading.ior == 1.0:  # one colour table for every view: one call
            loss, _, gh, gc = render_views_loss_grad(heights, shown[0], self.views, canvas, step, self.targets,
                                                     self.loss_name, self.view_weights,
                                                     lateral_samples=self.lateral_samples, lateral_shift=shift)
        else:
            loss, gh, gc = self._glossy_loss_grad(heights, shown, canvas, step, shift)
        if light is not None:
            gc = light.grad(gc)
            gc = gc if colors.ndim == 4 else gc.sum(axis=2)
        return loss, gh, gc

    def _glossy_loss_grad(self, heights: np.ndarray, shown: list[np.ndarray], canvas: Canvas, step: Step,
                          shift: float) -> tuple[float, np.ndarray, np.ndarray]:
        """:meth:`loss_grad` where every view sees its own colours ``shown``: a fused pass per view,
        its loss weighted by its share of the views' weighted pixels (as
        :func:`vdinv.losses.view_scales` counts them), and the colour gradient taken back through
        each view's :class:`vdinv.gloss.Mirror` to the radiosity (ny, nx, 5, C)."""
        scales = view_scales(self.loss_name, list(self.targets), self.view_weights)
        loss, gh, gb = 0.0, np.zeros(heights.shape), np.zeros(shown[0].shape)
        for view, target, colors, scale in zip(self.views, self.targets, shown, scales):
            part, _, h, c = render_views_loss_grad(heights, colors, (view,), canvas, step, (target,), self.loss_name,
                                                   lateral_samples=self.lateral_samples, lateral_shift=shift)
            share = scale / view_scales(self.loss_name, [target])[0]  # the view's scale among all, over its own
            back = mirror(heights, canvas.pitch_mm, view, self.shading).grad(c.reshape(-1, c.shape[-1]))
            loss, gh, gb = loss + share * part, gh + share * h, gb + share * back.reshape(gb.shape)
        return loss, gh, gb
