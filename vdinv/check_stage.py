"""Stage: the pre-print fidelity check. Render the printable design in Mitsuba under the printer
material model and score it against the targets and the analytic model.

Writes, for each view ``i`` in scene order, into ``DIR/views/``:

- ``view_{i}_render.exr`` (+ ``.png``): the Mitsuba render, linear RGB, divided by the white
  reference and over the scene's background;
- ``view_{i}_analytic.exr`` (+ ``.png``): the analytic ``box`` model of the same printed object
  (heights snapped to layers, colours mapped into the printer's gamut, the printer's base plate;
  with the scene's ``render.shading = "sky"`` and a tier other than ``albedo``, every face lit by
  the sky, :mod:`vdinv.shading`; in the ``surface`` tier in the colours of its printed triangles
  and with the tier's gloss, :mod:`vdinv.gloss`: :func:`analytic_colors`);
- ``view_{i}_target_gamut.exr`` (+ ``.png``): the target mapped into the printer's gamut;
- ``view_{i}_delta_e.exr``: per-pixel CIEDE2000 of target vs render (one channel ``Y``), and
  ``view_{i}_delta_e_analytic.exr`` (analytic vs render);
- ``view_{i}_mask.png``: the object's pixels, over which the statistics run (white; black elsewhere);

and ``DIR/check.json``::

    {"views": [{"index": i, "pass": bool, "target_vs_render": S, "target_vs_analytic": S,
                "analytic_vs_render": S, "gamut_target_vs_render": S, "render_noise": S | null,
                "spp": n, "seconds": t}],
     "overall": {"target_vs_render": O, ...}, "pass": bool, "tier": ..., "spp": n, "seed": k,
     "printer": ..., "variant": ...,
     "thresholds": {"max_mean_delta_e": ..., "max_p95_delta_e": ...}, "seconds": t, "key": k,
     "scene": name, "views_key": v}

with ``S = {"mean", "median", "p95", "max", "frac_over_3"}`` of CIEDE2000 over the object's pixels,
``O = {"mean_delta_e_2000", "worst_view_mean_delta_e_2000"}`` the mean and the largest of the
views' means for each of the four comparisons, and ``key`` the hash of what the check rendered
(:func:`check_key`); ``views_key`` is the hash of the cameras and targets alone (:func:`views_key`),
equal for two checks that compare view by view whatever designs, printers and tiers they checked.
A view passes when its target-vs-render mean and 95th percentile are within the thresholds.

``render_noise`` is the CIEDE2000 between the renders of the view's even and odd passes
(:class:`vdinv.mitsuba_render.Render`), each of half the samples, over the object's pixels:
the Monte Carlo noise of the check itself. Where the difference is small, the whole render's own
noise is about half of it, and a target-vs-render mean well above it is the print's, not the
samples'. It is ``null`` for a check of one pass (``spp = 1``), and ``overall`` has its summary
when every view has one. With ``check.max_noise`` a view whose noise is larger (or unmeasured) is
rendered again with the samples that :func:`enough_spp` expects to bring it there, until it is, or
the view has :data:`vdinv.scenes.MAX_CHECK_SPP` samples, its white reference too. Each further
render goes on from the whole pairs of passes of the one before, and equals a render of that many
samples from scratch, so the view's record is what a check at that many samples gives; each
view's ``spp`` says how many it was scored with (the top-level ``spp`` is the check's first).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vdinv import __version__
from vdinv.colorimetry import STAT_KEYS, delta_e_2000, overall, statistics
from vdinv.config import array_digest, digest, source_digest
from vdinv.designs import Design
from vdinv.gamut import gamut_map
from vdinv.gloss import glossy_faces
from vdinv.heightfield import Canvas, render_view
from vdinv.imaging import write_exr, write_png, write_view
from vdinv.errors import InputError
from vdinv.io import folder_lock, read_json, withdraw, write_json
from vdinv.predict_stage import check_fits, object_masks
from vdinv.printers import Printer
from vdinv.scenes import MAX_CHECK_SPP, CheckSpec, DesignSpec, FinetuneSpec, Scene
from vdinv.shading import SkyShading, lit_faces
from vdinv.steps import Step

if TYPE_CHECKING:
    from vdinv.mitsuba_render import Render
    from vdinv.mitsuba_scene import PrintedObject

CHECK_IMAGES = ("render", "analytic", "target_gamut", "delta_e", "delta_e_analytic", "mask")  # view_{i}_<kind>.*
PAIRS = ("target_vs_render", "target_vs_analytic", "analytic_vs_render", "gamut_target_vs_render")


def check_files(views: int) -> tuple[str, ...]:
    """The files a check of ``views`` views writes, relative to its folder (``check.json`` first)."""
    return ("check.json", *(f"views/view_{i}_{kind}.{'png' if kind == 'mask' else 'exr'}"
                            for i in range(views) for kind in CHECK_IMAGES))


def _number(value: object) -> bool:
    """A finite JSON number (Python's json reads NaN and Infinity, which strict readers refuse)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_problem(data: dict, white_levels: bool) -> str | None:
    """What a ``check.json`` lacks of what :func:`check` writes (the white levels only if
    ``white_levels``), or None."""
    views = data.get("views")
    if not isinstance(data.get("pass"), bool):
        return "'pass' is not true or false"
    if not isinstance(views, list) or not views:
        return "'views' is not a non-empty list"
    for i, v in enumerate(views):
        if not isinstance(v, dict) or v.get("index") != i or not isinstance(v.get("pass"), bool):
            return f"views[{i}] lacks its index {i} or its pass"
        for pair in PAIRS:
            stats = v.get(pair)
            if not isinstance(stats, dict) or not all(_number(stats.get(k)) for k in STAT_KEYS):
                return f"views[{i}].{pair} lacks a number among {', '.join(STAT_KEYS)}"
        white = v.get("white_level")
        if white_levels and not (isinstance(white, list) and len(white) == 3
                                 and all(_number(w) and w > 0 for w in white)):
            return f"views[{i}].white_level is not three positive numbers"
    return None


def read_check(path: Path, *, white_levels: bool = False) -> dict | None:
    """A ``check.json`` (see the module docstring), ``None`` when there is no such file;
    :class:`InputError` naming the file when it lacks what a check writes (with ``white_levels``,
    also each view's white level, which fine-tuning divides by)."""
    data = read_json(path)
    problem = None if data is None else _check_problem(data, white_levels)
    if problem is not None:
        raise InputError(str(path), f"not a complete vdinv check.json: {problem}")
    return data


NOISE_MARGIN = 0.9  # enough_spp aims this far below its target, so that one more render usually suffices


def enough_spp(spp: int, noise: float | None, target: float) -> int:
    """The samples per pixel that should bring a view's ``render_noise`` mean ``noise`` at ``spp``
    below ``target``, since the noise falls as ``1 / sqrt(spp)``: ``spp (noise / (0.9 target))^2``
    in whole pairs of passes of :data:`vdinv.mitsuba_render.PASS_SPP` (multiples of 32, so that the
    render goes on from the whole pairs of the one at ``spp``), at least 1.5 times ``spp`` (twice
    where ``noise`` is None: a render of one pass), at most :data:`vdinv.scenes.MAX_CHECK_SPP`."""
    from vdinv.mitsuba_render import PASS_SPP

    wanted = 2 * spp if noise is None else max(1.5 * spp, spp * (noise / (NOISE_MARGIN * target)) ** 2)
    return min(MAX_CHECK_SPP, 2 * PASS_SPP * math.ceil(wanted / (2 * PASS_SPP)))


def samples_text(result: dict) -> str:
    """The samples per pixel a ``check.json``'s views were scored with: ``"N spp"``, or
    ``"N-M spp"`` where ``check.max_noise`` rendered some views with more."""
    spp = sorted({v.get("spp", result["spp"]) for v in result["views"]})
    return f"{spp[0]} spp" if len(spp) == 1 else f"{spp[0]}-{spp[-1]} spp"


def noise_mean(view: dict) -> float | None:
    """A ``check.json`` view's mean ``render_noise``, None where it has none."""
    return (view.get("render_noise") or {}).get("mean")


def _noise_or_zero(view: dict) -> float:
    """:func:`noise_mean`, 0 where the view has none (for comparisons)."""
    return noise_mean(view) or 0.0


def _views_text(views: list[dict]) -> str:
    """``"view 2"`` or ``"views 0, 1"``: the indices of ``check.json`` views."""
    return f"view {views[0]['index']}" if len(views) == 1 else f"views {', '.join(str(v['index']) for v in views)}"


def noise_note(result: dict, remedy: str, bound: str) -> str | None:
    """A sentence on the views of a ``check.json`` whose verdict the render noise could decide,
    naming ``remedy`` (how to raise the samples) and ``bound`` (how to set ``check.max_noise``), or
    None when there are none. The render's own noise is about half its ``render_noise`` mean, and
    raises its target-vs-render mean by up to that much where the print is faithful. So a view
    whose noise reaches the mean threshold could fail on noise alone, as could a view that fails
    the mean threshold by at most half its noise. The note suggests the samples per pixel
    (:func:`enough_spp`) that would bring the noise of the first kind of view to half the
    threshold and that of the second kind to twice its excess over the threshold, the most that
    one of its views needs."""
    limit = result["thresholds"]["max_mean_delta_e"]
    reach = [v for v in result["views"] if _noise_or_zero(v) >= limit]
    close = [v for v in result["views"]
             if v not in reach and limit < v["target_vs_render"]["mean"] <= limit + _noise_or_zero(v) / 2.0]
    if not (reach or close):
        return None
    goals = [(v, limit / 2.0) for v in reach] + [(v, 2.0 * (v["target_vs_render"]["mean"] - limit)) for v in close]
    needed = max(enough_spp(v.get("spp", result["spp"]), noise_mean(v), goal) for v, goal in goals)
    parts = []
    if reach:
        spp = max(reach, key=_noise_or_zero).get("spp", result["spp"])
        parts.append(f"In {_views_text(reach)} the render noise reaches the mean threshold ({limit:g}) at {spp} spp: "
                     "the render's own noise, about half of it, takes at least half of what a view may score, so a "
                     "faithful print could fail on noise alone")
    if close:
        parts.append(f"{'in' if reach else 'In'} {_views_text(close)} the mean exceeds the threshold ({limit:g}) by at "
                     "most half the render noise, about the render's own noise, so the print may be faithful")
    return (f"{'; '.join(parts)}; raise {remedy} to about {needed} (the noise falls as 1/sqrt(spp)), or bound the "
            f"noise with {bound}.")


def check_key(scene: Scene, design: Design, printer: Printer, settings: CheckSpec) -> str:
    """A hash of everything that determines a check's results: the scene but for how its design is
    made and fine-tuned (its ``[design]`` and ``[finetune]`` tables), the design, the printer, the
    check's settings and the code (a fine-tuning reuses a before check only of its own key)."""
    rendered = replace(scene, design=DesignSpec(), finetune=FinetuneSpec())
    return digest(rendered.identity(), design.digest(), printer, settings, __version__, source_digest())


def views_key(scene: Scene, targets: list[np.ndarray]) -> str:
    """A hash of what ``scene``'s views show and ask for: each camera (:class:`vdinv.cameras.View`)
    and its target image ``targets`` (linear RGB, as :meth:`vdinv.scenes.Scene.targets` gives them)."""
    return array_digest(digest([v.camera() for v in scene.views]).encode(), targets)


def settings_for(scene: Scene, *, tier: str | None = None, spp: int | None = None,
                 max_noise: float | None = None) -> CheckSpec:
    """The scene's ``[check]`` settings with the command line's overrides (validated again)."""
    return replace(scene.check, tier=tier or scene.check.tier, spp=scene.check.spp if spp is None else spp,
                   max_noise=scene.check.max_noise if max_noise is None else max_noise)


def printed_canvas(scene: Scene, printer: Printer) -> Canvas:
    """The analytic model's canvas of the printed object: the printer's plate (its thickness; its
    sides continue the border bars' outer walls, as :mod:`vdinv.mesh` prints them) and the scene's
    background."""
    return Canvas(pitch_mm=scene.grid.pitch_mm, base_color=tuple(printer.base_color),
                  base_depth_mm=printer.base_thickness_mm, plate_sides="walls",
                  background=tuple(scene.render.background))


def analytic_colors(obj: PrintedObject, scene: Scene, printer: Printer) -> tuple[np.ndarray, SkyShading | None]:
    """The face colours (ny, nx, 5, 3), linear RGB, and the light with which the check's analytic
    images show the printed object ``obj`` in its tier: its faces' own colours, unlit and matte, in
    the ``albedo`` tier or where the scene has no ``render.shading``. Else lit by the sky
    (:func:`vdinv.shading.lit_faces`): in the ``surface`` tier with the colours of its bled
    triangles averaged per face (:meth:`PrintedObject.face_means`), so that the light adds no bleed
    of its own, and with the tier's gloss (:mod:`vdinv.gloss`); in the ``volume`` tier, whose render
    has no bleed, with the profile's lateral bleed over the faces' centres, standing in for its
    subsurface blur, and matte (its dielectric boundary's reflection is not modelled)."""
    shading = scene.sky_shading(printer) if obj.tier != "albedo" else None
    if shading is None:
        return obj.faces, None
    if obj.tier == "surface":
        return obj.face_means(), replace(shading, bleed_mm=0.0)
    return obj.faces, replace(shading, ior=1.0)


def analytic_images(scene: Scene, heights: np.ndarray, colors: np.ndarray, printer: Printer,
                    shading: SkyShading | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The analytic ``box`` images of the printed object (snapped ``heights``, mm; ``colors`` per
    face, linear RGB; with ``shading``, albedos that the sky lights, each view's faces with the
    gloss of :func:`vdinv.gloss.glossy_faces`) on the printer's plate, and each view's object mask
    (pixels more than half covered)."""
    canvas = printed_canvas(scene, printer)
    pitch, n = scene.grid.pitch_mm, scene.render.lateral_samples
    lit = colors if shading is None else lit_faces(heights, pitch, shading, colors)
    images = []
    for v in (spec.camera() for spec in scene.views):
        shown = lit if shading is None else glossy_faces(heights, pitch, lit, v, shading)
        images.append(render_view(heights, shown, v, canvas, Step(name="box"), lateral_samples=n))
    return images, object_masks(scene, heights, printer.base_thickness_mm)


def _view_record(i: int, target: np.ndarray, gamut_target: np.ndarray, analytic: np.ndarray, render: np.ndarray,
                 mask: np.ndarray, settings: CheckSpec, out: Path, meta: dict) -> dict:
    maps = {"target_vs_render": delta_e_2000(target, render), "target_vs_analytic": delta_e_2000(target, analytic),
            "analytic_vs_render": delta_e_2000(analytic, render),
            "gamut_target_vs_render": delta_e_2000(gamut_target, render)}
    views = out / "views"
    write_exr(views / f"view_{i}_delta_e.exr", maps["target_vs_render"].astype(np.float32), meta)
    write_exr(views / f"view_{i}_delta_e_analytic.exr", maps["analytic_vs_render"].astype(np.float32), meta)
    write_png(views / f"view_{i}_mask.png", np.repeat(mask[..., None], 3, axis=-1).astype(np.float64))
    record = {"index": i}
    record.update({k: statistics(maps[k], mask) for k in PAIRS})
    s = record["target_vs_render"]
    record["pass"] = bool(s["mean"] <= settings.max_mean_delta_e and s["p95"] <= settings.max_p95_delta_e)
    record["object_pixels"] = int(mask.sum())
    return record


def _render_noise(rendered: Render, white: np.ndarray, background: np.ndarray, mask: np.ndarray,
                  view: str) -> dict | None:
    """The statistics over ``mask`` of the CIEDE2000 between the white-normalised renders of the
    alternate passes of ``rendered`` (:attr:`Render.halves`), None for a render of one pass."""
    from vdinv.mitsuba_render import normalised

    if rendered.halves is None:
        return None
    return statistics(delta_e_2000(*(normalised(h, white, background, view) for h in rendered.halves)), mask)


def check(scene: Scene, design: Design, printer: Printer, settings: CheckSpec, out: Path, *,
          progress: bool = True) -> dict:
    """Render, score and write everything listed in the module docstring; returns ``check.json``."""
    from tqdm import tqdm

    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_render import normalised, passes, render_view as mitsuba_view, white_level
    from vdinv.mitsuba_scene import object_dict, printed_object, reach, white_reference_dict

    check_fits(design, scene)
    targets = scene.targets()
    obj = printed_object(design, printer, settings.tier)  # refuses unprintable designs before any output
    started = time.perf_counter()
    colors, shading = analytic_colors(obj, scene, printer)
    analytic, masks = analytic_images(scene, obj.heights, colors, printer, shading)  # (a view that sees nothing)
    with folder_lock(out, "vdinv check"):  # two checks at once would mix their files
        withdraw(out / "check.json", *(f"views/view_*_{kind}.*" for kind in CHECK_IMAGES))
        mi = mitsuba()
        mi_scene = mi.load_dict(object_dict(obj, scene, printer, spp=settings.spp))
        white_scene = mi.load_dict(white_reference_dict(scene, settings.tier, reach(scene, float(obj.heights.max()),
                                                                                    printer.base_thickness_mm),
                                                        spp=settings.spp))
        background = np.asarray(scene.render.background)
        with tqdm(total=2 * len(scene.views) * passes(settings.spp), desc=f"check {scene.name} ({settings.tier})",
                  unit="pass", disable=not progress) as bar:
            def tick() -> None:
                bar.update(1)

            views = []
            for i, (target, mask) in enumerate(zip(targets, masks)):
                t0 = time.perf_counter()
                def render_at(spp: int, earlier: tuple = (None, None)) -> tuple:
                    """The white reference's render, its level, the render and its noise of view ``i``
                    at ``spp``, as a check at that spp renders them, going on from the ``earlier``
                    renders of the white reference and of the view with fewer samples."""
                    white_render = mitsuba_view(white_scene, i, spp, settings.seed, on_pass=tick, resume=earlier[0])
                    white = white_level(white_render, mask, f"views[{i}]")
                    rendered = mitsuba_view(mi_scene, i, spp, settings.seed, on_pass=tick, resume=earlier[1])
                    return white_render, white, rendered, _render_noise(rendered, white, background, mask,
                                                                        f"views[{i}]")

                spp = settings.spp
                white_render, white, rendered, noise = render_at(spp)
                while settings.max_noise and spp < MAX_CHECK_SPP and (noise is None
                                                                      or noise["mean"] > settings.max_noise):
                    spp = enough_spp(spp, None if noise is None else noise["mean"], settings.max_noise)
                    bar.total += passes(spp, white_render) + passes(spp, rendered)
                    bar.refresh()
                    white_render, white, rendered, noise = render_at(spp, (white_render, rendered))
                render = normalised(rendered, white, background, f"views[{i}]")
                meta = {"scene": scene.name, "view": i, "spp": spp, "variant": mi.variant(),
                        "seed": settings.seed, "tier": settings.tier, "printer": printer.name}
                gamut_target = gamut_map(target, printer.primaries)
                write_view(out / "views" / f"view_{i}_render", render, meta)
                write_view(out / "views" / f"view_{i}_analytic", analytic[i], meta)
                write_view(out / "views" / f"view_{i}_target_gamut", gamut_target, meta)
                record = _view_record(i, target, gamut_target, analytic[i], render, mask, settings, out, meta)
                record["render_noise"] = noise
                record["spp"] = spp
                record["white_level"] = [float(v) for v in white]
                record["seconds"] = time.perf_counter() - t0
                views.append(record)
        noises = [v["render_noise"] for v in views]
        summary = {k: overall([v[k]["mean"] for v in views]) for k in PAIRS}
        if all(noises):
            summary["render_noise"] = overall([n["mean"] for n in noises])
        result = {"views": views, "overall": summary,
                  "pass": all(v["pass"] for v in views), "tier": settings.tier, "spp": settings.spp,
                  "max_noise": settings.max_noise, "seed": settings.seed, "printer": printer.name,
                  "variant": mi.variant(), "thresholds": {"max_mean_delta_e": settings.max_mean_delta_e,
                                 "max_p95_delta_e": settings.max_p95_delta_e},
                  "seconds": time.perf_counter() - started, "key": check_key(scene, design, printer, settings),
                  "scene": scene.name, "views_key": views_key(scene, targets)}
        write_json(out / "check.json", result)
        return result
