"""The differentiable render mesh: one closed box per bar, a topology that fits every height (mm).

Fine-tuning moves heights continuously, and the printable mesh (:mod:`vdinv.mesh`) changes its
topology whenever two neighbours swap order. This mesh does not: bar ``(iy, ix)`` is a closed box
over its cell from the plate's bottom ``z = -t`` to its top ``z = h``, with a ring of vertices at
the plate's top ``z = 0`` that splits each wall into a plate part and a bar part, both in the
bar's face colour (on the grid's border the plate's side continues the bar's outer wall, as
:mod:`vdinv.mesh` prints it; the bottom has the base colour). Each box is inset by
:data:`INSET_MM` from its cell's sides, so neighbours never touch: coplanar touching walls made
Mitsuba's projective integrators sample
spurious silhouette edges along the contacts (height gradients off by a factor of 100 for a bar
with four neighbours); with the inset they vanish, and the slits (2 um wide) cover about 1% of
a 0.15 mm pixel along each bar edge. The visible surface is otherwise that of the printable
mesh, and every box is closed, so no mesh edge is open.
Each box's top vertices take ``z`` from a gather of the heights (:attr:`RenderMesh.vertex_bar`),
so height gradients are gathered straight back. Triangles are wound counter-clockwise seen from
outside their box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BASE = -1  # colour source of the plate's bottom: the base colour
INSET_MM = 1e-3  # how far each box stays inside its cell (1e-4 mm was too little to cure the contacts)
QUADS = np.array([[8, 9, 10, 11],  # top
                  [0, 3, 2, 1],  # bottom
                  [4, 8, 11, 7], [5, 6, 10, 9], [4, 5, 9, 8], [7, 11, 10, 6],  # bar walls -x, +x, -y, +y
                  [0, 4, 7, 3], [1, 2, 6, 5], [0, 1, 5, 4], [3, 7, 6, 2]])  # plate walls -x, +x, -y, +y
QUAD_FACE = np.array([0, BASE, 1, 2, 3, 4, 1, 2, 3, 4])  # face index (top, -x, +x, -y, +y) per quad
PLATE_QUAD = np.array([False, True] + [False] * 4 + [True] * 4)  # the box's plate part: its bottom and plate walls


@dataclass(frozen=True)
class RenderMesh:
    """``positions`` (V, 3) mm, with ``z`` ignored where ``vertex_bar`` (V,) names a bar (flat index
    ``iy * nx + ix``; -1: a fixed vertex); ``faces`` (F, 3); per triangle its ``bar`` (F,) and
    colour ``source`` (F,): a flat index ``bar * 5 + face`` into per-face colours (top, -x, +x,
    -y, +y), or :data:`BASE`; ``wall`` (F,) the wall's face index 1-4 for bar walls, else 0; ``plate``
    (F,) whether the triangle is of the box's plate part (its walls and bottom)."""

    positions: np.ndarray
    vertex_bar: np.ndarray
    faces: np.ndarray
    bar: np.ndarray
    source: np.ndarray
    wall: np.ndarray
    plate: np.ndarray

    def vertices(self, heights: np.ndarray) -> np.ndarray:
        """Vertex positions (V, 3) mm for ``heights`` (ny, nx) mm."""
        out = self.positions.copy()
        top = self.vertex_bar >= 0
        out[top, 2] = heights.ravel()[self.vertex_bar[top]]
        return out


def render_mesh(ny: int, nx: int, pitch_mm: float, base_thickness_mm: float) -> RenderMesh:
    """The render mesh of an ``ny x nx`` grid of pitch ``pitch_mm`` on a plate ``base_thickness_mm``
    thick (its top at ``z = 0``)."""
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    bar = (iy * nx + ix).ravel()
    ring = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)  # counter-clockwise from above
    inset = INSET_MM / pitch_mm
    ring = ring + np.where(ring == 0, inset, -inset)
    xy = (np.stack([ix.ravel(), iy.ravel()], -1)[:, None, :] + ring) * pitch_mm  # (n, 4, 2)
    z = np.repeat([-base_thickness_mm, 0.0, 0.0], 4)  # bottom ring, plate-top ring, top ring (gathered)
    positions = np.concatenate([np.tile(xy, (1, 3, 1)), np.broadcast_to(z[None, :, None], (len(bar), 12, 1))], -1)
    vertex_bar = np.where(np.arange(12) >= 8, bar[:, None], -1)
    quads = bar[:, None, None] * 12 + QUADS[None]  # (n, 10, 4)
    faces = np.concatenate([quads[..., [0, 1, 2]], quads[..., [0, 2, 3]]], axis=1).reshape(-1, 3)

    def per_triangle(per_quad: np.ndarray) -> np.ndarray:  # both triangles of every box's quads, box by box
        return np.broadcast_to(np.tile(per_quad, 2), (len(bar), 2 * len(QUADS))).ravel()

    face, tri_bar = per_triangle(QUAD_FACE), np.repeat(bar, 2 * len(QUADS))
    source = np.where(face == BASE, BASE, tri_bar * 5 + face)
    wall = per_triangle(np.where(PLATE_QUAD, 0, QUAD_FACE))
    return RenderMesh(positions.reshape(-1, 3), vertex_bar.ravel(), faces, tri_bar, source, wall,
                      per_triangle(PLATE_QUAD))


def visible_patches(mesh: RenderMesh, heights: np.ndarray, pitch_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, the area (mm^2) and centre (mm) of the part of its face that is on the
    surface of the solid: a bar wall only above its neighbour (or the plate), plate walls only on
    the grid's border, the bottoms of inner boxes not at all. Lateral bleed mixes these."""
    ny, nx = heights.shape
    h = heights.ravel()
    pad = np.pad(heights, 1, constant_values=0.0)
    neighbour = np.stack([np.zeros(ny * nx), pad[1:-1, :-2].ravel(), pad[1:-1, 2:].ravel(), pad[:-2, 1:-1].ravel(),
                          pad[2:, 1:-1].ravel()], -1)  # per bar: 0, then -x, +x, -y, +y neighbour heights
    tri = mesh.vertices(heights)[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    centre = tri.mean(axis=1)
    walls = mesh.wall > 0
    low = neighbour[mesh.bar[walls], mesh.wall[walls]]
    top = h[mesh.bar[walls]]
    full = np.maximum(top, 1e-300)
    share = np.clip(top - low, 0.0, None) / full  # the wall's visible share (both triangles alike)
    area[walls] *= share
    centre[walls, 2] = 0.5 * (top + np.minimum(low, top))
    iy, ix = mesh.bar // nx, mesh.bar % nx
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = ((normal[:, 0] < 0) & (ix == 0)) | ((normal[:, 0] > 0) & (ix == nx - 1)) | \
              ((normal[:, 1] < 0) & (iy == 0)) | ((normal[:, 1] > 0) & (iy == ny - 1)) | (normal[:, 2] < 0)
    area[mesh.plate & ~outward] = 0.0
    return area, centre
