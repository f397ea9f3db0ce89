"""The bound on two opposite perspective views (vdinv.perspective_bounds): its image measures
against the cameras, its denominators against exact images of the plate and of the grid's box,
and designs scored by ray casting (each face in its best colour) against the bound."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from vdinv.bounds import RHOS, _colour_minima
from vdinv.cameras import frame, rays
from vdinv.colorimetry import delta_e_2000
from vdinv.heightfield import first_hits
from vdinv.perspective_bounds import central_measure, edge_measure, eye_pair, perspective_opposite_bound
from vdinv.scenes import load_scene

GREEN, BLUE = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def figure1():
    """The shipped Figure 1 scene's views 0 (green, azimuth 0) and 2 (blue, azimuth 180)."""
    scene = load_scene("scenes/figure1-rgb.toml")
    views = [v.camera() for v in scene.views]
    g = scene.grid
    return views[0], views[2], eye_pair(views[0], views[2], (g.ny, g.nx), g.pitch_mm, g.max_height_mm)


def _image(view, points, size):
    """Image-plane coordinates (unit distance) of world points (n, 3) in ``view``."""
    f = frame(view, size)
    d = points - f.back(view.distance_mm)
    depth = d @ f.forward
    return np.stack([d @ f.right / depth, d @ f.up / depth], axis=-1)


def _area(polygon):
    """The area of a convex polygon whose vertices are given in any order (the hull's, by angle)."""
    centre = polygon.mean(axis=0)
    p = polygon[np.argsort(np.arctan2(*(polygon - centre).T[::-1]))]
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - p[:, 1] * np.roll(p[:, 0], -1)))


def test_the_image_measure_is_the_cameras_jacobian(figure1):
    """Per unit of top area at height z, a view's image measure is ``j(k) / (H - z)^2``
    (``dk = dx / (H - z)``, ``deta = dy / (H - z)``): finite differences of the camera."""
    view_a, view_c, pair = figure1
    size = (pair.lx, pair.ly)
    rng = np.random.default_rng(0)
    points = rng.uniform([0.0, 0.0, 0.0], [pair.lx, pair.ly, pair.k_h], (200, 3))
    step = 1e-5
    for view, name, k in ((view_a, "a", (points[:, 0] - pair.a) / (pair.H - points[:, 2])),
                          (view_c, "c", (pair.c - points[:, 0]) / (pair.H - points[:, 2]))):
        dx = (_image(view, points + [step, 0, 0], size) - _image(view, points - [step, 0, 0], size)) / (2 * step)
        dy = (_image(view, points + [0, step, 0], size) - _image(view, points - [0, step, 0], size)) / (2 * step)
        jacobian = np.abs(dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0])
        np.testing.assert_allclose(jacobian, pair.density(name, k) / (pair.H - points[:, 2]) ** 2, rtol=1e-6)


def test_object_measures_of_the_plate_and_of_the_grid_box(figure1):
    """A flat design's object pixels are exactly the central planes' measure with no shadow at the
    far end (the image of the plate's top, a quadrilateral); the full 4 mm box's image lies within
    the bound of the tallest far end plus the two outer bands, and close to it."""
    view_a, view_c, pair = figure1
    size = (pair.lx, pair.ly)
    plate = np.array([[x, y, 0.0] for x in (0.0, pair.lx) for y in (0.0, pair.ly)])
    box = np.array([[x, y, z] for x in (0.0, pair.lx) for y in (0.0, pair.ly) for z in (0.0, pair.k_h)])
    for view, name in ((view_a, "a"), (view_c, "c")):
        assert _area(_image(view, plate, size)) == pytest.approx(pair.band * central_measure(pair, name, 0.0),
                                                                 rel=1e-9)
        exact = ConvexHull(_image(view, box, size)).volume  # (a 2D hull's volume is its area)
        bound = pair.band * central_measure(pair, name, pair.z1 - pair.z0) + edge_measure(pair, name)
        assert exact <= bound <= exact * 1.001


def _scores(heights, view_a, view_c, pitch, pixels, weights=np.linspace(0.3, 0.7, 21)):
    """The least ``max(E_A, E_C)`` over colourings of the faces (green where only A sees a face,
    blue where only C does, the colour minimum of the two at the ratio of their shares where both
    do, for a range of weights), point-sampled at ``pixels`` x ``pixels`` per view by ray casting;
    returns it and the two views' scores."""
    size = (heights.shape[1] * pitch, heights.shape[0] * pitch)
    faces = 5 * heights.size
    counts, objects = [], []
    for view in (view_a, view_c):
        bundle = rays(replace(view, resolution=(pixels, pixels)), size)
        code = first_hits(heights, bundle.origins, bundle.directions, pitch)
        hit = code[code < faces]
        counts.append(np.bincount(hit, minlength=faces).astype(float))
        objects.append(hit.size)
    mus, colours = _colour_minima(tuple(GREEN), tuple(BLUE))
    best = (np.inf, None)
    for w in weights:
        share_a, share_c = w * counts[0] / objects[0], (1 - w) * counts[1] / objects[1]
        both = (share_a > 0) & (share_c > 0)
        colour = np.where((share_c == 0)[:, None], GREEN, BLUE)
        rho = share_c[both] / share_a[both]
        colour[both] = colours[np.clip(np.searchsorted(RHOS, rho), 0, RHOS.size - 1)]
        e_a = float(np.sum(counts[0] * delta_e_2000(np.broadcast_to(GREEN, colour.shape), colour)) / objects[0])
        e_c = float(np.sum(counts[1] * delta_e_2000(np.broadcast_to(BLUE, colour.shape), colour)) / objects[1])
        if max(e_a, e_c) < best[0]:
            best = (max(e_a, e_c), (e_a, e_c))
    return best


def test_no_design_scores_below_the_bound_and_fins_come_close(figure1):
    """The shipped pair's bound (about 1.67; coarse cells here, which only lower it) lies below
    every design tried with each face in its best colour, 512 x 512 rays per view: fins along y at
    columns 5, 24, 43 and 61 score about 1.9 (so this pair can reach 2, unlike its orthographic
    counterpart), ridges every 10 bars and random bars score far above."""
    view_a, view_c, pair = figure1
    bound = perspective_opposite_bound(pair, GREEN, BLUE, cells=(16, 600), coarse=(8, 300)).bound
    assert 1.6 <= bound <= 1.68
    fins = np.zeros((64, 64))
    fins[:, [5, 24, 43, 61]] = pair.k_h
    ridges = np.zeros((64, 64))
    ridges[:, ::10] = pair.k_h
    rng = np.random.default_rng(3)
    designs = {"fins": fins, "ridges": ridges, "random": rng.uniform(0, pair.k_h, (64, 64)),
               "sparse": np.where(rng.random((64, 64)) < 0.08, pair.k_h, 0.0)}
    scores = {name: _scores(h, view_a, view_c, pair.pitch, 512)[0] for name, h in designs.items()}
    assert min(scores.values()) >= bound
    assert scores["fins"] <= 1.2 * bound and scores["fins"] < 2.0
    assert scores["ridges"] > 3.0


def test_the_shipped_pairs_bound_and_its_fins(figure1):
    """With the module's cells: 1.671 at the weight 0.51, its binding plane peaking on single
    columns 3, 23, 43 and 63 (full-height fins 20 bars apart)."""
    _, _, pair = figure1
    result = perspective_opposite_bound(pair, GREEN, BLUE)
    assert result.bound == pytest.approx(1.671, abs=2e-3)
    assert result.weight == pytest.approx(0.51, abs=0.015) and result.peaks == (3, 23, 43, 63)


def test_the_bound_covers_only_the_views_its_argument_holds_for(figure1):
    """None for an orthographic view, for azimuths other than 0 and 180, for eyes at two heights
    or at two y, and for a view whose image crops the grid's box."""
    view_a, view_c, pair = figure1
    shape = (64, 64)
    assert pair is not None and math.isclose(pair.y_e, 16.0) and pair.a < 0 < pair.lx < pair.c
    for a, c in ((replace(view_a, projection="orthographic", extent_mm=48.0), view_c),
                 (replace(view_a, azimuth_deg=90.0), replace(view_c, azimuth_deg=270.0)),
                 (view_a, replace(view_c, elevation_deg=41.0)),
                 (replace(view_a, target_mm=(16.0, 17.0, 0.0)), view_c),
                 (replace(view_a, fov_deg=10.0), view_c),
                 (view_c, view_a)):
        assert eye_pair(a, c, shape, 0.5, 4.0) is None
    turned = eye_pair(replace(view_a, azimuth_deg=360.0), replace(view_c, azimuth_deg=-180.0), shape, 0.5, 4.0)
    assert turned is not None and turned.a == pytest.approx(pair.a) and turned.H == pytest.approx(pair.H)


def test_views_along_y_are_bounded_over_the_transposed_grid(figure1, tmp_path):
    """Views at azimuths 90 and 270 are the shipped pair with x and y swapped (a mirror): the same
    eyes, so the same bound; ``vdinv bounds`` reports such a pair too, in either order."""
    from vdinv.bounds_stage import scene_bounds
    from vdinv.perspective_bounds import transposed

    view_a, view_c, pair = figure1
    along_y = [replace(view_a, azimuth_deg=90.0), replace(view_c, azimuth_deg=270.0)]
    turned = eye_pair(*map(transposed, along_y), (64, 64), 0.5, 4.0)
    assert turned is not None and turned.a == pytest.approx(pair.a) and turned.y_e == pytest.approx(pair.y_e)
    assert eye_pair(*along_y, (64, 64), 0.5, 4.0) is None  # as given, they are no pair along x
    scene = tmp_path / "y.toml"
    views = "".join(f"""
[[views]]
azimuth_deg = {az}
elevation_deg = 40.0
projection = "perspective"
distance_mm = 40.0
fov_deg = 20.0
resolution = [16, 16]
target = {{ color = {color} }}
""" for az, color in ((270.0, [0.0, 0.0, 1.0]), (90.0, [0.0, 1.0, 0.0])))
    scene.write_text(f'name = "y"\n[grid]\nnx = 6\nny = 10\npitch_mm = 0.5\nmax_height_mm = 1.0\ncolors = "faces"\n{views}')
    (entry,) = scene_bounds(load_scene(scene))["pairs"]
    assert entry["kind"] == "perspective-opposite" and entry["views"] == [0, 1] and 0.0 < entry["bound"] < 10.0
    mirror = tmp_path / "x.toml"  # the same scene with x and y swapped: views at 180 and 0
    mirror.write_text(scene.read_text().replace("nx = 6\nny = 10", "nx = 10\nny = 6")
                      .replace("azimuth_deg = 270.0", "azimuth_deg = 180.0").replace("azimuth_deg = 90.0", "azimuth_deg = 0.0"))
    (same,) = scene_bounds(load_scene(mirror))["pairs"]
    assert same["bound"] == entry["bound"] and same["lambda"] == pytest.approx(entry["lambda"])


def test_the_gaps_table_is_the_same_whatever_its_blocks(figure1, monkeypatch):
    """The table of gaps is built a block of end edges at a time to bound its memory: blocks of 3
    edges (the last one short) and one block of them all give the same tables, bit for bit."""
    import vdinv.perspective_bounds as pb

    pair = figure1[2]
    mus = _colour_minima(tuple(GREEN), tuple(BLUE))[0]
    monkeypatch.setattr(pb, "GAP_BLOCK", 3)
    blocked = pb.plane_tables(pair, mus, 0.4, 6, 200)
    monkeypatch.setattr(pb, "GAP_BLOCK", 10 ** 6)
    whole = pb.plane_tables(pair, mus, 0.4, 6, 200)
    assert np.isinf(whole.gaps).any() and (whole.gaps > 0).any()
    for name in ("peaks", "gaps", "starts", "ends"):
        np.testing.assert_array_equal(getattr(blocked, name), getattr(whole, name))
