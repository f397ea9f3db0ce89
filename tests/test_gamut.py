"""Gamut: nearest mixes, the lattice of mixes, hue-preserving minimum-CIEDE2000 mapping, and the
distance to the nearest printable colour."""

import itertools
import math

import numpy as np
import pytest

from vdinv.colorimetry import delta_e_2000, linear_rgb_to_lab
from vdinv.gamut import MAX_SAMPLES, distance_to_gamut, gamut_map, gamut_samples, lattice_weights, nearest_printable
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


def test_the_lattice_holds_every_mix_once_and_large_palettes_stay_within_the_sample_budget():
    for parts, m in ((1, 5), (2, 4), (3, 6), (5, 4)):
        brute = [c + (m - sum(c),) for c in itertools.product(range(m + 1), repeat=parts - 1) if sum(c) <= m]
        np.testing.assert_array_equal(lattice_weights(parts, m), np.array(brute) / m)  # the same mixes, in order
    for k in (8, 12, 40):  # (m + 1)^(k - 1) candidates would be 6e7 to 1e36: the lattice is built directly
        samples = gamut_samples(np.random.default_rng(k).uniform(0, 1, (k, 3)))
        assert k <= len(samples) <= MAX_SAMPLES and len(samples) in {math.comb(m + k - 1, k - 1) for m in range(1, 65)}


def test_the_distance_to_the_gamut_is_to_the_nearest_mix_of_any_hue():
    """Against every sample by brute force: the least CIEDE2000 (a different hue may be nearer than
    the hue-preserving mapping's choice); 0 inside the gamut."""
    rng = np.random.default_rng(3)
    colours = np.concatenate([rng.uniform(0, 1, (12, 3)), [[0.9, 0.34, 0.24], [0.5, 0.5, 0.5]]])
    samples = gamut_samples(CMYKW)
    brute = np.array([delta_e_2000(np.broadcast_to(c, samples.shape), samples).min() for c in colours])
    inside = np.linalg.norm(nearest_printable(colours, CMYKW) - colours, axis=1) < 1e-4
    found = distance_to_gamut(colours, CMYKW)
    np.testing.assert_allclose(found[~inside], brute[~inside], rtol=1e-9)
    assert np.all(found[inside] == 0) and inside[-1]
    assert np.all(found <= delta_e_2000(colours, gamut_map(colours, CMYKW)) + 1e-9)
    assert distance_to_gamut(colours.reshape(2, 7, 3), CMYKW).shape == (2, 7)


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


def test_the_hue_preserving_map_takes_the_least_ciede2000_of_every_mix_within_the_window():
    """Against every sample by brute force, on the filament palette (few mixes near a saturated
    hue) and the inks: a colour with samples within 10 degrees of its hue goes to their least
    CIEDE2000 mix, one without (or a near-grey) to the least of any hue. The review's colours
    mapped 5.9 and 6.8 above the least when the search took only the 64 mixes nearest in CIELAB."""
    rng = np.random.default_rng(11)
    for palette in (load_printer("fdm-4color").primaries, CMYKW):
        colours = np.concatenate([rng.uniform(0, 1, (40, 3)) ** 2, [[0.9, 0.1, 0.9], [0.623, 0.498, 0.037],
                                                                    [0.4, 0.42, 0.41]]])
        samples = gamut_samples(palette)
        lab_c, lab_s = linear_rgb_to_lab(colours), linear_rgb_to_lab(samples)
        hue_s = np.degrees(np.arctan2(lab_s[:, 2], lab_s[:, 1]))
        mapped = gamut_map(colours, palette)
        inside = np.linalg.norm(nearest_printable(colours, palette) - colours, axis=1) < 1e-4
        windows = 0
        for c, lab, got, kept in zip(colours, lab_c, mapped, inside, strict=True):
            if kept:
                np.testing.assert_array_equal(got, c)
                continue
            gap = np.abs((hue_s - np.degrees(np.arctan2(lab[2], lab[1])) + 180) % 360 - 180)
            window = (gap <= 10.0) if np.hypot(lab[1], lab[2]) >= 5.0 else np.zeros(len(samples), bool)
            among = samples[window] if window.any() else samples
            least = delta_e_2000(np.broadcast_to(c, among.shape), among).min()
            assert delta_e_2000(c, got) == pytest.approx(least, rel=1e-9, abs=1e-9)
            windows += bool(window.any())
        assert 5 <= windows < len(colours)  # both kinds of colour were mapped


def test_images_keep_their_shape():
    img = np.random.default_rng(0).uniform(0, 1, (5, 7, 3))
    assert gamut_map(img, CMYKW).shape == img.shape
    ideal = load_printer("ideal").primaries
    np.testing.assert_array_equal(gamut_map(img, ideal), img)  # the ideal palette spans the sRGB cube
