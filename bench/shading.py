"""The lit analytic model (``render.shading = "sky"``) as a fidelity check: its cost and agreement
against Mitsuba's check of the same design, measured in the same run.

    python bench/shading.py [--design DESIGN] [--spp 64] [--repeats 3] [--quick] [--json]

On the Figure 1 scene with ``shading = "sky"`` (PolyJet profile, surface tier), for a design (default:
the scene's ridge start with random face colours), the lit analytic images of the printed object
(the check's ``analytic_colors`` and ``analytic_images``: its bled triangles averaged per face, light
traced, radiosity, three views and their masks) are timed against ``vdinv check`` itself (Mitsuba
scene load, white reference and the three renders; its ``seconds``), each the median of
``--repeats`` runs after a warm-up that compiles. Neither side counts the printed object (mesh,
gamut mapping and bleed), which both start from. Agreement: mean CIEDE2000 per view of the
lit model and of the unlit one against the render. ``--quick``: 32 x 32 px views and 8 spp.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from _timing import timings

from vdinv.check_stage import analytic_colors, analytic_images, check, settings_for
from vdinv.colorimetry import delta_e_2000
from vdinv.design_stage import prepare
from vdinv.designs import Design, load
from vdinv.errors import InputError
from vdinv.imaging import read_exr
from vdinv.mitsuba_scene import printed_object
from vdinv.printers import load_printer
from vdinv.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
PRINTER = "polyjet-j850"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--design", help="design.npz of the Figure 1 grid (default: the ridge start, random colours)")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3, help="runs timed per side, their median (default 3)")
    p.add_argument("--quick", action="store_true", help="32 x 32 px views and 8 spp")
    p.add_argument("--json", action="store_true", help="one JSON object")
    args = p.parse_args()
    base = load_scene(ROOT / "scenes" / "figure1-rgb.toml")
    scene = replace(base, render=replace(base.render, shading="sky"))
    spp = 8 if args.quick else args.spp
    if args.quick:
        scene = replace(scene, views=tuple(replace(v, resolution=(32, 32)) for v in scene.views))
    printer = load_printer(PRINTER)
    try:
        if args.design:
            design = load(args.design)
        else:
            heights = prepare(scene).heights
            faces = np.random.default_rng(0).uniform(0.0, 1.0, heights.shape + (5, 3))
            design = Design(heights, faces.mean(axis=2), scene.grid.pitch_mm, face_colors=faces)
    except InputError as err:
        sys.exit(f"bench/shading.py: {err}")
    obj = printed_object(design, printer, "surface")  # what both sides start from
    settings = settings_for(scene, tier="surface", spp=spp)

    def lit(k: int):  # heights moved by k nm, so that the light is traced again every time
        colors, shading = analytic_colors(obj, scene, printer)
        return analytic_images(scene, obj.heights + 1e-6 * k, colors, printer, shading)

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        record = check(scene, design, printer, settings, out, progress=False)  # warm-up: compiles both sides
        renders = [read_exr(out / "views" / f"view_{i}_render.exr") for i in range(len(scene.views))]
        check_s = float(np.median([check(scene, design, printer, replace(settings, seed=k), out / str(k),
                                         progress=False)["seconds"] for k in range(1, args.repeats + 1)]))
    lit_s = float(np.median(timings(lit, args.repeats)))
    unlit, masks = analytic_images(scene, obj.heights, obj.faces, printer)
    row = {"case": f"figure1-rgb, shading sky, {design.heights.shape[1]}x{design.heights.shape[0]} bars",
           "bars": int(design.heights.size), "views": len(scene.views),
           "pixels": f"{scene.views[0].resolution[0]}x{scene.views[0].resolution[1]}", "spp": spp,
           "ms_lit_analytic": round(1e3 * lit_s, 1), "ms_mitsuba_check": round(1e3 * check_s, 1),
           "ratio": round(check_s / lit_s, 1),
           "lit_vs_render_mean": [round(v["analytic_vs_render"]["mean"], 2) for v in record["views"]],
           "unlit_vs_render_mean": [round(float(delta_e_2000(a, r)[m].mean()), 2)
                                    for a, r, m in zip(unlit, renders, masks)]}
    print(json.dumps(row) if args.json else "\n".join(f"{k}: {v}" for k, v in row.items()))


if __name__ == "__main__":
    main()
