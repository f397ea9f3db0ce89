"""A design as one closed, coloured triangle mesh: bars on a base plate (mm, linear RGB per triangle).

The solid is the union (manifold3d) of one plate box ``[-t, 0]`` and one bar box ``[0, h]`` per
cell, and with a border four frame boxes around the grid, so the result is watertight,
consistently wound and manifold by construction, also where two bars touch only along an edge.
Every output triangle comes from one input box and one of its faces; that gives its colour:

- a bar box's top: the bar's top colour; its walls: the bar's colour for that face, so a wall
  between two bars of different heights, which only the taller bar contributes, takes the taller
  bar's colour;
- a plate box's top (seen where the bar has height 0): the bar's top colour; its sides (the
  plate's sides, on the grid's border): the bar's colour for that face, so each border bar's outer
  wall runs down to the plate's bottom (kind that face's); its bottom: the base colour;
- a border box (the optional raised frame around the grid, from the plate's bottom up to
  ``border_height_mm``): the base colour on every face, kind "base" (its underside "bottom").

``face_kinds`` index :data:`KINDS`, for materials that treat tops, walls and base differently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdinv.errors import InputError, check_array, check_number
from vdinv.heightfield import face_colors

KINDS = ("top", "-x", "+x", "-y", "+y", "base", "bottom")


@dataclass(frozen=True)
class BarMesh:
    """``vertices`` (V, 3) mm; ``faces`` (F, 3) vertex indices, counter-clockwise seen from outside;
    ``face_colors`` (F, 3) linear RGB; ``face_kinds`` (F,) indices into :data:`KINDS`."""

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    face_kinds: np.ndarray

    def trimesh(self):
        """As a ``trimesh.Trimesh`` with 8-bit sRGB-encoded face colours (for viewers and exports)."""
        import trimesh

        from vdinv.imaging import to_srgb8

        rgba = np.concatenate([to_srgb8(self.face_colors), np.full((len(self.faces), 1), 255, np.uint8)], axis=1)
        return trimesh.Trimesh(self.vertices, self.faces, face_colors=rgba, process=False)


def _face_of(normals: np.ndarray) -> np.ndarray:
    """Index into KINDS[:5] of an axis-aligned outward normal (top, -x, +x, -y, +y), or 6 for -z."""
    axis = np.argmax(np.abs(normals), axis=1)
    positive = normals[np.arange(len(normals)), axis] > 0
    return np.where(axis == 2, np.where(positive, 0, 6), 1 + 2 * axis + positive)


def _border_boxes(width: float, length_x: float, length_y: float) -> list[tuple[float, float, float, float]]:
    """The four boxes ``(x0, y0, size_x, size_y)`` (mm) of a frame ``width`` wide around ``[0,
    length_x] x [0, length_y]``: the -x and +x sides run the full outer length, the -y and +y sides
    fill between them."""
    w = width
    return [(-w, -w, w, length_y + 2 * w), (length_x, -w, w, length_y + 2 * w),
            (0.0, -w, length_x, w), (0.0, length_y, length_x, w)]


def build_mesh(heights: np.ndarray, colors: np.ndarray, pitch_mm: float, *, base_thickness_mm: float,
               base_color: tuple[float, float, float] = (1.0, 1.0, 1.0), border_mm: float = 0.0,
               border_height_mm: float | None = None) -> BarMesh:
    """The closed mesh of a design: ``heights`` (ny, nx) mm on a plate ``base_thickness_mm`` thick
    with its top at ``z = 0``; ``colors`` (ny, nx, 3) per bar or (ny, nx, 5, 3) per face (top, -x,
    +x, -y, +y), linear RGB; ``base_color`` linear RGB.

    ``border_mm`` > 0 adds a raised frame that wide (mm) around the grid, in the base colour, from
    the plate's bottom to ``border_height_mm`` above the plate's top (default: the tallest bar), so
    the footprint grows by ``border_mm`` on every side."""
    import manifold3d as m3

    h = check_array("heights", heights, ndim=2, lo=0.0)
    ny, nx = h.shape
    faces = face_colors(check_array("colors", colors, ndim=(3, 4), lo=0.0, hi=1.0, shape={0: ny, 1: nx}))
    p = check_number("pitch_mm", pitch_mm, 0.0, lo_open=True)
    t = check_number("base_thickness_mm", base_thickness_mm, 0.0, lo_open=True)
    base = check_array("base_color", base_color, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
    b = check_number("border_mm", border_mm, 0.0)
    rim = float(h.max()) if border_height_mm is None else check_number("border_height_mm", border_height_mm, 0.0)
    boxes = [(role, iy, ix, (ix * p, iy * p, z0), (p, p, z1 - z0))  # owner, origin, size
             for iy in range(ny) for ix in range(nx)
             for role, z0, z1 in (("plate", -t, 0.0), ("bar", 0.0, float(h[iy, ix]))) if z1 > z0]
    if b > 0:
        boxes += [("border", -1, -1, (x0, y0, -t), (sx, sy, rim + t))
                  for x0, y0, sx, sy in _border_boxes(b, nx * p, ny * p)]
    parts, owner = [], {}
    for role, iy, ix, origin, size in boxes:
        box = m3.Manifold.cube(list(size)).translate(list(origin)).as_original()
        owner[box.original_id()] = (role, iy, ix)
        parts.append(box)
    solid = m3.Manifold.batch_boolean(parts, m3.OpType.Add)
    # exactly touching boxes can leave zero-volume slivers (back-to-back wall triangles) as pieces
    # of their own: keep the pieces with volume
    pieces = solid.decompose()
    if len(pieces) > 1:
        solid = m3.Manifold.compose([m for m in pieces if m.volume() > 1e-12 * max(solid.volume(), 1e-300)])
    if solid.status() != m3.Error.NoError:
        raise InputError("mesh", f"manifold3d could not build the solid: {solid.status()}")
    out = solid.to_mesh64()
    vertices = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    tris = np.asarray(out.tri_verts, dtype=np.int64)
    run_index = np.asarray(out.run_index, dtype=np.int64) // 3  # it counts triangle vertex indices
    run_id = np.asarray(out.run_original_id, dtype=np.int64)
    normals = np.cross(vertices[tris[:, 1]] - vertices[tris[:, 0]], vertices[tris[:, 2]] - vertices[tris[:, 0]])
    face = _face_of(normals)
    colours = np.empty((len(tris), 3))
    kinds = np.empty(len(tris), dtype=np.int64)
    for run, original in enumerate(run_id):
        role, iy, ix = owner[int(original)]
        sl = slice(run_index[run], run_index[run + 1])
        f = face[sl]
        if role == "border":
            colours[sl] = base
            kinds[sl] = np.where(f == 6, 6, 5)
        else:  # a bar or the plate under it: its top and sides in the bar's face colours, a bottom in the base colour
            colours[sl] = np.where((f == 6)[:, None], base, faces[iy, ix][np.minimum(f, 4)])
            kinds[sl] = f
    return BarMesh(vertices, tris, colours, kinds)


def check_closed(mesh: BarMesh) -> list[str]:
    """What keeps the mesh from being one watertight, consistently wound body of positive volume
    (an empty list when nothing does)."""
    tm = mesh.trimesh()
    return [name for name, ok in (("watertight", tm.is_watertight), ("consistently wound", tm.is_winding_consistent),
                                  ("positive volume", tm.volume > 0), ("one body", tm.body_count == 1)) if not ok]
