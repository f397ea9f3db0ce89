"""Gamut: nearest mixes, and hue-preserving minimum-CIEDE2000 mapping."""

import numpy as np

from vdinv.colorimetry import delta_e_2000, linear_rgb_to_lab
from vdinv.gamut import gamut_map, gamut_samples, nearest_printable
from vdinv.printers import load_printer

# an additive palette of five inks: a gamut far smaller than the sRGB cube
CMYKW = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])


def _hue(rgb):
    lab = linear_rgb_to_lab(rgb)
    return np.degrees(np.arctan2(lab[..., 2], lab[..., 1]))


def test_nearest_printable_colour():
    inside = np.array([[0.5, 0.5, 0.5], [0.2, 0.6, 0.6]])
    np.testing.assert_allclose(nearest_printable(inside, CMYKW), inside, atol=1e-3)
    red = nearest_printable(np.array([1.0, 0.0, 0.0]), CMYKW)
    assert np.linalg.norm(red - [1.0, 0.0, 0.0]) > 0.3  # saturated red is no mix of C, M, Y, K, W


def test_samples_are_convex_mixes():
    s = gamut_samples(CMYKW)
    assert len(s) > 1000 and s.min() >= 0 and s.max() <= 1
    np.testing.assert_allclose(nearest_printable(s[:50], CMYKW), s[:50], atol=1e-4)


def test_printable_colours_are_kept_and_others_mapped_close_in_hue():
    inside = np.array([[0.5, 0.5, 0.5], [0.2, 0.6, 0.6], [1.0, 1.0, 0.0]])
    np.testing.assert_array_equal(gamut_map(inside, CMYKW), inside)
    outside = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.9, 0.3, 0.0]])
    mapped = gamut_map(outside, CMYKW)
    np.testing.assert_allclose(nearest_printable(mapped, CMYKW), mapped, atol=1e-4)  # printable
    gap = np.abs((_hue(mapped) - _hue(outside) + 180) % 360 - 180)
    assert gap.max() <= 10.0
    # no worse in CIEDE2000 than the nearest mix in linear RGB
    assert np.all(delta_e_2000(outside, mapped) <= delta_e_2000(outside, nearest_printable(outside, CMYKW)) + 1e-6)


def test_images_keep_their_shape():
    img = np.random.default_rng(0).uniform(0, 1, (5, 7, 3))
    assert gamut_map(img, CMYKW).shape == img.shape
    ideal = load_printer("ideal").primaries
    np.testing.assert_array_equal(gamut_map(img, ideal), img)  # the ideal palette spans the sRGB cube
