"""The geometric bounds on design quality: the top-area theorem on random designs, the shared-top bound."""

import numpy as np
import pytest

from vdinv.bounds import shared_top_bound, targets_at_tops, top_fraction_bound
from vdinv.cameras import View
from vdinv.colorimetry import delta_e_2000
from vdinv.heightfield import Canvas, render_view
from vdinv.optimize import ridges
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


def test_targets_at_tops_follow_the_straight_down_image():
    """Azimuth 90 straight down: image right is +x and image up is +y (method.md section 4)."""
    v = View(azimuth_deg=90.0, elevation_deg=90.0, projection="orthographic", resolution=(8, 6), extent_mm=4.0)
    target = np.zeros((6, 8, 3))
    target[..., 0] = np.arange(8)[None, :]  # column index
    target[..., 1] = np.arange(6)[:, None]  # row index
    at = targets_at_tops(v, target, (6, 8), 0.5)  # the grid fills the image: one pixel per bar
    np.testing.assert_array_equal(at[..., 0], np.broadcast_to(np.arange(8), (6, 8)))
    np.testing.assert_array_equal(at[..., 1], np.broadcast_to(np.arange(6)[::-1, None], (6, 8)))
