"""Rebuilds reports/design-quality/results.json and its figures: the shipped Figure 1 and Figure 6
scenes designed with per-face and with per-bar colours, scored by the analytic model, and the
geometric bounds of :mod:`vdinv.bounds` for them (``vdinv bounds``).

    python reports/design-quality/build.py [--work DIR]

Each design is the scene's own ``[design]`` run (``vdinv design SCENE``); the per-bar variants
change only ``grid.colors``, and Figure 1's orthographic counterpart only its views (orthographic,
as wide as the perspective image at its target), the case the opposite-view bound covers, and its
fan and diagonal variants only the ridge start (``ridge_along = "view"`` along view 1's rays, or
``ridge_along = "azimuth"`` at 45 degrees: staircases along the grid's diagonal), then also view 1's
weight, and staircases at 34 degrees every 9 bars, also with weights on the views (the lowest
worst views found, session 21). Also the shipped Figure 1 designed with fixed sub-samples
(``design.jitter = false``), and the scene on 0.125 mm bars (``scenes/figure1-rgb-fine.toml``).
Scores are mean CIEDE2000 over the object's pixels at the scene's resolution with its
``render.lateral_samples``, "converged" at that resolution with CONVERGED_SAMPLES sub-columns per
pixel (what the pixels show, whatever sample columns the design saw), and "resolved" scores at
RESOLVED_FACTOR times the resolution in each direction (the pixel-resolved limit the bounds speak
of). Took 12 minutes on 2 cores while tests shared them (the rebuild before the converged scores).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv.bounds import shadow_envelope
from vdinv.bounds_stage import scene_bounds
from vdinv.colorimetry import delta_e_2000
from vdinv.design_stage import design
from vdinv.designs import Design
from vdinv.imaging import to_srgb8
from vdinv.io import write_json
from vdinv.plots import new_figure, save_figure
from vdinv.predict_stage import predict
from vdinv.scenes import load_scene

HERE = Path(__file__).resolve().parent
SCENES = HERE.parents[1] / "scenes"
RESOLVED_FACTOR = 4
CONVERGED_SAMPLES = 32  # sub-columns per pixel of the converged scores (64: the fine design's within 0.01)
VIEW1_WEIGHT = 1.5  # view 1's weight in the weighted fan and diagonal variants
STAIRCASE_WEIGHTS = (0.65, 1.1, 1.0)  # the views' weights in the weighted staircases at 34 degrees
FIGURES = {"figure1-rgb": "figure1-faces.png", "figure6-white-black": "figure6-faces.png",
           "figure1-rgb-fan": "figure1-fan-faces.png", "figure1-rgb-diagonal": "figure1-diagonal-faces.png",
           "figure1-rgb-staircases-34": "figure1-staircases-34-faces.png", "figure1-rgb-fine": "figure1-fine-faces.png"}


def view_means(metrics: dict) -> list[float]:
    return [round(v["delta_e_2000"]["mean"], 2) for v in metrics["views"]]


def resolved(scene, result, work: Path) -> list[float]:
    """Per-view means at RESOLVED_FACTOR times the resolution (same fields of view)."""
    views = tuple(replace(v, resolution=(v.resolution[0] * RESOLVED_FACTOR, v.resolution[1] * RESOLVED_FACTOR))
                  for v in scene.views)
    return view_means(predict(replace(scene, views=views), result, work))


def converged(scene, result, work: Path) -> list[float]:
    """Per-view means at the scene's resolution with CONVERGED_SAMPLES sub-columns per pixel."""
    return view_means(predict(replace(scene, render=replace(scene.render, lateral_samples=CONVERGED_SAMPLES)),
                              result, work))


def figure(scene, result, means: list[float], path: Path) -> None:
    """Each view's target (top row) over the design's analytic prediction (bottom row), sRGB, each
    labelled with its view and the prediction with its mean CIEDE2000 over the object."""
    problem = scene.problem()
    images = problem.render(result.heights, result.render_colors, scene.render.step_function())
    fig = new_figure(2.4 * len(images), 5.2)
    axes = fig.subplots(2, len(images), squeeze=False)
    for i, (view, target, image) in enumerate(zip(scene.views, problem.targets, images, strict=True)):
        for ax, picture, title in ((axes[0, i], target, f"view {i} (azimuth {view.azimuth_deg:g}°): target"),
                                   (axes[1, i], image, f"view {i}: prediction\nmean CIEDE2000 {means[i]:.2f}")):
            ax.imshow(to_srgb8(picture), interpolation="nearest")
            ax.set_title(title, fontsize=9)
            ax.set_axis_off()
    save_figure(fig, path)


def opposite_view_figure(path: Path, rows: list[tuple[str, np.ndarray]], pitch: float, elevation: float) -> None:
    """One panel per row of bars: the bars, their shadow envelope ``g`` for two opposite views at
    ``elevation`` (A on the left, looking right), and the tops both views see (where ``g`` meets them)."""
    fig = new_figure(9.0, 1.9 * len(rows))
    for ax, (title, row) in zip(np.atleast_1d(fig.subplots(len(rows), 1)), rows):
        x = np.linspace(0.0, row.size * pitch, 40 * row.size + 1)
        g = shadow_envelope(row, pitch, elevation, elevation, x)
        bar = row[np.minimum((x / pitch).astype(int), row.size - 1)]
        ax.bar(np.arange(row.size) * pitch, row, width=pitch, align="edge", color="#bbbbbb", edgecolor="#888888",
               linewidth=0.4, label="bars")
        ax.plot(x, g, color="#2060c0", linewidth=1.0, label="shadow envelope g")
        ax.plot(x, np.where(np.isclose(g, bar, rtol=0.0, atol=1e-12), bar, np.nan), color="#e07000", linewidth=3.0,
                label="tops both views see")
        ax.set_title(title, fontsize=9)
        ax.set_xlim(0.0, row.size * pitch)
        ax.set_ylim(0.0, 1.5 * max(float(row.max()), pitch))  # room for the legend above the bars
        ax.set_ylabel("mm", fontsize=8)
        ax.tick_params(labelsize=7)
    ax.set_xlabel("along the row (mm): view A looks from the left, view C from the right", fontsize=8)
    ax.legend(fontsize=7, loc="upper right", ncols=3)
    save_figure(fig, path)


ATTAINING_FACTOR = 32  # the attaining design's resolution factor: its top edges' mixed pixels fade slowly


def attaining_design(scene, work: Path) -> dict:
    """Figure 6's white and black views scored for a design that attains the opposite-view bound:
    one-bar fins every 17 bars from bar 6 (the far ends' shadow lines 1 mm high), grey tops at the
    white-black compromise (L* 50), white -x walls and black +x walls, and the floor white where
    only view 0 sees it and black where only view 1 does. Rendered at ATTAINING_FACTOR times the
    resolution, the resolved limit."""
    n, k_h = scene.grid.nx, scene.grid.max_height_mm
    fins = np.arange(6, n, 17)
    heights = np.zeros((scene.grid.ny, n))
    heights[:, fins] = k_h
    levels = np.linspace(0.0, 1.0, 10001)[:, None] * np.ones(3)
    grey = levels[int(np.argmin(delta_e_2000(np.ones_like(levels), levels)
                                + delta_e_2000(np.zeros_like(levels), levels)))]
    white = np.zeros(n, dtype=bool)
    white[:fins[0]] = True
    for f in fins:
        white[f + 9:f + 17] = True  # beyond view 1's shadow (4 mm) and within view 0's sight
    faces = np.zeros((scene.grid.ny, n, 5, 3))
    faces[:, white] = 1.0
    faces[:, fins, 0], faces[:, fins, 1], faces[:, fins, 2] = grey, 1.0, 0.0
    design = Design(heights, faces[:, :, 0], scene.grid.pitch_mm, faces)
    means = []
    for i, v in enumerate(scene.views[:2]):  # one at a time: both at once are more pixels than a scene takes
        alone = replace(scene, views=(replace(v, resolution=(v.resolution[0] * ATTAINING_FACTOR,
                                                             v.resolution[1] * ATTAINING_FACTOR)),))
        means += view_means(predict(alone, design, work / f"view_{i}"))
    return {"fins_at_bars": fins.tolist(), "top_color": [round(float(x), 4) for x in grey],
            "resolution_factor": ATTAINING_FACTOR, "view_means": means}


def orthographic_counterpart(scene):
    """The scene with each perspective view made orthographic, as wide as its image at the target."""
    views = tuple(replace(v, projection="orthographic", distance_mm=None, fov_deg=None,
                          extent_mm=2.0 * v.distance_mm * math.tan(math.radians(v.fov_deg) / 2.0))
                  for v in scene.views)
    return replace(scene, views=views)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, default=None, help="where the design runs go (default: a temporary folder)")
    args = p.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="vdinv-quality-"))
    rows, designs = [], {}
    f1 = load_scene(SCENES / "figure1-rgb.toml")
    variants = [(name, colors, load_scene(SCENES / f"{name}.toml"))
                for name in ("figure1-rgb", "figure6-white-black") for colors in ("faces", "bar")]
    variants.append(("figure1-rgb-orthographic", "faces", orthographic_counterpart(f1)))
    variants.append(("figure1-rgb-fixed-samples", "faces", replace(f1, design=replace(f1.design, jitter=False))))
    variants.append(("figure1-rgb-fine", "faces", load_scene(SCENES / "figure1-rgb-fine.toml")))
    starts = {"fan": replace(f1.design, ridge_along="view", ridge_view=1),
              "diagonal": replace(f1.design, ridge_along="azimuth", ridge_azimuth_deg=45.0)}
    for start, spec in starts.items():
        scene = replace(f1, design=spec)
        variants.append((f"figure1-rgb-{start}", "faces", scene))
        variants.append((f"figure1-rgb-{start}-weighted", "faces",
                         replace(scene, views=tuple(replace(v, weight=VIEW1_WEIGHT if i == 1 else v.weight)
                                                    for i, v in enumerate(scene.views)))))
    # staircases at 34 degrees every 9 bars: the lowest worst view of the azimuths (25 to 60
    # degrees) and periods (8 to 11) tried in session 21
    staircases = replace(f1, design=replace(f1.design, ridge_along="azimuth", ridge_azimuth_deg=34.0, ridge_period=9))
    variants.append(("figure1-rgb-staircases-34", "faces", staircases))
    variants.append(("figure1-rgb-staircases-34-weighted", "faces",  # view 0, the best, gives some of its weight
                     replace(staircases, views=tuple(replace(v, weight=w)
                                                     for v, w in zip(staircases.views, STAIRCASE_WEIGHTS)))))
    for name, colors, scene in variants:
        scene = replace(scene, grid=replace(scene.grid, colors=colors))
        t = time.perf_counter()
        result, metrics = design(scene, work / f"{name}-{colors}", progress=False)
        seconds = time.perf_counter() - t
        designs[name, colors] = (scene, result)
        rows.append({"scene": name, "colors": colors, "steps": scene.design.optimizer.steps,
                     "init": scene.design.init, "loss": scene.design.loss, "seconds": round(seconds, 1),
                     "view_means": view_means(metrics),
                     "converged_view_means": converged(scene, result, work / f"{name}-{colors}-converged"),
                     "resolved_view_means": resolved(scene, result, work / f"{name}-{colors}-resolved")})
        print(json.dumps(rows[-1]), flush=True)
        if colors == "faces" and name in FIGURES:
            figure(scene, result, rows[-1]["view_means"], HERE / FIGURES[name])
    f6_scene, f6 = designs["figure6-white-black", "faces"]
    ortho_scene, ortho = designs["figure1-rgb-orthographic", "faces"]
    bounds = {"figure6-white-black": {**scene_bounds(f6_scene, f6.heights),
                                      "attaining design": attaining_design(f6_scene, work / "attaining")},
              "figure1-rgb-orthographic": scene_bounds(ortho_scene, ortho.heights),
              "figure1-rgb seen orthographically": scene_bounds(ortho_scene,
                                                                designs["figure1-rgb", "faces"][1].heights)}
    fins = np.zeros(f6_scene.grid.nx)
    fins[4::17] = f6_scene.grid.max_height_mm  # the spacing that attains the least shared share at 45 degrees
    opposite_view_figure(HERE / "opposite-views.png",
                         [("one-bar fins every 17 bars: shared tops take the least possible share (45 deg)", fins),
                          ("Figure 6's per-face design, row 32 (views 0 and 1, 45 deg)", f6.heights[32])],
                         f6_scene.grid.pitch_mm, f6_scene.views[0].elevation_deg)
    write_json(HERE / "results.json", {"designs": rows, "bounds": bounds, "resolved_factor": RESOLVED_FACTOR})
    print(json.dumps(bounds, indent=1))


if __name__ == "__main__":
    main()
