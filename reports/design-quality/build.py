"""Rebuilds reports/design-quality/results.json and its figures: the shipped Figure 1 and Figure 6
scenes designed with per-face and with per-bar colours, scored by the analytic model, and the
geometric bounds of :mod:`vdinv.bounds` for them.

    python reports/design-quality/build.py [--work DIR]

Each design is the scene's own ``[design]`` run (``vdinv design SCENE``); the per-bar variants
change only ``grid.colors``. Scores are mean CIEDE2000 over the object's pixels at the scene's
resolution, and "resolved" scores at RESOLVED_FACTOR times the resolution in each direction (the
pixel-resolved limit the bounds speak of). Takes about 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv.bounds import shared_top_bound, targets_at_tops, top_fraction_bound
from vdinv.design_stage import design
from vdinv.imaging import write_png
from vdinv.io import write_json
from vdinv.predict_stage import predict
from vdinv.scenes import load_scene

HERE = Path(__file__).resolve().parent
SCENES = HERE.parents[1] / "scenes"
RESOLVED_FACTOR = 4


def view_means(metrics: dict) -> list[float]:
    return [round(v["delta_e_2000"]["mean"], 2) for v in metrics["views"]]


def resolved(scene, result, work: Path) -> list[float]:
    """Per-view means at RESOLVED_FACTOR times the resolution (same fields of view)."""
    views = tuple(replace(v, resolution=(v.resolution[0] * RESOLVED_FACTOR, v.resolution[1] * RESOLVED_FACTOR))
                  for v in scene.views)
    return view_means(predict(replace(scene, views=views), result, work))


def figure(scene, result, path: Path) -> None:
    """Targets (top row) over the analytic predictions (bottom row), sRGB previews at twice the size."""
    problem = scene.problem()
    images = problem.render(result.heights, result.render_colors, scene.render.step_function())
    grid = np.concatenate([np.concatenate(problem.targets, 1), np.concatenate(images, 1)], 0)
    write_png(path, grid.repeat(2, axis=0).repeat(2, axis=1))


def figure6_bounds(scene) -> dict:
    """The shared-top bounds of Figure 6: each oblique view against the view from above."""
    problem = scene.problem()
    above = next(i for i, v in enumerate(scene.views) if v.elevation_deg >= 90.0)
    tops = targets_at_tops(scene.views[above].camera(), problem.targets[above], (scene.grid.ny, scene.grid.nx),
                           scene.grid.pitch_mm)
    out = {}
    for i, v in enumerate(scene.views):
        if i == above:
            continue
        f = top_fraction_bound(scene.grid.pitch_mm, scene.grid.max_height_mm, v.elevation_deg)
        b = shared_top_bound(problem.targets[i][0, 0], tops, f)
        out[f"views {i} and {above}"] = {"top_fraction": round(f, 4), "bound": round(b.bound, 2), "lambda": b.lam,
                                         "compromise_top_color": [round(c, 3) for c in b.color]}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, default=None, help="where the design runs go (default: a temporary folder)")
    args = p.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="vdinv-quality-"))
    rows = []
    for name in ("figure1-rgb", "figure6-white-black"):
        for colors in ("faces", "bar"):
            scene = load_scene(SCENES / f"{name}.toml")
            scene = replace(scene, grid=replace(scene.grid, colors=colors))
            t = time.perf_counter()
            result, metrics = design(scene, work / f"{name}-{colors}", progress=False)
            seconds = time.perf_counter() - t
            rows.append({"scene": name, "colors": colors, "steps": scene.design.optimizer.steps,
                         "init": scene.design.init, "loss": scene.design.loss, "seconds": round(seconds, 1),
                         "view_means": view_means(metrics),
                         "resolved_view_means": resolved(scene, result, work / f"{name}-{colors}-resolved")})
            print(json.dumps(rows[-1]), flush=True)
            if colors == "faces":
                figure(scene, result, HERE / f"{name.split('-')[0]}-faces.png")
    f1 = load_scene(SCENES / "figure1-rgb.toml")
    bounds = {"figure1-rgb": {"top_fraction_orthographic_approximation": round(top_fraction_bound(
        f1.grid.pitch_mm, f1.grid.max_height_mm, f1.views[0].elevation_deg), 4)},
        "figure6-white-black": figure6_bounds(load_scene(SCENES / "figure6-white-black.toml"))}
    write_json(HERE / "results.json", {"designs": rows, "bounds": bounds, "resolved_factor": RESOLVED_FACTOR})
    print(json.dumps(bounds, indent=1))


if __name__ == "__main__":
    main()
