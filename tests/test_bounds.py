"""The geometric bounds on design quality: the top-area theorem on random designs, the shared-top
bound, and the opposite-view bound (tops seen from both ends of a row, checked by ray casting)."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from raycast3d import cast

from vdinv.bounds import (
    opposite_top_fraction,
    opposite_view_bound,
    rows_from,
    shadow_envelope,
    shared_top_bound,
    shared_top_lengths,
    shared_top_shares,
    targets_over_tops,
    top_fraction_bound,
)
from vdinv.cameras import View
from vdinv.colorimetry import delta_e_2000
from vdinv.errors import InputError
from vdinv.heightfield import Canvas, render_view
from vdinv.optimize import ridge_direction, ridge_lines, ridges
from vdinv.steps import Step

PITCH, K_H, N = 0.5, 4.0, 16
CANVAS = Canvas(pitch_mm=PITCH)  # base and background black: channel sums are the bars' surface


def one_hot_faces(shape):
    """Per-face colours: channel 0 on tops, channel 1 on the four walls."""
    faces = np.zeros(shape + (5, 2))
    faces[..., 0, 0] = 1.0
    faces[..., 1:, 1] = 1.0
    return faces


def column_fractions(heights, azimuth, elevation):
    size = max(heights.shape) * PITCH
    v = View(azimuth_deg=azimuth, elevation_deg=elevation, projection="orthographic", resolution=(64, 256),
             extent_mm=size * 1.6, target_mm=(heights.shape[1] * PITCH / 2, heights.shape[0] * PITCH / 2, 0.0))
    image = render_view(heights, one_hot_faces(heights.shape), v, CANVAS, Step(name="box"), lateral_samples=1)
    tops, walls = image[..., 0].sum(0), image[..., 1].sum(0)
    seen = tops + walls > 1e-6
    return tops[seen] / (tops[seen] + walls[seen])


@pytest.mark.parametrize("azimuth", [0, 90, 180, 270])
@pytest.mark.parametrize("elevation", [20, 40, 65])
def test_every_column_of_an_axis_aligned_view_shows_the_least_top_fraction(azimuth, elevation):
    bound = top_fraction_bound(PITCH, K_H, elevation)
    rng = np.random.default_rng(azimuth + elevation)
    for _ in range(3):
        heights = rng.uniform(0, K_H, (N, N)) * (rng.random((N, N)) < 0.7)
        assert column_fractions(heights, azimuth, elevation).min() >= bound - 1e-9


def test_the_top_fraction_bound_is_tight_for_full_height_fins():
    """Fins of height k_h whose gaps the shadow covers show tops on just about the bound."""
    elevation = 45.0
    heights = np.zeros((4, 64))
    heights[:, ::9] = K_H  # fins at x = 0, 9, ..., 63 bars: gaps of 8 bars = 4 mm = k_h / tan(45)
    fractions = column_fractions(heights, 0.0, elevation)
    np.testing.assert_allclose(fractions, top_fraction_bound(PITCH, K_H, elevation), atol=1e-3)


def test_ridges_centre_their_pattern():
    h = ridges((2, 23), K_H, 10, "y")
    assert np.flatnonzero(h[0]).tolist() == [1, 11, 21] and np.all(h[0] == h[1])
    assert np.array_equal(ridges((23, 2), K_H, 10, "x"), h.T)
    wide = ridges((1, 64), K_H, 10, "y", 2)[0]
    assert np.flatnonzero(wide).tolist() == [c + k for c in range(1, 62, 10) for k in (0, 1)]  # one floor bar each side
    wide = ridges((1, 25), K_H, 10, "y", 9)[0]
    assert np.flatnonzero(wide).tolist() == list(range(3, 12)) + list(range(13, 22))  # no ridge cut by the grid's ends


def test_ridges_along_an_orthographic_view_are_straight_along_its_azimuth():
    for azimuth, axis in ((90.0, "y"), (270.0, "y"), (0.0, "x"), (180.0, "x")):
        v = View(azimuth_deg=azimuth, elevation_deg=40.0, extent_mm=20.0)
        lines = ridge_lines(v, (23 * PITCH, 21 * PITCH))
        assert lines.focus is None and lines.axis == axis
        for width in (1, 2):
            np.testing.assert_array_equal(ridges((21, 23), K_H, 10, "view", width, lines=lines, pitch_mm=PITCH),
                                          ridges((21, 23), K_H, 10, axis, width))


def test_ridges_along_an_azimuth_cover_the_grid_in_parallel_runs():
    """0 and 90 degrees are the straight ridges; 45 the staircase of single cells along the
    diagonal, one every ``period`` cells in every row and every column, corners included; other
    azimuths runs of ``width`` cells per row or column, all the same distance apart."""
    for azimuth, axis in ((0.0, "x"), (90.0, "y")):
        for width in (1, 3):
            np.testing.assert_array_equal(ridges((21, 23), K_H, 10, "azimuth", width, lines=ridge_direction(azimuth),
                                                 pitch_mm=PITCH), ridges((21, 23), K_H, 10, axis, width))
    stairs = ridges((30, 24), K_H, 7, "azimuth", lines=ridge_direction(45.0), pitch_mm=PITCH) > 0
    iy, ix = np.mgrid[0:30, 0:24]
    family = (ix - iy) % 7
    np.testing.assert_array_equal(stairs, family == family[stairs][0])  # every cell of one diagonal family
    assert ridge_direction(135.0).axis == "y" and ridge_direction(30.0).axis == "x"
    for azimuth in (30.0, 120.0):
        h = ridges((24, 26), K_H, 6, "azimuth", 2, lines=ridge_direction(azimuth), pitch_mm=PITCH) > 0
        rows = h if ridge_direction(azimuth).axis == "y" else h.T  # one run of 2 cells each 6 across, per row
        for row in rows:
            starts = np.flatnonzero(np.diff(row.astype(int)) == 1) + 1  # a run cut by the grid's start aside
            assert len(starts) >= 3 and np.all(np.diff(starts) == 6) and np.all(row[starts[starts < row.size - 1] + 1])


def test_ridges_along_a_perspective_view_fan_out_from_below_its_eye_and_hide_its_side_walls():
    """Figure 1's view 1: its rays cross straight ridges at up to 10 degrees and see their side walls;
    ridges through the ground point below its eye run along its rays, connected row to row."""
    v = View(azimuth_deg=90.0, elevation_deg=40.0, projection="perspective", resolution=(128, 128),
             distance_mm=120.0, fov_deg=20.0)
    lines = ridge_lines(v, (64 * PITCH, 64 * PITCH))
    eye = np.array([16.0, 16.0 - 120.0 * math.cos(math.radians(40.0))])
    np.testing.assert_allclose(lines.focus, eye, atol=1e-9)
    faces = np.zeros((64, 64, 5, 2))
    faces[..., [0, 3, 4], 0] = 1.0  # tops, -y and +y walls
    faces[..., 1:3, 1] = 1.0  # -x and +x walls: the side walls for this view
    side = {}
    for along in ("y", "view"):
        heights = ridges((64, 64), K_H, 10, along, lines=lines, pitch_mm=PITCH)
        image = render_view(heights, faces, v, CANVAS, Step(name="hard"))
        side[along] = image[..., 1].sum() / (image.sum(-1) > 0).sum()
    assert side["view"] < 0.5 * side["y"]
    fan = ridges((64, 64), K_H, 10, "view", 2, lines=lines, pitch_mm=PITCH) > 0
    middle = np.flatnonzero(fan[32])
    assert middle.tolist() == np.flatnonzero(ridges((1, 64), K_H, 10, "y", 2)[0]).tolist()
    for row, below in zip(fan[1:], fan[:-1]):  # each run of 2 moves by at most one cell a row: no gaps
        assert np.all(row <= (below | np.roll(below, 1) | np.roll(below, -1)) | ~below.any())
    spacing = [np.diff(np.flatnonzero(np.diff(fan[j].astype(int)) == 1)[1:-1]).mean() for j in (0, 32, 63)]
    assert spacing[0] < 10 < spacing[2]  # closer towards the eye, wider away from it (interior ridges)


def test_top_fraction_bound_values():
    assert top_fraction_bound(0.5, 4.0, 45.0) == pytest.approx(0.5 / 4.5)
    assert top_fraction_bound(0.5, 4.0, 90.0) == 1.0


def test_shared_top_bound_is_zero_without_conflict_and_below_simple_designs():
    white, black = np.ones(3), np.zeros(3)
    assert shared_top_bound(white, np.ones((4, 3)), 0.2).bound == pytest.approx(0.0, abs=1e-6)
    f = 0.2
    result = shared_top_bound(white, np.full((2, 3), 0.2), f)
    assert result.bound > 1.0
    # a design with tops of one colour c covering exactly f of view A: max(f dE(A, c), dE(B, c)) over c
    levels = np.linspace(0, 1, 9)
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    achievable = np.maximum(f * delta_e_2000(np.broadcast_to(white, grid.shape), grid),
                            delta_e_2000(np.full(grid.shape, 0.2), grid)).min()
    assert result.bound <= achievable + 1e-9
    assert shared_top_bound(black, np.full((1, 3), 0.2), f).bound > 0.0


def test_the_targets_over_tops_are_every_pixel_the_grid_covers():
    """Straight down, azimuth 90: image right is +x and image up is +y (method.md section 4). A
    grid that fills the image gives every pixel; one that covers part of a pixel row gives that
    row too, and no pixel farther than half a pixel diagonal from the footprint."""
    v = View(azimuth_deg=90.0, elevation_deg=90.0, projection="orthographic", resolution=(8, 6), extent_mm=4.0)
    target = np.zeros((6, 8, 3))
    target[..., 0] = np.arange(8)[None, :]  # column index
    target[..., 1] = np.arange(6)[:, None]  # row index
    at = targets_over_tops(v, target, (6, 8), 0.5)  # the grid fills the image: one pixel per bar
    assert sorted(map(tuple, at[:, :2].astype(int))) == [(c, r) for c in range(8) for r in range(6)]
    centred = replace(v, resolution=(16, 12))  # pixels of 0.25 mm: the grid 8 x 6 bars of 0.5 mm at the centre
    big = np.zeros((12, 16, 3))
    big[..., 0], big[..., 1] = np.arange(16)[None, :], np.arange(12)[:, None]
    small = targets_over_tops(centred, big, (3, 3), 0.5)  # a 1.5 mm grid, off-centre by the target's place
    cols, rows = small[:, 0].astype(int), small[:, 1].astype(int)
    assert sorted(set(cols)) == list(range(5, 11)) and sorted(set(rows)) == list(range(3, 9)) and len(small) == 36
    shifted = replace(centred, target_mm=(0.6, 0.7, 0.0))  # the footprint's edges now cross pixels: those count
    cols = targets_over_tops(shifted, big, (3, 3), 0.5)[:, 0].astype(int)
    assert sorted(set(cols)) == list(range(5, 12))  # x from -1.4 mm: 0 falls in column 5, 1.5 mm in column 11
    turned = replace(centred, azimuth_deg=45.0)  # a diamond of pixels around the footprint's square
    assert 36 < len(targets_over_tops(turned, big, (3, 3), 0.5)) < 64


def seen_from(heights, points, elevation, towards_plus_x):
    """Whether each point (P, 3) just above a top sees an orthographic camera along the rows: by
    the reference ray caster, a ray from the point towards the camera hits nothing."""
    el = math.radians(elevation)
    back = np.array([math.cos(el) if towards_plus_x else -math.cos(el), 0.0, math.sin(el)])
    hit = cast(heights, np.ones(heights.shape + (1,)), PITCH, points, np.broadcast_to(back, points.shape), [1.0],
               0.0, [0.0])
    return hit[:, 0] == 0.0


@pytest.mark.parametrize("elevations", [(45.0, 45.0), (40.0, 60.0)])
def test_shared_top_lengths_match_ray_casting(elevations):
    """A at the row's start (azimuth 0, looking towards +x), C at its end (azimuth 180)."""
    rng = np.random.default_rng(int(sum(elevations)))
    rows, n, samples = 3, 24, 200
    heights = rng.uniform(0, K_H, (rows, n)) * (rng.random((rows, n)) < 0.6)
    x = (np.arange(n * samples) + 0.5) * PITCH / samples
    ix = np.arange(n * samples) // samples
    measured = []
    for r in range(rows):
        points = np.stack([x, np.full_like(x, (r + 0.5) * PITCH), heights[r, ix] + 1e-9], -1)
        both = seen_from(heights, points, elevations[0], False) & seen_from(heights, points, elevations[1], True)
        measured.append(both.sum() * PITCH / samples)
    exact = shared_top_lengths(heights, PITCH, *elevations)
    np.testing.assert_allclose(exact, measured, atol=2 * n * PITCH / samples)
    assert exact.min() > 0.0


def test_shared_top_shares_use_each_views_image_of_the_rows():
    """The denominators: each view's image of the bars, measured on a resolved render (all faces one colour)."""
    rng = np.random.default_rng(3)
    heights = rng.uniform(0, K_H, (2, 16))
    elevation = 40.0
    lengths = shared_top_lengths(heights, PITCH, elevation, elevation).sum()
    shares = shared_top_shares(heights, PITCH, elevation, elevation)
    for azimuth, share in zip((0.0, 180.0), shares):
        v = View(azimuth_deg=azimuth, elevation_deg=elevation, projection="orthographic", resolution=(1200, 1200),
                 extent_mm=12.0, target_mm=(4.0, 0.5, 0.0))
        image = render_view(heights, np.ones(heights.shape + (1,)), v, CANVAS, Step(name="box"), lateral_samples=1)
        pixel = v.extent_mm / v.width
        rows_image = image.sum() * pixel**2 / PITCH  # summed over the rows: mm on the image plane
        image_length = rows_image / math.sin(math.radians(elevation))  # in units of top length
        assert share == pytest.approx(lengths / image_length, rel=2e-3)


@pytest.mark.parametrize("elevation", [40.0, 45.0])
def test_no_design_shows_fewer_shared_tops_than_the_opposite_view_bound(elevation):
    n = 64
    bound = opposite_top_fraction(PITCH, K_H, n * PITCH, elevation, elevation)
    rng = np.random.default_rng(int(elevation))
    designs = [rng.uniform(0, K_H, (8, n)) * (rng.random((8, n)) < q) for q in (0.1, 0.3, 0.7, 1.0)]
    fins = []  # full-height one-bar fins every `gap` bars from bar `start`
    for gap in range(8, 25):
        for start in range(gap):
            fins.append(np.zeros(n))
            fins[-1][start::gap] = K_H
    fins = np.array(fins)
    designs.append(fins)
    for heights in designs:
        assert min(shared_top_shares(heights, PITCH, elevation, elevation)) >= bound - 1e-12
    # a descent from the best fins never crosses the bound, and the best design meets it within 3%
    best = min(fins, key=lambda row: min(shared_top_shares(row[None], PITCH, elevation, elevation)))
    score = min(shared_top_shares(best[None], PITCH, elevation, elevation))
    for _ in range(300):
        trial = best.copy()
        k = rng.integers(n)
        trial[k] = rng.uniform(0, K_H) if rng.random() < 0.5 else rng.choice([0.0, K_H])
        trial_score = min(shared_top_shares(trial[None], PITCH, elevation, elevation))
        assert trial_score >= bound - 1e-12
        if trial_score <= score:
            best, score = trial, trial_score
    assert score <= 1.03 * bound


def test_opposite_top_fraction_values():
    # Figure 6: rows of 32 mm at 45 degrees: four one-bar peaks, W = 8 mm, M = 2 mm
    assert opposite_top_fraction(0.5, 4.0, 32.0, 45.0, 45.0) == pytest.approx(2.0 / 34.0)
    # one long row: K p / (L + K W) with K = L / (p + W) peaks in the limit
    assert opposite_top_fraction(0.5, 4.0, 1e4, 45.0, 45.0) == pytest.approx(0.5 / 8.5, rel=1e-3)
    assert opposite_top_fraction(0.5, 4.0, 32.0, 45.0, 45.0, base_depth_mm=2.0) < 2.0 / 34.0


def test_shared_top_bound_finds_the_compromise_colour():
    """White against black: the best shared colour is a grey (chroma only adds to CIEDE2000 from a
    neutral), so the inner minimum is one-dimensional; green against blue needs the local minima
    of the grid (the lowest grid point is green itself, the minimum a dark blue-grey)."""
    f = 0.06
    lightness = np.linspace(0.0, 1.0, 20001)[:, None] * np.ones(3)
    exact = max(f * (delta_e_2000(np.ones_like(lightness), lightness)
                     + lam * delta_e_2000(np.zeros_like(lightness), lightness)).min() / (1 + lam) for lam in [1.0])
    result = shared_top_bound(np.ones(3), np.zeros((1, 3)), f)
    assert result.lam == 1.0 and result.bound == pytest.approx(exact, rel=1e-4)
    green, blue = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    result = shared_top_bound(green, blue[None], f)
    levels = np.linspace(0, 1, 41)
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    brute = f * (delta_e_2000(np.broadcast_to(green, grid.shape), grid)
                 + result.lam * delta_e_2000(np.broadcast_to(blue, grid.shape), grid)).min() / (1 + result.lam)
    assert result.bound <= brute + 1e-9
    assert result.bound < f * result.lam * float(delta_e_2000(green[None], blue[None])[0]) / (1 + result.lam)
    # the samples behind opposite_view_bound: never above the 41^3 grid either
    from vdinv.bounds import RHOS, _colour_minima

    mus, _ = _colour_minima(tuple(green), tuple(blue))
    to_green = delta_e_2000(np.broadcast_to(green, grid.shape), grid)
    to_blue = delta_e_2000(np.broadcast_to(blue, grid.shape), grid)
    for k in range(0, 60, 3):
        assert mus[k] <= (to_green + RHOS[k] * to_blue).min() + 1e-9


def test_rows_from_run_away_from_each_camera():
    """Seen from the other end, the same tops are shared: swapping A and C swaps the elevations."""
    rng = np.random.default_rng(5)
    h = rng.uniform(0, K_H, (5, 7))
    for a, c in ((0.0, 180.0), (90.0, 270.0)):
        np.testing.assert_allclose(shared_top_lengths(rows_from(h, a), PITCH, 40.0, 60.0),
                                   shared_top_lengths(rows_from(h, c), PITCH, 60.0, 40.0))
    assert rows_from(h, 90.0)[2, 4] == h[4, 2] and rows_from(h, 180.0)[1, 0] == h[1, -1]
    with pytest.raises(InputError, match="azimuth_deg"):
        rows_from(h, 45.0)


BOUNDS_SCENE = """name = "three-sides"
[grid]
nx = 12
ny = 6
pitch_mm = 0.5
max_height_mm = 2.0
colors = "faces"
[[views]]
azimuth_deg = 0.0
elevation_deg = 45.0
extent_mm = 9.0
resolution = [16, 16]
target = { color = [1.0, 1.0, 1.0] }
[[views]]
azimuth_deg = 180.0
elevation_deg = 45.0
extent_mm = 9.0
resolution = [16, 16]
target = { color = [0.0, 0.0, 0.0] }
[[views]]
azimuth_deg = 90.0
elevation_deg = 90.0
extent_mm = 9.0
resolution = [16, 16]
target = { color = [0.5, 0.5, 0.5] }
[[views]]
azimuth_deg = 90.0
elevation_deg = 30.0
projection = "perspective"
distance_mm = 40.0
fov_deg = 20.0
resolution = [16, 16]
target = { color = [1.0, 0.0, 0.0] }
"""


def test_scene_bounds_cover_the_pairs_the_arguments_hold_for(tmp_path):
    from vdinv.bounds_stage import scene_bounds
    from vdinv.scenes import load_scene

    (tmp_path / "scene.toml").write_text(BOUNDS_SCENE)
    scene = load_scene(tmp_path / "scene.toml")
    heights = ridges((6, 12), 2.0, 4, "y")
    result = scene_bounds(scene, heights)
    oblique = round(top_fraction_bound(0.5, 2.0, 45.0), 4)
    assert [v["top_fraction"] for v in result["views"]] == [oblique, oblique, 1.0, None]
    pairs = {(p["kind"], tuple(p["views"])): p for p in result["pairs"]}
    # the perspective view takes part in none
    assert set(pairs) == {("shared-top", (0, 2)), ("shared-top", (1, 2)), ("opposite", (0, 1))}
    opposite = pairs["opposite", (0, 1)]
    fraction = opposite_top_fraction(0.5, 2.0, 6.0, 45.0, 45.0)
    assert opposite["top_fraction"] == round(fraction, 4)
    assert opposite["bound"] == pytest.approx(
        opposite_view_bound(np.ones(3), np.zeros(3), 0.5, 2.0, 6.0, 45.0, 45.0).bound, abs=1e-3)
    shares = shared_top_shares(rows_from(heights, 0.0), 0.5, 45.0, 45.0)
    assert opposite["design_shared_top_shares"] == [round(s, 4) for s in shares]
    assert min(shares) >= fraction - 1e-4
    assert "design_shared_top_shares" not in scene_bounds(scene)["pairs"][-1]


def test_bounds_command_writes_bounds_json_and_refuses_a_design_of_another_grid(tmp_path, capsys):
    from vdinv.cli import main
    from vdinv.designs import Design, save

    (tmp_path / "scene.toml").write_text(BOUNDS_SCENE)
    assert main(["bounds", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "out")]) == 0
    result = json.loads((tmp_path / "out" / "bounds.json").read_text())
    assert {p["kind"] for p in result["pairs"]} == {"shared-top", "opposite"}
    assert "opposite              0, 1" in capsys.readouterr().out
    save(Design(np.zeros((4, 4)), np.zeros((4, 4, 3)), 0.5), tmp_path / "design.npz")
    assert main(["bounds", str(tmp_path / "scene.toml"), "--design", str(tmp_path / "design.npz")]) == 2
    assert f"error: {tmp_path / 'design.npz'}: has 4 x 4 bars, the scene's grid is 12 x 6" in capsys.readouterr().err
    save(Design(np.full((6, 12), 2.5), np.zeros((6, 12, 3)), 0.5), tmp_path / "tall.npz")  # the grid's are <= 2 mm
    assert main(["bounds", str(tmp_path / "scene.toml"), "--design", str(tmp_path / "tall.npz")]) == 2
    assert "tall.npz: bars up to 2.5 mm, and the bounds hold for bars within the scene's grid.max_height_mm (2 mm)" in (
        capsys.readouterr().err)
    # a view whose pixels are all far wider than the grid sees nothing of it, as the design stage says
    (tmp_path / "wide.toml").write_text(BOUNDS_SCENE.replace("extent_mm = 9.0", "extent_mm = 1e6", 1))
    assert main(["bounds", str(tmp_path / "wide.toml")]) == 2
    assert f"{tmp_path / 'wide.toml'}: views[0]: no pixel of this view sees the grid" in capsys.readouterr().err


def test_tops_are_shared_where_the_shadow_envelope_touches_them():
    rng = np.random.default_rng(11)
    row = rng.uniform(0, K_H, 20) * (rng.random(20) < 0.6)
    samples = 400
    x = (np.arange(20 * samples) + 0.5) * PITCH / samples
    touching = np.isclose(shadow_envelope(row, PITCH, 40.0, 55.0, x), row[np.arange(x.size) // samples], atol=0.0)
    measured = touching.sum() * PITCH / samples
    assert measured == pytest.approx(shared_top_lengths(row[None], PITCH, 40.0, 55.0)[0], abs=2 * 20 * PITCH / samples)


def test_each_cell_of_the_far_ends_search_takes_its_own_weight():
    """Figure 1's orthographic pair (green and blue at 40 degrees): a design's mean far ends lie in
    one cell, which may take its own lambda. The best single lambda for all cells gave 2.011; a
    review's search over rows found designs down to 2.037, so the bound lies between."""
    result = opposite_view_bound(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 4.0, 32.0, 40.0, 40.0)
    assert 2.025 <= result.bound <= 2.037


def test_the_opposite_view_bound_is_attained_by_fins_with_compromise_tops():
    """Figure 6's pair: fins every 17 bars from bar 6 leave each far end a shadow line 1 mm high, so
    both views show tops seen by both on 2 / 33 of their image; grey tops (L* 50) then score
    2 / 33 of dE(white, grey) = dE(black, grey) in each view, and no design can do better."""
    n = 64
    fins = np.zeros((1, n))
    fins[0, 6::17] = K_H
    assert shared_top_shares(fins, PITCH, 45.0, 45.0) == pytest.approx((2 / 33, 2 / 33))
    grey = np.full((1, 3), 0.18418495656149977)
    attained = 2 / 33 * float(delta_e_2000(np.ones((1, 3)), grey)[0])
    assert attained == pytest.approx(2 / 33 * float(delta_e_2000(np.zeros((1, 3)), grey)[0]), rel=1e-4)
    result = opposite_view_bound(np.ones(3), np.zeros(3), PITCH, K_H, n * PITCH, 45.0, 45.0)
    assert attained * 0.995 <= result.bound <= attained
    # it sharpens the bound through the shorter of the two images
    simple = shared_top_bound(np.ones(3), np.zeros((1, 3)), opposite_top_fraction(PITCH, K_H, n * PITCH, 45.0, 45.0))
    assert result.bound > simple.bound


def test_least_shared_length_is_the_convex_envelope_of_the_peak_count_minimum():
    from vdinv.bounds import _least_shared_length

    s, z = _least_shared_length(0.5, 32.0, 8.0, 8.0)
    np.testing.assert_allclose(s, [0.0, 2.0, 8.0])
    np.testing.assert_allclose(z, [2.0, 2.0, 2.5])
    grid = np.linspace(0.0, 8.0, 801)
    exact = np.min([np.maximum(k * 0.5, 32.0 - 8.0 * k + grid) for k in range(1, 65)], axis=0)
    assert np.all(np.interp(grid, s, z) <= exact + 1e-12)


def test_scene_bounds_skip_views_that_crop_the_grid(tmp_path):
    from vdinv.bounds_stage import scene_bounds
    from vdinv.scenes import load_scene

    (tmp_path / "scene.toml").write_text(BOUNDS_SCENE.replace("extent_mm = 9.0", "extent_mm = 4.0", 1))
    result = scene_bounds(load_scene(tmp_path / "scene.toml"))
    assert result["views"][0]["top_fraction"] is None  # view 0 sees only part of the rows
    assert {(p["kind"], tuple(p["views"])) for p in result["pairs"]} == {("shared-top", (1, 2))}
