"""A design as one closed, coloured triangle mesh: bars on a base plate (mm, linear RGB per triangle).

The solid is a heightfield of columns over a rectilinear grid: one column per bar, from the
plate's bottom ``z = -t`` to the bar's top (the plate's top ``z = 0`` for a bar of height 0), and
with a border one column per cell of a frame around the grid. Its surface is built directly, one
piece per column face, in time linear in the bars:

- a column's top and bottom: two triangles each;
- a wall wherever two neighbouring columns (or a column and the outside) differ in height: it
  belongs to the taller column and spans the two heights, and each of its vertical sides carries
  a vertex at every height that a column meeting at that grid corner ends at, so no vertex of one
  face lies inside an edge of another (no T-junctions) and every edge has exactly two triangles;
- where two diagonal columns rise above the other two at a grid corner, the two bars touch only
  along a vertical edge: each of them takes its own copy of the vertex at the top of that edge, so
  the edge is two edges (one per bar) and the mesh stays manifold there.

The result is watertight, consistently wound (counter-clockwise seen from outside) and manifold;
the tests check that, the area of every face of every column, and that manifold3d accepts the
mesh (``bench/mesh.py`` times it against a union of boxes by manifold3d). Colours:

- a bar's top (the plate's top where the bar has height 0): the bar's top colour; its walls: the
  bar's colour for that face, so a wall between two bars of different heights, which only the taller
  bar contributes, takes the taller bar's colour, and each border bar's outer wall runs down the
  plate's side to its bottom;
- the bottom: the base colour (kind "bottom");
- the frame (the optional raised border around the grid, from the plate's bottom up to
  ``border_height_mm``): the base colour on every face, kind "base" (its underside "bottom").

``face_kinds`` index :data:`KINDS`, for materials that treat tops, walls and base differently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdinv.errors import check_array, check_number
from vdinv.heightfield import FACES, face_colors

KINDS = ("top", "-x", "+x", "-y", "+y", "base", "bottom")


@dataclass(frozen=True)
class BarMesh:
    """``vertices`` (V, 3) mm; ``faces`` (F, 3) vertex indices, counter-clockwise seen from outside;
    ``face_colors`` (F, 3) linear RGB; ``face_kinds`` (F,) indices into :data:`KINDS`;
    ``face_sources`` (F,) the design face each triangle carries the colour of, as the analytic
    renderer's level codes ``(iy * nx + ix) * 5 + face`` (:data:`vdinv.heightfield.FACES` order), or
    -1 for the plate's bottom and the frame."""

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    face_kinds: np.ndarray
    face_sources: np.ndarray

    def triangle_areas(self) -> np.ndarray:
        """Each triangle's area (F,), mm^2."""
        tri = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)

    def trimesh(self):
        """As a ``trimesh.Trimesh`` with 8-bit sRGB-encoded face colours (for viewers and exports)."""
        import trimesh

        from vdinv.imaging import to_srgb8

        rgba = np.concatenate([to_srgb8(self.face_colors), np.full((len(self.faces), 1), 255, np.uint8)], axis=1)
        return trimesh.Trimesh(self.vertices, self.faces, face_colors=rgba, process=False)


# the four faces of a column seen from outside: (kind, neighbour offset (dy, dx), the corners (dy, dx) of
# the wall's two vertical sides, ordered so that side 0 -> side 1 x up is the outward normal)
WALLS = ((1, (0, -1), ((1, 0), (0, 0))), (2, (0, 1), ((0, 1), (1, 1))),
         (3, (-1, 0), ((0, 0), (0, 1))), (4, (1, 0), ((1, 1), (1, 0))))


def _frame(heights: np.ndarray, faces: np.ndarray, pitch: float, width: float,
           rim: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The columns of the grid and of a frame ``width`` wide (mm) around it, ``rim`` (mm) tall (none
    when ``width`` is 0): cell edges ``xs`` (NX + 1,) and ``ys`` (NY + 1,) mm, tops (NY, NX) mm,
    face colours (NY, NX, 5, 3) linear RGB and whether each cell is the frame's (NY, NX)."""
    ny, nx = heights.shape
    xs, ys = np.arange(nx + 1) * pitch, np.arange(ny + 1) * pitch
    frame = np.zeros((ny, nx), bool)
    if width > 0:
        xs, ys = (np.concatenate([[-width], e, [e[-1] + width]]) for e in (xs, ys))
        heights = np.pad(heights, 1, constant_values=rim)
        faces = np.pad(faces, ((1, 1), (1, 1), (0, 0), (0, 0)))
        frame = np.pad(frame, 1, constant_values=True)
    return xs, ys, heights, faces, frame


def _ladder(left: list, right: list) -> list[tuple]:
    """Triangles (counter-clockwise seen from outside) of a wall whose vertical sides carry the
    vertices ``left`` and ``right``, each a list of ``(z, vertex)`` from the bottom up, both starting
    at the wall's bottom and ending at its top: each step climbs the side whose next vertex is lower."""
    tris, i, j = [], 0, 0
    while i < len(left) - 1 or j < len(right) - 1:
        if j == len(right) - 1 or (i < len(left) - 1 and left[i + 1][0] < right[j + 1][0]):
            tris.append((left[i][1], right[j][1], left[i + 1][1]))
            i += 1
        else:
            tris.append((left[i][1], right[j][1], right[j + 1][1]))
            j += 1
    return tris


def build_mesh(heights: np.ndarray, colors: np.ndarray, pitch_mm: float, *, base_thickness_mm: float,
               base_color: tuple[float, float, float] = (1.0, 1.0, 1.0), border_mm: float = 0.0,
               border_height_mm: float | None = None) -> BarMesh:
    """The closed mesh of a design: ``heights`` (ny, nx) mm on a plate ``base_thickness_mm`` thick
    with its top at ``z = 0``; ``colors`` (ny, nx, 3) per bar or (ny, nx, 5, 3) per face (top, -x,
    +x, -y, +y), linear RGB; ``base_color`` linear RGB.

    ``border_mm`` > 0 adds a raised frame that wide (mm) around the grid, in the base colour, from
    the plate's bottom to ``border_height_mm`` above the plate's top (default: the tallest bar), so
    the footprint grows by ``border_mm`` on every side."""
    h = check_array("heights", heights, ndim=2, lo=0.0)
    ny, nx = h.shape
    colors = check_array("colors", colors, ndim=(3, 4), lo=0.0, hi=1.0, shape={0: ny, 1: nx, -1: 3})
    faces = face_colors(colors if colors.ndim == 3 else check_array("colors", colors, ndim=4, shape={2: len(FACES)}))
    p = check_number("pitch_mm", pitch_mm, 0.0, lo_open=True)
    t = check_number("base_thickness_mm", base_thickness_mm, 0.0, lo_open=True)
    base = check_array("base_color", base_color, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
    b = check_number("border_mm", border_mm, 0.0)
    rim = float(h.max()) if border_height_mm is None else check_number("border_height_mm", border_height_mm, 0.0)
    xs, ys, tops, faces, frame = _frame(h, faces, p, b, rim)
    rows, cols = tops.shape
    z = np.pad(tops, 1, constant_values=-t)  # column (j, i) at z[j + 1, i + 1]; outside, the plate's bottom
    # corner (j, i) of the cell edges meets columns z[j:j + 2, i:i + 2]; a pair of diagonal columns
    # above the other two touches along an edge whose top vertex each of the pair takes a copy of
    quads = np.stack([z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]], axis=-1)  # SW, SE, NW, NE
    pinched = {}
    for high, low in (((0, 3), (1, 2)), ((1, 2), (0, 3))):
        top = np.minimum(quads[..., high[0]], quads[..., high[1]])
        for j, i in zip(*np.nonzero(top > np.maximum(quads[..., low[0]], quads[..., low[1]]))):
            pinched[j, i] = top[j, i]
    ends = [[sorted(set(c)) for c in row] for row in quads.tolist()]  # the heights columns end at, per corner
    index: dict[tuple, int] = {}

    def vertex(j: int, i: int, height: float, cell: tuple[int, int]) -> int:
        key = (j, i, height, cell if pinched.get((j, i)) == height else None)
        return index.setdefault(key, len(index))

    tris, colours, kinds, sources = [], [], [], []
    inner = 1 if b > 0 else 0  # the frame's cells, where there is one, come before the grid's

    def add(new: list[tuple], colour: np.ndarray, kind: int, source: int) -> None:
        tris.extend(new)
        colours.extend([colour] * len(new))
        kinds.extend([kind] * len(new))
        sources.extend([source] * len(new))

    for j in range(rows):
        for i in range(cols):
            cell, zc = (j, i), float(tops[j, i])
            own = np.broadcast_to(base, (5, 3)) if frame[j, i] else faces[j, i]  # each face's colour
            code = -1 if frame[j, i] else ((j - inner) * nx + i - inner) * 5  # its top's level code
            sw, se, nw, ne = ((j + dy, i + dx) for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)))
            up = [vertex(*c, zc, cell) for c in (sw, se, ne, nw)]
            add([(up[0], up[1], up[2]), (up[0], up[2], up[3])], own[0], 5 if frame[j, i] else 0, code)
            down = [vertex(*c, -t, cell) for c in (sw, se, ne, nw)]
            add([(down[0], down[2], down[1]), (down[0], down[3], down[2])], base, 6, -1)
            for kind, (dy, dx), sides in WALLS:
                lo = float(z[j + 1 + dy, i + 1 + dx])
                if lo >= zc:
                    continue
                ladders = []
                for cy, cx in sides:
                    ladders.append([(v, vertex(j + cy, i + cx, v, cell))
                                    for v in ends[j + cy][i + cx] if lo <= v <= zc])
                add(_ladder(*ladders), own[kind], 5 if frame[j, i] else kind, -1 if frame[j, i] else code + kind)
    corners = np.array(list(index), dtype=object)
    vertices = np.column_stack([xs[corners[:, 1].astype(int)], ys[corners[:, 0].astype(int)],
                                corners[:, 2].astype(float)])
    return BarMesh(vertices, np.array(tris, np.int64), np.array(colours, np.float64), np.array(kinds, np.int64),
                   np.array(sources, np.int64))


def check_closed(mesh: BarMesh) -> list[str]:
    """What keeps the mesh from being one watertight, consistently wound body of positive volume
    (an empty list when nothing does)."""
    tm = mesh.trimesh()
    return [name for name, ok in (("watertight", tm.is_watertight), ("consistently wound", tm.is_winding_consistent),
                                  ("positive volume", tm.volume > 0), ("one body", tm.body_count == 1)) if not ok]
