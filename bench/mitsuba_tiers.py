"""Mitsuba render cost per view and tier, and how much each tier changes the picture.

    python bench/mitsuba_tiers.py [--spp 64] [--design DESIGN] [--repeats 3] [--json] [SCENE=DESIGN ...]

Timing: the Figure 1 scene's first view at 128x128 and 256x256 px, for each tier, on the given
design (default: a random 64x64 design), ``spp`` samples per pixel; seconds per view (the median of
``--repeats`` renders with fresh seeds) after a warm-up render that compiles the kernels (reported
apart), with the analytic ``box`` render of the same view timed in the same run as the baseline
(the median of as many).

Effect: for each ``SCENE=DESIGN`` pair, the fidelity check's mean analytic-vs-render CIEDE2000
per view for each tier (polyjet-j850 profile), i.e. how far the physical model moves the picture
away from what the analytic model predicts.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _timing import timings

from vdinv.check_stage import check, printed_canvas, settings_for
from vdinv.designs import Design, load
from vdinv.errors import InputError
from vdinv.heightfield import face_colors, render_view
from vdinv.materials import TIERS
from vdinv.printers import load_printer
from vdinv.scenes import Scene, load_scene
from vdinv.steps import Step

ROOT = Path(__file__).resolve().parents[1]
PRINTER = "polyjet-j850"


def median_s(render, repeats: int) -> float:
    """The median time (s) of ``render(k)`` for ``k`` = 1 .. ``repeats``."""
    return float(np.median(timings(render, repeats)))


def timing(design: Design, spp: int, repeats: int) -> list[dict]:
    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_render import render_view as mitsuba_view
    from vdinv.mitsuba_scene import scene_dict

    mi = mitsuba()
    base = load_scene(ROOT / "scenes" / "figure1-rgb.toml")
    printer = load_printer(PRINTER)
    rows = []
    for res in (128, 256):
        view = replace(base.views[0], resolution=(res, res))
        scene = replace(base, views=(view,))
        canvas = printed_canvas(scene, printer)
        analytic = lambda: render_view(design.heights, face_colors(design.render_colors), view.camera(),  # noqa: E731
                                       canvas, Step(name="box"), lateral_samples=base.render.lateral_samples)
        analytic()  # compiles
        analytic_s = median_s(lambda k: analytic(), repeats)
        for tier in TIERS:
            t = time.perf_counter()
            mi_scene = mi.load_dict(scene_dict(design, scene, printer, tier, spp=spp))
            load_s = time.perf_counter() - t
            t = time.perf_counter()
            mitsuba_view(mi_scene, 0, spp, 0)
            first_s = time.perf_counter() - t
            seconds = median_s(lambda k: mitsuba_view(mi_scene, 0, spp, k), repeats)
            rows.append({"tier": tier, "pixels": f"{res}x{res}", "spp": spp, "s_per_view": round(seconds, 3),
                         "s_first_render": round(first_s, 3), "s_scene_load": round(load_s, 3),
                         "s_analytic_box": round(analytic_s, 4), "ratio_to_analytic": round(seconds / analytic_s, 1)})
    return rows


def read_pairs(pairs: list[str]) -> list[tuple[Scene, Design]]:
    """The ``SCENE=DESIGN`` arguments, read before any timing: a scene is a path or the name of a
    shipped scene (``figure1-rgb`` for ``scenes/figure1-rgb.toml``), a design a ``design.npz``."""
    read = []
    for pair in pairs:
        scene_path, sep, design_path = pair.partition("=")
        if not sep or not scene_path or not design_path:
            raise InputError(pair, "expected SCENE=DESIGN (a scene file or shipped scene name, then a design.npz)")
        shipped = ROOT / "scenes" / f"{scene_path}.toml"
        scene = load_scene(shipped if not Path(scene_path).exists() and shipped.is_file() else scene_path)
        read.append((scene, load(design_path)))
    return read


def effect(pairs: list[tuple[Scene, Design]], spp: int) -> list[dict]:
    rows = []
    printer = load_printer(PRINTER)
    for scene, design in pairs:
        for tier in TIERS:
            with tempfile.TemporaryDirectory() as tmp:
                result = check(scene, design, printer, settings_for(scene, tier=tier, spp=spp), Path(tmp),
                               progress=False)
            rows.append({"scene": scene.name, "tier": tier, "spp": spp,
                         "analytic_vs_render_mean": [round(v["analytic_vs_render"]["mean"], 2) for v in result["views"]],
                         "target_vs_render_mean": [round(v["target_vs_render"]["mean"], 2) for v in result["views"]],
                         "target_vs_analytic_mean": [round(v["target_vs_analytic"]["mean"], 2)
                                                     for v in result["views"]],
                         "seconds": round(result["seconds"], 1)})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", nargs="*", metavar="SCENE=DESIGN", help="scenes and designs for the effect table")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--design", help="design for the timing (default: random 64x64)")
    p.add_argument("--repeats", type=int, default=3, help="renders timed per tier and size, their median (default 3)")
    p.add_argument("--json", action="store_true", help="one JSON object per row")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    try:
        design = load(args.design) if args.design else Design(rng.uniform(0, 4, (64, 64)),
                                                               rng.uniform(0, 1, (64, 64, 3)), 0.5)
        pairs = read_pairs(args.pairs)
    except InputError as err:
        print(f"mitsuba_tiers.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    for row in timing(design, args.spp, args.repeats):
        print(json.dumps(row) if args.json else "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    for row in effect(pairs, args.spp):
        print(json.dumps(row) if args.json else "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
