"""A slow, obviously correct 2D ray caster: every ray against every face, nearest hit wins.

Used only by tests, as the reference for :mod:`vdinv.strips`.
"""

import math

import numpy as np

from vdinv.strips import Camera2D, StripScene, face_colors


def cast(heights, colors, scene: StripScene, camera: Camera2D, ys) -> np.ndarray:
    """Colour (len(ys), C) seen by the rays with labels ``ys`` (mm) of ``camera``."""
    n = heights.size
    w = scene.total_width_mm / n
    faces = face_colors(np.asarray(colors, dtype=float))
    el = math.radians(camera.elevation_deg)
    dx = math.cos(el) if camera.side == "left" else -math.cos(el)
    dz = -math.sin(el)
    x_ref = 0.0 if camera.side == "left" else scene.total_width_mm
    # (kind, fixed coordinate, lo, hi, colour): "h" is a horizontal face z = fixed, x in [lo, hi];
    # "v" a vertical face x = fixed, z in [lo, hi].
    segments = []
    for i in range(n):
        segments.append(("h", heights[i], i * w, (i + 1) * w, faces[i, 0]))
        segments.append(("v", i * w, 0.0, heights[i], faces[i, 1]))
        segments.append(("v", (i + 1) * w, 0.0, heights[i], faces[i, 2]))
    for x in (0.0, scene.total_width_mm):
        segments.append(("v", x, -1e3, 0.0, np.asarray(scene.base_color, dtype=float)))
    out = np.empty((len(ys), scene.channels))
    for r, y in enumerate(ys):
        ox, oz = x_ref - 1e3 * dx, y - 1e3 * dz
        best_t, best_c = math.inf, np.asarray(scene.background, dtype=float)
        for kind, fixed, lo, hi, col in segments:
            if kind == "h":
                t = (fixed - oz) / dz
                along = ox + t * dx
            else:
                t = (fixed - ox) / dx
                along = oz + t * dz
            if 0 < t < best_t and lo <= along <= hi:
                best_t, best_c = t, col
        out[r] = best_c
    return out
