"""A slow, obviously correct 3D ray caster: every ray against every bar box (slab test).

Used only by tests, as the reference for :mod:`vdinv.heightfield`. Bars are boxes
``[ix p, (ix+1) p] x [iy p, (iy+1) p] x [0, h]`` on a base box under the footprint reaching
``base_depth`` below ``z = 0``; the nearest hit's face gives the colour, a ray that hits nothing sees the background.
The base box's sides have the base colour, or with ``plate_sides="walls"`` the colour of the outer face
of the border bar above the hit.
"""

import numpy as np

from vdinv.heightfield import face_colors


def _slab(origins, directions, lo, hi):
    """Entry parameter and entry axis/side of each ray into the box [lo, hi] (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a = (lo[None, :] - origins) / directions
        t_b = (hi[None, :] - origins) / directions
    parallel = directions == 0
    inside = (origins >= lo[None, :]) & (origins <= hi[None, :])
    near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t_a, t_b))
    far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t_a, t_b))
    axis = np.argmax(near, axis=1)
    t_near, t_far = near.max(axis=1), far.min(axis=1)
    hit = (t_near <= t_far) & (t_near > 0)
    return np.where(hit, t_near, np.inf), axis


def _face(directions, axis):
    """The face (top, -x, +x, -y, +y) a ray enters a box through, given its entry axis."""
    positive = directions[np.arange(len(directions)), axis] > 0
    return np.where(axis == 2, 0, np.where(axis == 0, np.where(positive, 1, 2), np.where(positive, 3, 4)))


def cast(heights, colors, pitch, origins, directions, base, base_depth, background, plate_sides="base"):
    """Colours (R, C) of the rays."""
    ny, nx = heights.shape
    faces = face_colors(np.asarray(colors, dtype=float))
    best_t = np.full(len(origins), np.inf)
    out = np.tile(np.asarray(background, dtype=float), (len(origins), 1))
    t, axis = _slab(origins, directions, np.array([0.0, 0.0, -base_depth]), np.array([nx * pitch, ny * pitch, 0.0]))
    closer = t < best_t
    best_t[closer], out[closer] = t[closer], base
    if plate_sides == "walls":
        side = closer & (axis < 2)
        hit = origins[side] + t[side, None] * directions[side]
        ix = np.clip(np.floor(hit[:, 0] / pitch).astype(int), 0, nx - 1)
        iy = np.clip(np.floor(hit[:, 1] / pitch).astype(int), 0, ny - 1)
        out[side] = faces[iy, ix, _face(directions[side], axis[side])]
    for iy in range(ny):
        for ix in range(nx):
            lo = np.array([ix * pitch, iy * pitch, 0.0])
            hi = np.array([(ix + 1) * pitch, (iy + 1) * pitch, heights[iy, ix]])
            t, axis = _slab(origins, directions, lo, hi)
            closer = (t <= best_t) & np.isfinite(t)  # a bar wins a tie with the base top at z = 0
            if not closer.any():
                continue
            face = _face(directions, axis)
            best_t[closer] = t[closer]
            out[closer] = faces[iy, ix, face[closer]]
    return out
