"""Stage: render a design with the analytic model and score it against the scene's targets.

Writes ``DIR/views/view_{i}_target.exr`` and ``view_{i}_predicted.exr`` (linear float32, with PNG
previews) and ``DIR/metrics.json``; CIEDE2000 statistics run over the object's pixels (those whose
area is more than half covered by the design or its base).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv.cameras import frame
from vdinv.colorimetry import delta_e_2000, overall, statistics
from vdinv.design3d import HeightfieldProblem
from vdinv.designs import Design
from vdinv.errors import InputError
from vdinv.heightfield import MASK_SAMPLES, Canvas, eye_obstruction, face_colors, render_view
from vdinv.imaging import write_view
from vdinv.io import withdraw, write_json
from vdinv.scenes import Scene
from vdinv.steps import Step


def check_fits(design: Design, scene: Scene, name: str = "design") -> None:
    """The design must have the scene's grid (bar counts and pitch), and no perspective eye of the
    scene may stand inside one of its bars (a design taller than the scene's ``grid.max_height_mm``
    can reach an eye the scene placed above that height). Errors name the design ``name`` (its file,
    where it came from one)."""
    ny, nx = design.heights.shape
    if (nx, ny) != (scene.grid.nx, scene.grid.ny):
        raise InputError(name, f"has {nx} x {ny} bars, the scene's grid is {scene.grid.nx} x {scene.grid.ny}")
    if not np.isclose(design.pitch_mm, scene.grid.pitch_mm):
        raise InputError(f"{name}: pitch_mm", f"{design.pitch_mm:g} mm, the scene's grid has {scene.grid.pitch_mm:g} mm")
    for i, view in enumerate(v.camera() for v in scene.views):
        if view.projection == "perspective":
            reason = eye_obstruction(design.heights, frame(view, scene.size_mm).back(view.distance_mm), design.pitch_mm)
            if reason is not None:
                raise InputError(f"{name}: heights", f"{reason} (views[{i}]): move the eye out with "
                                                     f"views[{i}].distance_mm or target_mm")


def object_masks(scene: Scene, heights: np.ndarray, base_depth_mm: float | None = None) -> list[np.ndarray]:
    """Per view, the pixels (h, w) more than half covered by the design (``heights``, mm) or its base
    (``base_depth_mm`` deep, mm; None: the scene's ``render.base_depth_mm``), by the analytic ``box``
    model with :data:`MASK_SAMPLES` sub-columns: the pixels every statistic runs over. (Two
    sub-columns count a grid edge through a pixel's centre as exactly half covered.)"""
    depth = scene.render.base_depth_mm if base_depth_mm is None else base_depth_mm
    cover = Canvas(pitch_mm=scene.grid.pitch_mm, base_color=(1.0,), base_depth_mm=depth, background=(0.0,))
    ones = np.ones(heights.shape + (1,))
    masks = [render_view(heights, ones, v.camera(), cover, Step(name="box"), lateral_samples=MASK_SAMPLES)[..., 0] > 0.5
             for v in scene.views]
    for i, mask in enumerate(masks):
        if not mask.any():
            raise scene.named(InputError(f"views[{i}]", "no pixel of this view sees the grid: frame it with "
                                                        "target_mm, extent_mm (orthographic) or distance_mm and "
                                                        "fov_deg (perspective), or a larger resolution"))
    return masks


def check_framing(scene: Scene) -> None:
    """Raise :func:`object_masks`' error, naming the view, unless every view sees the grid."""
    object_masks(scene, np.zeros((scene.grid.ny, scene.grid.nx)))


def score(scene: Scene, images: list[np.ndarray], targets: tuple[np.ndarray, ...],
          masks: list[np.ndarray]) -> dict:
    """``metrics.json``: per view the MSE (linear RGB, over all the view's pixels, as the design loss
    counts them) and the CIEDE2000 statistics over the object's pixels (``masks``), then the mean
    and worst view."""
    views = []
    for i, (img, tgt, mask) in enumerate(zip(images, targets, masks)):
        de = delta_e_2000(tgt, img)
        views.append({"index": i, "mse": float(np.mean((img - tgt) ** 2)), "delta_e_2000": statistics(de, mask),
                      "object_pixels": int(mask.sum())})
    return {"views": views, "overall": overall([v["delta_e_2000"]["mean"] for v in views])}


def predict(scene: Scene, design: Design, out: Path, step: Step | None = None, *,
            problem: HeightfieldProblem | None = None) -> dict:
    """Render every view, write the view images and ``metrics.json``, return the metrics.

    ``problem`` is the scene's (``scene.problem()``) when the caller has it already: its targets are
    then not read again."""
    check_fits(design, scene)
    problem = problem or scene.problem()  # reads the targets: bad input stops before the folder is touched
    withdraw(out / "metrics.json", "views/view_*_target.*", "views/view_*_predicted.*")
    masks = object_masks(scene, design.heights)
    if scene.grid.colors == "faces" and design.face_colors is None:
        design = replace(design, face_colors=face_colors(design.colors))
    step = step or scene.render.step_function()
    images = problem.render(design.heights, design.render_colors, step)
    for i, (img, tgt) in enumerate(zip(images, problem.targets)):
        meta = {"scene": scene.name, "view": i, "step": step.name}
        write_view(out / "views" / f"view_{i}_target", tgt, meta)
        write_view(out / "views" / f"view_{i}_predicted", img, meta)
    metrics = score(scene, images, problem.targets, masks)
    write_json(out / "metrics.json", metrics)
    return metrics
