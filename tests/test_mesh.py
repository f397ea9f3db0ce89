"""The printable mesh: closed, one body, the right volume, and the right colour on every face."""

from collections import defaultdict

import numpy as np
import pytest

from vdinv.errors import InputError
from vdinv.mesh import KINDS, build_mesh, check_closed

P, T = 0.5, 1.0
BASE = (0.9, 0.9, 0.9)


def design(seed, shape=(6, 7)):
    rng = np.random.default_rng(seed)
    h = np.round(rng.uniform(0, 3, shape), 2)
    h[rng.random(shape) < 0.25] = 0.0
    h[1, 1], h[2, 2], h[1, 2], h[2, 1] = 2.0, 2.0, 0.5, 0.5  # bars touching only along an edge
    return h, rng.uniform(0, 1, shape + (5, 3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_single_body_with_the_design_volume(seed):
    h, c = design(seed)
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE)
    assert check_closed(mesh) == []
    tm = mesh.trimesh()
    assert tm.volume == pytest.approx(h.sum() * P * P + h.size * P * P * T, rel=1e-9)
    lo, hi = tm.bounds
    np.testing.assert_allclose(lo, [0, 0, -T])
    np.testing.assert_allclose(hi, [h.shape[1] * P, h.shape[0] * P, h.max()])


def coloured_areas(mesh):
    """Area (mm^2) of each (kind, colour) of a mesh's triangles."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    out = defaultdict(float)
    for kind, colour, area in zip(mesh.face_kinds, np.round(mesh.face_colors, 12), areas):
        out[int(kind), tuple(colour)] += area
    return out


def expected_areas(h, c, border, rim):
    """Area (mm^2) of each (kind, colour) that the solid's faces show, from the heightfield alone:
    per column (bars, and the frame's columns around them), its top and bottom, and a wall towards
    each lower neighbour (the outside is at the plate's bottom) as tall as the difference."""
    ny, nx = h.shape
    xs, ys = np.arange(nx + 1) * P, np.arange(ny + 1) * P
    tops, colours, frame = h, c, np.zeros(h.shape, bool)
    if border > 0:
        xs, ys = (np.concatenate([[-border], e, [e[-1] + border]]) for e in (xs, ys))
        tops, frame = np.pad(h, 1, constant_values=rim), np.pad(frame, 1, constant_values=True)
        colours = np.pad(c, ((1, 1), (1, 1), (0, 0), (0, 0)))
    z = np.pad(tops, 1, constant_values=-T)
    out = defaultdict(float)
    for j, i in np.ndindex(tops.shape):
        wx, wy = xs[i + 1] - xs[i], ys[j + 1] - ys[j]
        face = (lambda k: BASE) if frame[j, i] else (lambda k: colours[j, i, k])
        out[5 if frame[j, i] else 0, tuple(np.round(face(0), 12))] += wx * wy
        out[6, tuple(np.round(BASE, 12))] += wx * wy
        for kind, (dy, dx), length in ((1, (0, -1), wy), (2, (0, 1), wy), (3, (-1, 0), wx), (4, (1, 0), wx)):
            drop = tops[j, i] - z[j + 1 + dy, i + 1 + dx]
            if drop > 0:
                out[5 if frame[j, i] else kind, tuple(np.round(face(kind), 12))] += drop * length
    return out


@pytest.mark.parametrize("seed, border, border_height", [(0, 0.0, None), (1, 0.0, None), (2, 0.75, None),
                                                         (3, 0.75, 0.5), (4, 1.0, 0.0)])
def test_every_face_of_every_column_has_its_area_and_colour(seed, border, border_height):
    """Closed, and the area of every kind and colour is that of the heightfield's faces. Face
    colours are random per cell and face, so this compares the surface of each bar's face. Heights
    are few and repeated, so that columns meet at equal heights, at pinched corners and on the plate."""
    rng = np.random.default_rng(seed)
    h = rng.choice([0.0, 0.5, 1.25, 2.0, 3.0], size=(7, 9))
    c = rng.uniform(0, 1, h.shape + (5, 3))
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE, border_mm=border, border_height_mm=border_height)
    assert check_closed(mesh) == []
    got = coloured_areas(mesh)
    want = expected_areas(h, c, border, h.max() if border_height is None else border_height)
    assert got.keys() == want.keys()
    np.testing.assert_allclose([got[k] for k in want], [want[k] for k in want], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("border", [0.0, 0.75])
def test_every_triangle_names_the_design_face_it_carries(border):
    """``face_sources``: each triangle of a bar's face carries that face's level code, lies in its
    plane and inside its cell's side, and has its colour; the codes' areas are the faces' (a wall
    as tall as its drop, a border wall down to the plate's bottom or to the frame's top); the bottom
    and the frame carry -1."""
    rng = np.random.default_rng(5)
    h = rng.choice([0.0, 0.5, 1.25, 2.0, 3.0], size=(5, 6))
    c = rng.uniform(0, 1, h.shape + (5, 3))
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE, border_mm=border)
    tri = mesh.vertices[mesh.faces]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    source = mesh.face_sources
    np.testing.assert_array_equal(source < 0, (mesh.face_kinds >= 5))
    ny, nx = h.shape
    cell, face = source[source >= 0] // 5, source[source >= 0] % 5
    iy, ix = cell // nx, cell % nx
    np.testing.assert_array_equal(face, mesh.face_kinds[source >= 0])
    np.testing.assert_array_equal(mesh.face_colors[source >= 0], c[iy, ix, face])
    lo = tri[source >= 0].min(axis=1)
    hi = tri[source >= 0].max(axis=1)
    x0, y0 = ix * P, iy * P
    plane = np.select([face == 0, face == 1, face == 2, face == 3, face == 4],
                      [np.abs(lo[:, 2] - h[iy, ix]), np.abs(hi[:, 0] - x0), np.abs(lo[:, 0] - x0 - P),
                       np.abs(hi[:, 1] - y0), np.abs(lo[:, 1] - y0 - P)])
    assert plane.max() < 1e-12 and np.all(lo[:, :2] >= np.stack([x0, y0], -1) - 1e-12)
    assert np.all(hi[:, :2] <= np.stack([x0, y0], -1) + P + 1e-12) and np.all(hi[:, 2] <= h[iy, ix] + 1e-12)
    got = np.bincount(source[source >= 0], areas[source >= 0], minlength=h.size * 5).reshape(ny, nx, 5)
    # a border bar's outer wall runs down the plate's side, or up to the frame (as tall as the tallest bar)
    below = np.pad(h, 1, constant_values=-T if border == 0 else h.max())
    drops = [h - below[1:-1, :-2], h - below[1:-1, 2:], h - below[:-2, 1:-1], h - below[2:, 1:-1]]
    want = np.stack([np.full(h.shape, P * P)] + [P * np.clip(d, 0, None) for d in drops], -1)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_bars_touching_along_an_edge_each_keep_their_own_edge():
    """Two bars on a diagonal, taller than the other two at their corner: four walls meet along one
    vertical segment, and the mesh has two edges there, each with exactly two triangles."""
    h = np.array([[2.0, 0.5], [0.5, 3.0]])
    mesh = build_mesh(h, np.zeros((2, 2, 3)), P, base_thickness_mm=T)
    assert check_closed(mesh) == []
    at = np.flatnonzero(np.all(np.isclose(mesh.vertices, [P, P, 2.0]), axis=1))
    assert len(at) == 2  # the corner at the lower bar's top: one copy for each of the two bars
    edges = np.sort(mesh.faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    assert np.all(count == 2)


def test_manifold3d_confirms_the_mesh():
    import manifold3d as m3

    h, c = design(3)
    mesh = build_mesh(h, c, P, base_thickness_mm=T)
    again = m3.Manifold(m3.Mesh(vert_properties=mesh.vertices.astype(np.float32),
                                tri_verts=mesh.faces.astype(np.uint32)))
    assert again.status() == m3.Error.NoError
    assert again.volume() == pytest.approx(mesh.trimesh().volume, rel=1e-6)
    assert again.genus() == 0


def centroids(mesh):
    return mesh.vertices[mesh.faces].mean(axis=1)


def test_every_face_has_the_colour_of_what_it_shows():
    h, c = design(4)
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE)
    cen = centroids(mesh)
    for k, (x, y, z) in enumerate(cen):
        kind = KINDS[mesh.face_kinds[k]]
        ix, iy = min(int(x / P), h.shape[1] - 1), min(int(y / P), h.shape[0] - 1)
        if kind == "top":
            assert z == pytest.approx(h[iy, ix]) and np.allclose(mesh.face_colors[k], c[iy, ix, 0])
        elif kind == "bottom":
            assert z == pytest.approx(-T) and np.allclose(mesh.face_colors[k], BASE)
        else:
            # a wall on a cell boundary: it belongs to the taller of the two cells beside it; below
            # the plate's top it is the plate's side, which continues the border bar's outer wall
            axis = 0 if kind in ("-x", "+x") else 1
            coord = (x, y)[axis] / P
            edge = int(round(coord))
            side = edge - 1 if kind in ("+x", "+y") else edge  # the cell whose face this is
            cell = (iy, side) if axis == 0 else (side, ix)
            assert abs(coord - edge) < 1e-9 and kind != "base"
            assert h[cell] >= z if z > 0 else edge in (0, h.shape[1 - axis])
            np.testing.assert_allclose(mesh.face_colors[k], c[cell][KINDS.index(kind)])


def test_a_zero_height_bar_shows_its_top_colour_on_the_plate():
    h = np.array([[0.0, 1.0]])
    c = np.zeros((1, 2, 3))
    c[0, 0] = (1.0, 0.0, 0.0)
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE)
    cen = centroids(mesh)
    on_plate = (cen[:, 2] == 0.0) & (cen[:, 0] < P)
    assert on_plate.sum() == 2 and np.allclose(mesh.face_colors[on_plate], (1.0, 0.0, 0.0))


@pytest.mark.parametrize("border_height", [None, 0.0, 4.0])
def test_a_border_makes_one_closed_body_with_the_frame_volume(border_height):
    h, c = design(5)
    b = 0.75
    mesh = build_mesh(h, c, P, base_thickness_mm=T, base_color=BASE, border_mm=b, border_height_mm=border_height)
    assert check_closed(mesh) == []
    rim = h.max() if border_height is None else border_height
    ny, nx = h.shape
    frame = ((nx * P + 2 * b) * (ny * P + 2 * b) - nx * ny * P * P) * (rim + T)
    tm = mesh.trimesh()
    assert tm.volume == pytest.approx(h.sum() * P * P + h.size * P * P * T + frame, rel=1e-9)
    lo, hi = tm.bounds
    np.testing.assert_allclose(lo, [-b, -b, -T])
    np.testing.assert_allclose(hi, [nx * P + b, ny * P + b, max(h.max(), rim)])
    cen = centroids(mesh)
    frame_faces = (cen[:, 0] < 0) | (cen[:, 0] > nx * P) | (cen[:, 1] < 0) | (cen[:, 1] > ny * P)
    assert frame_faces.any()
    np.testing.assert_allclose(mesh.face_colors[frame_faces], np.tile(BASE, (frame_faces.sum(), 1)))
    assert {KINDS[k] for k in mesh.face_kinds[frame_faces]} == {"base", "bottom"}


def test_bad_input():
    with pytest.raises(InputError, match="base_thickness_mm: 0.0 is outside"):
        build_mesh(np.ones((2, 2)), np.zeros((2, 2, 3)), P, base_thickness_mm=0.0)
    with pytest.raises(InputError, match="heights: contains NaN"):
        build_mesh(np.full((2, 2), np.nan), np.zeros((2, 2, 3)), P, base_thickness_mm=1.0)
    with pytest.raises(InputError, match="colors: axis 1 must have length 2"):
        build_mesh(np.ones((2, 2)), np.zeros((2, 3, 3)), P, base_thickness_mm=1.0)
    with pytest.raises(InputError, match=r"colors: axis -1 must have length 3, got shape \(2, 2, 4\)"):  # RGBA
        build_mesh(np.ones((2, 2)), np.zeros((2, 2, 4)), P, base_thickness_mm=1.0)
    with pytest.raises(InputError, match=r"colors: axis 2 must have length 5, got shape \(2, 2, 2, 3\)"):  # 2 faces
        build_mesh(np.ones((2, 2)), np.zeros((2, 2, 2, 3)), P, base_thickness_mm=1.0)
    with pytest.raises(InputError, match="border_mm: -0.5 is outside"):
        build_mesh(np.ones((2, 2)), np.zeros((2, 2, 3)), P, base_thickness_mm=1.0, border_mm=-0.5)
    with pytest.raises(InputError, match="border_height_mm: nan is outside"):
        build_mesh(np.ones((2, 2)), np.zeros((2, 2, 3)), P, base_thickness_mm=1.0, border_mm=1.0,
                   border_height_mm=float("nan"))
