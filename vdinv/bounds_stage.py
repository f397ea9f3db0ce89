"""Stage ``bounds``: the geometric bounds of :mod:`vdinv.bounds` for a scene's views (``vdinv
bounds``), as one JSON document, ``DIR/bounds.json``.

Every bound is on a view's mean CIEDE2000 over its object pixels in the resolved limit (pixels much
smaller than a bar) for designs with per-face colours (per-bar colours can only do worse):

- ``views[i].top_fraction``: the least share of tops in view ``i``, for orthographic views at an
  axis-aligned azimuth or straight down (:func:`vdinv.bounds.top_fraction_bound`; 1 straight down),
  over a base without visible sides (``render.base_depth_mm = 0``; else none, and no shared-top pair);
- ``pairs`` of kind ``shared-top``: an orthographic axis-aligned view with a solid target and an
  orthographic view straight down; ``bound`` is the least possible score of the worse of the two;
- ``pairs`` of kind ``opposite``: two orthographic views with solid targets at opposite
  axis-aligned azimuths, the same (:func:`vdinv.bounds.opposite_view_bound`); ``top_fraction`` is
  the least share of either view that tops seen by both take.

- ``pairs`` of kind ``perspective-opposite``: two perspective views with solid targets at azimuths
  0 and 180 whose eyes share height and ``y`` (or at 90 and 270, sharing height and ``x``: the
  same pair over the transposed grid), over a base without visible sides
  (:func:`vdinv.perspective_bounds.perspective_opposite_bound`); ``lambda`` is ``(1 - w) / w`` for
  the weight ``w`` of the lower-indexed view that proves it, ``top_fraction`` and
  ``compromise_top_color`` are null (the share and the compromise vary over the tops), and
  ``fin_columns`` are the first columns of the runs of tops that the binding envelope peaks on.

Given a design, each ``opposite`` pair also reports ``design_shared_top_shares``: the share of each
view's image that the design's tops seen by both take (at least ``top_fraction``). Views outside
these cases (other azimuths, images that crop the grid, patterns where a solid target is needed)
get no bound.
"""

from __future__ import annotations

import numpy as np

from vdinv.bounds import (
    axis_aligned,
    opposite_top_fraction,
    opposite_view_bound,
    rows_from,
    shared_top_bound,
    shared_top_shares,
    targets_over_tops,
    top_fraction_bound,
)
from vdinv.cameras import frame
from vdinv.perspective_bounds import SEARCH_STEPS, eye_pair, perspective_opposite_bound, transposed
from vdinv.scenes import Scene


def _axis_aligned(view) -> bool:
    """Orthographic, oblique, at an azimuth that is a multiple of 90 degrees."""
    return view.projection == "orthographic" and view.elevation_deg < 90.0 and axis_aligned(view.azimuth_deg)


def _frames_grid(view, grid, base_depth_mm: float) -> bool:
    """Whether an orthographic view's image holds the whole grid with its tallest bars and the
    base's side (the bounds count every top of every row)."""
    f = frame(view, (grid.nx * grid.pitch_mm, grid.ny * grid.pitch_mm))
    corners = np.array([[x, y, z] for x in (0.0, grid.nx * grid.pitch_mm) for y in (0.0, grid.ny * grid.pitch_mm)
                        for z in (-base_depth_mm, grid.max_height_mm)]) - f.target
    half_width, half_height = view.extent_mm / 2.0, view.extent_mm * view.height / view.width / 2.0
    return bool(np.all(np.abs(corners @ f.right) <= half_width) and np.all(np.abs(corners @ f.up) <= half_height))


def _solid(target: np.ndarray) -> np.ndarray | None:
    """The colour of a solid target image (linear RGB), None for any other."""
    first = target[0, 0]
    return first if np.all(target == first) else None


def _entry(kind: str, views: tuple[int, int], fraction: float, bound) -> dict:
    return {"kind": kind, "views": list(views), "top_fraction": round(fraction, 4), "bound": round(bound.bound, 3),
            "lambda": bound.lam, "compromise_top_color": [round(c, 4) for c in bound.color]}


def scene_bounds(scene: Scene, heights: np.ndarray | None = None, *, progress: bool = False) -> dict:
    """The bounds that apply to ``scene`` (module docstring); ``heights`` (ny, nx) mm of a design,
    optional, add its shared-top shares; ``progress``: a progress bar over the perspective pairs'
    search (seconds each)."""
    g, base = scene.grid, scene.render.base_depth_mm
    targets = scene.targets()
    views = [v.camera() for v in scene.views]
    framed = [v.projection == "orthographic" and _frames_grid(v, g, base) for v in views]
    oblique = [framed[i] and _axis_aligned(v) for i, v in enumerate(views)]
    above = [i for i, v in enumerate(views) if framed[i] and v.elevation_deg >= 90.0]
    # the top-area share counts the bars' surface only: with a base whose sides show, it bounds nothing
    fractions = [top_fraction_bound(g.pitch_mm, g.max_height_mm, v.elevation_deg)
                 if base == 0.0 and (oblique[i] or i in above) else None for i, v in enumerate(views)]
    pairs = []
    for b in above:
        tops = targets_over_tops(views[b], targets[b], (g.ny, g.nx), g.pitch_mm)
        for a, f in enumerate(fractions):
            if f is not None and oblique[a] and (color := _solid(targets[a])) is not None:
                pairs.append(_entry("shared-top", (a, b), f, shared_top_bound(color, tops, f)))
    for a, va in enumerate(views):
        for c in range(a + 1, len(views)):
            vc = views[c]
            if not (oblique[a] and oblique[c] and round((vc.azimuth_deg - va.azimuth_deg) / 90.0) % 4 == 2):
                continue
            color_a, color_c = _solid(targets[a]), _solid(targets[c])
            if color_a is None or color_c is None:
                continue
            length = rows_from(np.empty((g.ny, g.nx)), va.azimuth_deg).shape[1] * g.pitch_mm
            f = opposite_top_fraction(g.pitch_mm, g.max_height_mm, length, va.elevation_deg, vc.elevation_deg, base)
            bound = opposite_view_bound(color_a, color_c, g.pitch_mm, g.max_height_mm, length, va.elevation_deg,
                                        vc.elevation_deg, base)
            entry = _entry("opposite", (a, c), f, bound)
            if heights is not None:
                shares = shared_top_shares(rows_from(heights, va.azimuth_deg), g.pitch_mm, va.elevation_deg,
                                           vc.elevation_deg, base)
                entry["design_shared_top_shares"] = [round(s, 4) for s in shares]
            pairs.append(entry)
    if base == 0.0:
        pairs.extend(_perspective_pairs(scene, views, targets, progress))
    return {"scene": scene.name,
            "views": [{"index": i, "top_fraction": None if f is None else round(f, 4)}
                      for i, f in enumerate(fractions)],
            "pairs": pairs}


def _perspective_pairs(scene: Scene, views, targets, progress: bool) -> list[dict]:
    """The ``perspective-opposite`` entries of ``scene``'s views (module docstring)."""
    from tqdm import tqdm

    g, entries = scene.grid, []
    for a in range(len(views)):
        for c in range(a + 1, len(views)):
            colors = (_solid(targets[a]), _solid(targets[c]))
            if colors[0] is None or colors[1] is None:
                continue
            for first, second in ((0, 1), (1, 0)):  # the view at azimuth 0 (or 90) goes first
                va, vc = views[(a, c)[first]], views[(a, c)[second]]
                pair = (eye_pair(va, vc, (g.ny, g.nx), g.pitch_mm, g.max_height_mm)
                        or eye_pair(transposed(va), transposed(vc), (g.nx, g.ny), g.pitch_mm, g.max_height_mm))
                if pair is None:
                    continue
                with tqdm(total=SEARCH_STEPS, desc=f"bound views {a} and {c}", unit="weight",
                          disable=not progress) as bar:
                    bound = perspective_opposite_bound(pair, colors[first], colors[second], on_weight=bar.update)
                weight = bound.weight if first == 0 else 1.0 - bound.weight  # of view a
                entries.append({"kind": "perspective-opposite", "views": [a, c], "top_fraction": None,
                                "bound": round(bound.bound, 3), "lambda": round((1.0 - weight) / weight, 4),
                                "compromise_top_color": None, "fin_columns": list(bound.peaks)})
    return entries
