"""Rebuilds reports/finetune-figure1/results.json and its figure: what fine-tuning in the
physically based model (issue 6) reaches on the shipped Figure 1 scene, and what holds it back.

    python reports/finetune-figure1/build.py [--work DIR] [--only [NAME ...]]

Every case designs with the analytic model (the scene's own ``[design]`` run, ``vdinv design``),
checks the design on the surface tier at the scene's ``[check]`` samples per pixel, fine-tunes it
with the scene's ``[finetune]`` settings (``vdinv finetune``) and checks the result again. Cases:

- ``profile``: the PolyJet profile as shipped, and three variants of it that switch off its lateral
  colour bleed (``lateral_bleed_mm = 0``), its gloss (``ior = 1``: a plain diffuse body, no
  interface) or both, on the same design;
- ``optimiser``: the shipped profile with the colour step doubled or quadrupled, or 150 iterations
  instead of 90 (does fine-tuning stop early?);
- ``geometry``: other ridge starts of the design stage: two bars wide every 11 bars (the best print
  of the spacings tried), ridges along x (view 1's red walls then face walls that no view sees), and
  ridges twice as far apart (9.5 mm: the floor between two is half seen by view 0 only and half by
  view 2 only, and its walls see more sky), and staircases along the grid's diagonal
  (``ridge_along = "azimuth"`` at 45 degrees: the analytic model's best worst view, but channels
  3.5 mm wide across instead of 4.5);
- ``light``: the analytic model lit by the sky (``render.shading = "sky"``: view factors,
  inter-reflections and the profile's lateral bleed, :mod:`vdinv.shading`), so that the design
  stage sees how dark a wall in a channel prints;
- ``one colour per view`` (``one_colour``): the shipped design with every face in one view's target
  colour, checked, that view's score.

Scores are mean CIEDE2000 over the object's pixels, target against the Mitsuba render (linear RGB
divided by a white diffuser's render under the same sky). ``channel_light`` adds what the shipped
ridges' channels let in by view factors alone. Takes about 30 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv.colorimetry import delta_e_2000
from vdinv.check_stage import check, settings_for
from vdinv.design_stage import design
from vdinv.designs import Design
from vdinv.finetune_stage import finetune
from vdinv.io import write_json
from vdinv.plots import new_figure, save_figure
from vdinv.printers import load_printer
from vdinv.scenes import load_scene

HERE = Path(__file__).resolve().parent
SCENE = HERE.parents[1] / "scenes" / "figure1-rgb.toml"
PRINTER = "polyjet-j850"
ONE_COLOUR = "one colour per view"  # results.json key, and its name for --only


def cases() -> dict[str, dict]:
    """Every case by name: its group, the scene's and the printer's changes (see the docstring)."""
    scene = load_scene(SCENE)
    printer = load_printer(PRINTER)
    ft, ds = scene.finetune, scene.design
    no_bleed = replace(printer, lateral_bleed_mm=0.0)
    no_gloss = replace(printer, surface=replace(printer.surface, ior=1.0))
    return {
        "as profiled": {"group": "profile", "scene": scene, "printer": printer},
        "no lateral bleed": {"group": "profile", "scene": scene, "printer": no_bleed},
        "no gloss": {"group": "profile", "scene": scene, "printer": no_gloss},
        "plain diffuse": {"group": "profile", "scene": scene,
                          "printer": replace(no_bleed, surface=no_gloss.surface)},
        "colour step x2": {"group": "optimiser", "printer": printer,
                           "scene": replace(scene, finetune=replace(ft, lr_color=2 * ft.lr_color))},
        "colour step x4": {"group": "optimiser", "printer": printer,
                           "scene": replace(scene, finetune=replace(ft, lr_color=4 * ft.lr_color))},
        "150 iterations": {"group": "optimiser", "printer": printer,
                           "scene": replace(scene, finetune=replace(ft, iterations=150, color_iterations=150))},
        "ridges 2 bars wide every 11": {"group": "geometry", "printer": printer,
                                        "scene": replace(scene, design=replace(ds, ridge_period=11, ridge_width=2))},
        "ridges along x": {"group": "geometry", "printer": printer,
                           "scene": replace(scene, design=replace(ds, ridge_along="x"))},
        "ridges every 20 bars": {"group": "geometry", "printer": printer,
                                 "scene": replace(scene, design=replace(ds, ridge_period=20))},
        "diagonal ridges": {"group": "geometry", "printer": printer,
                            "scene": replace(scene, design=replace(ds, ridge_along="azimuth", ridge_azimuth_deg=45.0))},
        "designed in sky light": {"group": "light", "printer": printer,
                                  "scene": replace(scene, render=replace(scene.render, shading="sky"))},
    }


def channel_light(gap_mm: float, height_mm: float) -> dict:
    """View factors of a long channel (2D, crossed strings) between two walls ``height_mm`` tall and
    ``gap_mm`` apart, and the CIEDE2000 of a pure primary face lit by the uniform sky alone through
    the channel's opening (its albedo 1 in its own channel, 0 in the others, so the facing faces of
    other primaries return nothing in it): linear RGB relative to the white diffuser, which sees the
    whole sky. The shipped ridges: 4 mm tall, 4.5 mm apart (one bar in every 10 of 0.5 mm)."""
    diagonal = np.hypot(gap_mm, height_mm)
    wall_sky = (height_mm + gap_mm - diagonal) / (2 * height_mm)
    wall_wall = (diagonal - gap_mm) / height_mm
    floor_sky = (diagonal - height_mm) / gap_mm
    primaries = {"green wall (view 0)": (1, wall_sky), "red floor (view 1)": (0, floor_sky),
                 "blue wall (view 2)": (2, wall_sky)}
    scores = {}
    for name, (channel, light) in primaries.items():
        target = np.zeros((1, 3))
        target[0, channel] = 1.0
        scores[name] = round(float(delta_e_2000(target, target * light)[0]), 2)
    return {"gap_mm": gap_mm, "height_mm": height_mm, "wall_to_sky": round(float(wall_sky), 3),
            "wall_to_facing_wall": round(float(wall_wall), 3),
            "wall_to_floor": round(float(1 - wall_sky - wall_wall), 3),
            "floor_to_sky": round(float(floor_sky), 3), "delta_e_sky_light_only": scores}


def means(stats: list[dict], key: str) -> list[float]:
    return [round(v[key]["mean"], 2) for v in stats]


def run_case(name: str, case: dict, work: Path, designs: dict) -> dict:
    """Design (shared between cases with the same design settings), fine-tune, and the scores."""
    scene, printer = case["scene"], case["printer"]
    key = repr((scene.design, scene.render))
    if key not in designs:
        designs[key] = design(scene, work / f"design-{len(designs)}", progress=False)
    result, metrics = designs[key]
    started = time.perf_counter()
    ft = finetune(scene, result, printer, work / ("finetune-" + name.replace(" ", "-")), progress=False)
    return {"group": case["group"],
            "analytic": [round(v["delta_e_2000"]["mean"], 2) for v in metrics["views"]],
            "before": means(ft["views"], "before"), "after": means(ft["views"], "after"),
            "seconds_finetune": round(ft["seconds"], 1), "seconds_total": round(time.perf_counter() - started, 1),
            "iterations": scene.finetune.iterations, "lr_color": scene.finetune.lr_color,
            "lateral_bleed_mm": printer.lateral_bleed_mm, "ior": printer.surface.ior}


def one_colour(work: Path, designs: dict) -> list[float]:
    """View i's mean CIEDE2000 when every face of the shipped design has view i's (solid) target
    colour, one check per view: what the geometry and the light allow each view alone."""
    scene, printer = load_scene(SCENE), load_printer(PRINTER)
    result, _ = designs.get(repr((scene.design, scene.render))) or design(scene, work / "design-one",
                                                                                      progress=False)
    settings = settings_for(scene, tier="surface")
    scores = []
    for i, view in enumerate(scene.views):
        colour = np.asarray(view.target.color, dtype=float)
        faces = np.broadcast_to(colour, result.face_colors.shape).copy()
        one = Design(result.heights, faces[:, :, 0], result.pitch_mm, faces)
        scores.append(round(check(scene, one, printer, settings, work / f"one-colour-{i}",
                                  progress=False)["views"][i]["target_vs_render"]["mean"], 2))
    return scores


def plot(results: dict, path: Path) -> None:
    """Mean CIEDE2000 of the three views before and after fine-tuning, one pair of bars per case."""
    names = list(results)
    before = [np.mean(results[n]["before"]) for n in names]
    after = [np.mean(results[n]["after"]) for n in names]
    fig = new_figure(11, 4)
    ax = fig.add_subplot()
    y = np.arange(len(names))
    ax.barh(y - 0.2, before, 0.4, label="analytic design, rendered")
    ax.barh(y + 0.2, after, 0.4, label="after fine-tuning")
    target = 0.7 * before[names.index("as profiled")] if "as profiled" in names else None
    if target is not None:
        ax.axvline(target, color="k", ls="--", lw=1, label="issue 6's goal (-30%)")
    ax.set(yticks=y, yticklabels=names, xlabel="mean CIEDE2000 of the three views (target vs render)")
    ax.invert_yaxis()
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, help="keep the runs here (default: a temporary folder)")
    parser.add_argument("--only", nargs="*", metavar="NAME",
                        help="rebuild only these cases (none: redraw from the saved results)")
    args = parser.parse_args()
    saved = HERE / "results.json"
    kept = json.loads(saved.read_text()) if args.only is not None else {}
    results, single = kept.get("cases", {}), kept.get(ONE_COLOUR)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        designs: dict = {}
        for name, case in cases().items():
            if args.only is None or name in args.only:
                results[name] = run_case(name, case, work, designs)
                print(name, results[name], flush=True)
        if args.only is None or ONE_COLOUR in args.only:
            single = one_colour(work, designs)
            print(ONE_COLOUR, single, flush=True)
    order = list(cases())
    results = {n: results[n] for n in order if n in results}
    scene = load_scene(SCENE)
    period, pitch = scene.design.ridge_period, scene.grid.pitch_mm
    channel = channel_light((period - scene.design.ridge_width) * pitch, scene.grid.max_height_mm)
    write_json(saved, {"scene": SCENE.name, "printer": PRINTER, "cases": results, ONE_COLOUR: single,
                       "channel": channel})
    plot(results, HERE / "before-after.png")


if __name__ == "__main__":
    main()
