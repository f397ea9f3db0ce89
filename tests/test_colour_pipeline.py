"""Targets, colour conversions and scores: known values, encodings, bad input."""

import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from vdinv.colorimetry import delta_e_2000, linear_rgb_to_lab, statistics
from vdinv.errors import InputError
from vdinv.imaging import read_exr, write_exr
from vdinv.losses import LOSSES, _ciede2000_terms, ciede2000, weighted_loss
from vdinv.targets import TargetSpec, target_image

BLACK = (0.0, 0.0, 0.0)  # a scene's default background

# Sharma, Wu and Dalal (2005), pairs 1, 7 and 17: Lab 1, Lab 2, CIEDE2000
SHARMA = [((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
          ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
          ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492)]


def test_linear_values_give_the_known_lightness():
    assert linear_rgb_to_lab(np.array([1.0, 1.0, 1.0]))[0] == pytest.approx(100.0, abs=1e-6)
    assert linear_rgb_to_lab(np.array([0.18, 0.18, 0.18]))[0] == pytest.approx(49.496, abs=1e-3)


def test_ciede2000_on_sharma_pairs():
    import colour

    for lab1, lab2, expected in SHARMA:
        assert colour.delta_E(np.array(lab1), np.array(lab2), method="CIE 2000") == pytest.approx(expected, abs=1e-4)
    # and through our linear-RGB entry point: identical images score 0
    img = np.random.default_rng(0).uniform(size=(4, 4, 3))
    assert np.all(delta_e_2000(img, img) < 1e-9)


def test_statistics_over_a_mask():
    de = np.array([[0.0, 1.0], [4.0, 100.0]])
    s = statistics(de, np.array([[True, True], [True, False]]))
    assert s["max"] == 4.0 and s["median"] == 1.0 and s["frac_over_3"] == pytest.approx(1 / 3)
    assert s["mean"] == pytest.approx(5 / 3) and s["p95"] == pytest.approx(3.7)  # linear between 1 and 4 at 0.95
    ramp = statistics(np.arange(101.0).reshape(1, 101))  # 0, 1, ..., 100 without a mask
    assert (ramp["mean"], ramp["median"], ramp["p95"], ramp["max"]) == (50.0, 50.0, 95.0, 100.0)
    assert ramp["frac_over_3"] == pytest.approx(97 / 101)


def test_srgb_previews_carry_the_standard_transfer_function():
    """8-bit sRGB of linear values, against the standard's formula (IEC 61966-2-1) written out."""
    from vdinv.imaging import to_srgb8

    assert to_srgb8(np.array([0.0, 0.0031308, 0.18, 0.2158605, 1.0, 1.5, -0.2])).tolist() == [0, 10, 118, 128, 255,
                                                                                              255, 0]
    codes = np.arange(256) / 255.0
    linear = np.where(codes <= 0.04045, codes / 12.92, ((codes + 0.055) / 1.055) ** 2.4)
    np.testing.assert_array_equal(to_srgb8(linear), np.arange(256))


def test_differentiable_lab_matches_colour_science_and_finite_differences():
    rng = np.random.default_rng(1)
    rgb = rng.uniform(0, 1, (2, 50, 3))
    rgb[:, :5] *= 0.002  # the linear branch of the companding function
    d = linear_rgb_to_lab(rgb[0]) - linear_rgb_to_lab(rgb[1])
    assert weighted_loss("lab", [rgb[0]], [rgb[1]])[0] == pytest.approx(np.mean(np.sum(d**2, -1)) / 1e4, rel=1e-12)
    img, tgt = [rng.uniform(size=(3, 4, 3))], [rng.uniform(size=(3, 4, 3))]
    _, (g,) = weighted_loss("lab", img, tgt)
    eps = 1e-7
    for idx in [(0, 0, 0), (1, 2, 1), (2, 3, 2)]:
        e = np.zeros_like(img[0])
        e[idx] = eps
        fd = (weighted_loss("lab", [img[0] + e], tgt)[0] - weighted_loss("lab", [img[0] - e], tgt)[0]) / (2 * eps)
        assert g[idx] == pytest.approx(fd, rel=1e-5)


def test_de2000_loss_is_the_mean_score_and_its_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    img, tgt = [rng.uniform(0.05, 1, (3, 4, 3))], [rng.uniform(0.05, 1, (3, 4, 3))]
    loss, (g,) = weighted_loss("de2000", img, tgt)
    assert loss == pytest.approx(delta_e_2000(tgt[0], img[0]).mean() / 100.0, rel=1e-12)
    eps = 1e-6
    for idx in [(0, 0, 0), (1, 2, 1), (2, 3, 2), (0, 3, 1)]:
        e = np.zeros_like(img[0])
        e[idx] = eps
        fd = (weighted_loss("de2000", [img[0] + e], tgt)[0] - weighted_loss("de2000", [img[0] - e], tgt)[0]) / (2 * eps)
        assert g[idx] == pytest.approx(fd, rel=1e-4, abs=1e-9)


def test_the_de2000_gradient_stays_bounded_across_the_jump_at_opposite_hues():
    """CIEDE2000 jumps by about 3.3 where the hue difference passes 180 degrees. Next to the jump
    (found by bisection along a line of image colours) the loss gradient keeps the size it has along
    the rest of the line; a central difference across the jump made it thousands of times that."""
    target = [np.array([[[0.6, 0.2, 0.2]]])]

    def at(blue):
        loss, (g,) = weighted_loss("de2000", [np.array([[[0.15, 0.35, blue]]])], target)
        return loss, np.abs(g).max()

    lo, hi = 0.0, 0.6
    line = [at(b) for b in np.linspace(lo, hi, 301)]
    values = np.array([v for v, _ in line])
    k = int(np.argmax(np.abs(np.diff(values))))
    lo, hi = np.linspace(0.0, 0.6, 301)[[k, k + 1]]
    assert abs(at(hi)[0] - at(lo)[0]) > 0.02  # the line crosses the jump (3.3 / 100 in the loss)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if abs(at(mid)[0] - at(lo)[0]) < 0.02 else (lo, mid)
    typical = np.median([g for _, g in line])
    assert max(at(lo)[1], at(hi)[1]) <= 3 * typical


def test_compiled_ciede2000_matches_colour_science():
    """Random pairs, neutral ones (zero chroma), hues either side of 0/360 and Sharma's pairs."""
    import colour

    rng = np.random.default_rng(7)
    ref = np.column_stack([rng.uniform(0, 100, 4000), rng.uniform(-120, 120, (4000, 2))])
    test = np.column_stack([rng.uniform(0, 100, 4000), rng.uniform(-120, 120, (4000, 2))])
    ref[:300, 1:] = 0.0
    test[300:600, 1:] = 0.0
    ref[600:900, 1:] = np.column_stack([np.full(300, 30.0), rng.uniform(-3, 3, 300)])  # hue near 0
    test[600:900, 1:] = np.column_stack([np.full(300, 30.0), rng.uniform(-3, 3, 300)])
    pairs = [(r, t) for r, t in zip(ref, test)] + [(np.array(a), np.array(b)) for a, b, _ in SHARMA]
    ours = np.array([ciede2000(*r, *t) for r, t in pairs])
    theirs = colour.delta_E(np.array([r for r, _ in pairs]), np.array([t for _, t in pairs]), method="CIE 2000")
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
    # the closed-form lightness derivative against central differences
    h = 1e-5
    slope = np.array([_ciede2000_terms(*r, *t)[1] for r, t in pairs])
    fd = np.array([(ciede2000(*r, t[0] + h, t[1], t[2]) - ciede2000(*r, t[0] - h, t[1], t[2])) / (2 * h)
                   for r, t in pairs])
    np.testing.assert_allclose(slope, fd, rtol=1e-5, atol=1e-7)


def test_every_loss_runs_its_own_per_pixel_function():
    """A name registered in LOSSES without its branch in pixel_loss gives NaN, and two names that
    share a code or a branch give equal values: every loss must be finite and differ from the rest."""
    rng = np.random.default_rng(5)
    images, targets = [rng.uniform(0.05, 1, (3, 4, 3))], [rng.uniform(0.05, 1, (3, 4, 3))]
    values = {name: weighted_loss(name, images, targets)[0] for name in LOSSES}
    assert all(np.isfinite(v) for v in values.values()), values
    assert len({round(v, 12) for v in values.values()}) == len(values), values
    assert len({spec.code for spec in LOSSES.values()}) == len(LOSSES)


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_a_view_of_weight_2_counts_as_the_view_listed_twice(name):
    rng = np.random.default_rng(4)
    images = [rng.uniform(0.05, 1, (3, 4, 3)), rng.uniform(0.05, 1, (2, 5, 3))]
    targets = [rng.uniform(0.05, 1, (3, 4, 3)), rng.uniform(0.05, 1, (2, 5, 3))]
    loss, grads = weighted_loss(name, images, targets, (2.0, 1.0))
    twice, twice_grads = weighted_loss(name, [images[0]] + images, [targets[0]] + targets)
    assert loss == pytest.approx(twice, rel=1e-12)
    np.testing.assert_allclose(grads[0], twice_grads[0] + twice_grads[1], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(grads[1], twice_grads[2], rtol=1e-10, atol=1e-14)
    plain = weighted_loss(name, images, targets)
    assert weighted_loss(name, images, targets, (1.0, 1.0))[0] == plain[0]


def test_colour_and_hex_targets(tmp_path):
    green = target_image(TargetSpec(color=(0.0, 1.0, 0.0)), 3, 2, tmp_path, background=BLACK)
    np.testing.assert_array_equal(green[1, 2], [0, 1, 0])
    np.testing.assert_allclose(target_image(TargetSpec(hex="#00ff00"), 3, 2, tmp_path, background=BLACK)[0, 0],
                               [0, 1, 0], atol=1e-12)
    grey = target_image(TargetSpec(hex="#808080"), 1, 1, tmp_path, background=BLACK)[0, 0]
    np.testing.assert_allclose(grey, 0.2158605, atol=1e-6)  # sRGB 128/255 decoded


def test_patterns():
    stripes = target_image(TargetSpec(pattern="stripes", period_px=4), 8, 2, None, background=BLACK)
    np.testing.assert_array_equal(stripes[0, :, 0], [0, 0, 1, 1, 0, 0, 1, 1])
    checker = target_image(TargetSpec(pattern="checker", period_px=2), 2, 2, None, background=BLACK)
    np.testing.assert_array_equal(checker[..., 0], [[0, 1], [1, 0]])
    rnd = target_image(TargetSpec(pattern="random", cells=2, cells_y=4, seed=3), 4, 8, None, background=BLACK)
    assert len(np.unique(rnd[:, :, 0])) == 8 and rnd.min() >= 0 and rnd.max() <= 1
    grad = target_image(TargetSpec(pattern="gradient"), 5, 1, None, background=BLACK)
    assert np.all(np.diff(grad[0, :, 0]) > 0)
    up = target_image(TargetSpec(pattern="gradient", angle_deg=90.0), 1, 5, None, background=BLACK)
    assert np.all(np.diff(up[:, 0, 0]) < 0)  # counter-clockwise as displayed: black at the bottom row, white at the top


def test_image_targets_are_decoded_and_resampled(tmp_path):
    encoded = np.zeros((4, 6, 3), dtype=np.uint8)
    encoded[:, 3:] = 255
    Image.fromarray(encoded).save(tmp_path / "half.png")
    img = target_image(TargetSpec(image="half.png"), 3, 2, tmp_path, background=BLACK)
    np.testing.assert_allclose(img[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(img[:, 2], 1.0, atol=1e-12)
    np.testing.assert_allclose(img[:, 1], 0.5, atol=1e-9)  # area average in linear light
    linear = np.random.default_rng(0).uniform(size=(2, 3, 3))
    write_exr(tmp_path / "t.exr", linear, {"scene": "test"})
    np.testing.assert_allclose(target_image(TargetSpec(image="t.exr"), 3, 2, tmp_path, background=BLACK), linear,
                               atol=1e-7)
    np.testing.assert_allclose(read_exr(tmp_path / "t.exr"), linear.astype(np.float32))


@pytest.mark.parametrize("kwargs, message", [
    (dict(color=(0, 1, 0), hex="#00ff00"), "give exactly one of color, hex, pattern, image"),
    (dict(), "give exactly one"),
    (dict(hex="00ff00"), "target.hex: expected '#rrggbb'"),
    (dict(pattern="spots"), "target.pattern: unknown value 'spots'; valid: stripes, checker, random, gradient"),
    (dict(color=(0, 2, 0)), r"target.color: values must lie in \[0, 1\]"),
    (dict(color=(0, 1, 0), seed=3), "target.seed: applies only to the random pattern, not to a color target"),
    (dict(pattern="random", colors=((0, 0, 0), (1, 1, 1))),
     "target.colors: applies only to the stripes, checker and gradient patterns, not to the random pattern"),
    (dict(image="a.png", angle_deg=30.0), "target.angle_deg: applies only to the stripes and gradient patterns, "
                                          "not to an image target"),
    (dict(pattern="checker", cells=4), "target.cells: applies only to the random pattern, not to the checker pattern"),
    (dict(color=(0, 1, 0), fit="crop"), "target.fit: applies only to an image target, not to a color target"),
    (dict(image="a.png", fit="pad"), "target.fit: unknown value 'pad'; valid: stretch, crop"),
])
def test_bad_targets(kwargs, message):
    with pytest.raises(InputError, match=message):
        TargetSpec(**kwargs)


def test_missing_image(tmp_path):
    with pytest.raises(InputError, match="target.image: file not found"):
        target_image(TargetSpec(image="nope.png"), 2, 2, tmp_path, background=BLACK)


def test_losses_mean_over_every_value_and_refuse_mixed_channel_counts():
    rng = np.random.default_rng(9)
    images = [rng.uniform(size=(5, 2)), rng.uniform(size=(3, 2))]
    targets = [rng.uniform(size=(5, 2)), rng.uniform(size=(3, 2))]
    loss, _ = weighted_loss("mse", images, targets)
    assert loss == pytest.approx(sum(((i - t) ** 2).sum() for i, t in zip(images, targets)) / 16, rel=1e-12)
    with pytest.raises(InputError, match="channel count"):
        weighted_loss("mse", [images[0], images[1][:, :1]], [targets[0], targets[1][:, :1]])


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    """One chunk of a PNG file: length, kind, data and CRC (the PNG specification)."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png16(path, samples):
    """A 16-bit PNG of ``samples`` (h, w, 3) uint16 (RGB) or (h, w, 2) (grey and alpha), which
    Pillow cannot write: the format's signature, header, one zlib stream of unfiltered rows, and end
    (the PNG specification)."""
    chunk = _png_chunk
    h, w, channels = samples.shape
    rows = b"".join(b"\x00" + samples[y].astype(">u2").tobytes() for y in range(h))
    header = struct.pack(">IIBBBBB", w, h, 16, {3: 2, 2: 4}[channels], 0, 0, 0)  # colour type 2: RGB, 4: grey, alpha
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                     + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def test_images_without_an_exact_decoding_are_refused_by_name(tmp_path):
    """Pillow reads a 16-bit colour PNG as its high bytes, a float TIFF as black and a 32-bit
    integer TIFF as levels beyond 16 bits: all are refused with what to give instead."""
    _png16(tmp_path / "deep.png", np.full((3, 4, 3), 40000, np.uint16))
    _png16(tmp_path / "deep-grey.png", np.full((3, 4, 2), 40000, np.uint16))
    Image.fromarray(np.full((4, 5), 0.5, np.float32), mode="F").save(tmp_path / "float.tif")
    Image.fromarray(np.array([[0, 1_000_000]], np.int32), mode="I").save(tmp_path / "wide.tif")
    for name, message in (("deep.png", "a 16-bit colour PNG"), ("deep-grey.png", "a 16-bit grey and alpha PNG"),
                          ("float.tif", "F pixels have no sRGB encoding"),
                          ("wide.tif", "grey levels from 0 to 1e\\+06, not those of a 16-bit grey image")):
        with pytest.raises(InputError, match=f"^target.image: .*{name}: {message}"):
            target_image(TargetSpec(image=name), 4, 3, tmp_path, background=BLACK)


def test_an_image_too_large_to_decode_safely_or_a_folder_is_refused_in_one_line(tmp_path, recwarn):
    """A PNG whose header claims 10000 x 10000 pixels (more than Pillow's limit, which it only warns
    of up to twice that) and a folder named as the image: one error each, and no warning printed."""
    header = struct.pack(">IIBBBBB", 10000, 10000, 8, 2, 0, 0, 0)
    (tmp_path / "huge.png").write_bytes(b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header) + _png_chunk(b"IEND", b""))
    with pytest.raises(InputError, match=r"^target.image: .*huge.png: too large to decode safely \(Image size "
                                         r"\(100000000 pixels\) exceeds limit"):
        target_image(TargetSpec(image="huge.png"), 4, 3, tmp_path, background=BLACK)
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match=r"^target.image: a folder, not an image file: .*folder$"):
        target_image(TargetSpec(image="folder"), 4, 3, tmp_path, background=BLACK)
    assert not [w for w in recwarn if issubclass(w.category, Warning) and "decompression" in str(w.message)]


def test_a_jpeg_target_stands_as_its_orientation_tag_says(tmp_path):
    stored = np.zeros((20, 40, 3), np.uint8)
    stored[:, :20] = 255  # left half white as stored; the tag turns it a quarter: the top half is white
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    Image.fromarray(stored).save(tmp_path / "turned.jpg", exif=exif, quality=95)
    shown = target_image(TargetSpec(image="turned.jpg"), 20, 40, tmp_path, background=BLACK)
    assert shown[:20].mean() > 0.9 and shown[20:].mean() < 0.1


def test_resampling_averages_along_an_axis_that_shrinks_while_the_other_grows(tmp_path):
    """Columns of period 3 (white, black, black) squeezed from 300 to 64 while rows grow from 32:
    every pixel is the box average of the columns it covers (between 1/3 and 2/3 of them white,
    at 300/64 columns a pixel), not a sample of one column."""
    columns = np.zeros((32, 300, 3), np.float32)
    columns[:, ::3] = 1.0
    write_exr(tmp_path / "columns.exr", columns)
    image = target_image(TargetSpec(image="columns.exr"), 64, 64, tmp_path, background=BLACK)
    edges = np.linspace(0, 300, 65)
    white = np.array([sum(max(0.0, min(b, k + 1) - max(a, k)) for k in range(0, 300, 3)) for a, b in
                      zip(edges[:-1], edges[1:])]) / (300 / 64)
    np.testing.assert_allclose(image[..., 0], np.broadcast_to(white, (64, 64)), atol=1e-6)


def test_crop_fills_a_view_of_another_aspect_from_the_image_centre(tmp_path):
    """A 40 x 10 image (three bands across: 15 red, 10 green, 15 blue) in a 16 x 16 view: stretched,
    all three bands; cropped, the centred 10 x 10 region, the green band alone."""
    image = np.zeros((10, 40, 3), np.float32)
    image[:, :15, 0], image[:, 15:25, 1], image[:, 25:, 2] = 1.0, 1.0, 1.0
    write_exr(tmp_path / "wide.exr", image)
    stretched = target_image(TargetSpec(image="wide.exr"), 16, 16, tmp_path, background=BLACK)
    assert stretched[..., 0].max() == 1.0 and stretched[..., 2].max() == 1.0
    cropped = target_image(TargetSpec(image="wide.exr", fit="crop"), 16, 16, tmp_path, background=BLACK)
    np.testing.assert_allclose(cropped, np.broadcast_to([0.0, 1.0, 0.0], (16, 16, 3)), atol=1e-7)
    tall = target_image(TargetSpec(image="wide.exr", fit="crop"), 4, 16, tmp_path,
                        background=BLACK)  # 2.5 columns of 10 rows: 2
    np.testing.assert_allclose(tall, np.broadcast_to([0.0, 1.0, 0.0], (16, 4, 3)), atol=1e-7)


def test_transparent_image_pixels_ask_for_the_background(tmp_path):
    """A PNG's straight alpha and an EXR's premultiplied one are composited over the scene's
    background in linear light, before resampling: a half-transparent white pixel over a blue
    background is (0.5, 0.5, 1) whichever file holds it (a PNG, an EXR, a premultiplied grey TIFF);
    the transparent level of a 16-bit grey PNG and index of a palette PNG show the background; a
    2 x 2 block of opaque red and transparent pixels averaged into one pixel is half red, half blue."""
    import struct

    import OpenEXR

    blue = (0.0, 0.0, 1.0)
    rgba = np.zeros((1, 2, 4), np.uint8)
    rgba[0, 0] = (255, 255, 255, 128)  # straight white at alpha 128/255
    rgba[0, 1] = (10, 200, 30, 0)  # hidden colour: it must not show
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    alpha = 128 / 255
    png = target_image(TargetSpec(image="a.png"), 2, 1, tmp_path, background=blue)
    np.testing.assert_allclose(png[0], [[alpha, alpha, 1.0], [0.0, 0.0, 1.0]], atol=1e-12)
    premultiplied = np.array([[[alpha, alpha, alpha, alpha], [0.0, 0.0, 0.0, 0.0]]], np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"RGBA": premultiplied}) as f:
        f.write(str(tmp_path / "a.exr"))
    exr = target_image(TargetSpec(image="a.exr"), 2, 1, tmp_path, background=blue)
    np.testing.assert_allclose(exr, png, atol=1e-7)
    np.testing.assert_allclose(read_exr(tmp_path / "a.exr"), premultiplied[..., :3])  # RGB readers keep the colours

    deep = Image.fromarray(np.array([[65535, 7]], np.uint16))
    deep.save(tmp_path / "g16.png", transparency=7)  # a 16-bit grey PNG's transparent level
    np.testing.assert_allclose(target_image(TargetSpec(image="g16.png"), 2, 1, tmp_path, background=blue)[0],
                               [[1.0, 1.0, 1.0], [0.0, 0.0, 1.0]], atol=1e-12)
    Image.fromarray(np.array([[[128, 128], [90, 0]]], np.uint8), "LA").save(tmp_path / "la.tif")
    tiff = bytearray((tmp_path / "la.tif").read_bytes())  # its ExtraSamples tag (338) from straight (2) to
    at = tiff.find(struct.pack("<HHI", 338, 3, 1))  # premultiplied (1) alpha: Pillow reads it as mode La
    tiff[at + 8:at + 10] = struct.pack("<H", 1)
    (tmp_path / "la.tif").write_bytes(bytes(tiff))
    with Image.open(tmp_path / "la.tif") as stored:
        assert stored.mode == "La"
    np.testing.assert_allclose(target_image(TargetSpec(image="la.tif"), 2, 1, tmp_path, background=blue)[0],
                               [[alpha, alpha, 1.0], [0.0, 0.0, 1.0]], atol=1e-12)  # premultiplied 128 at 128: white

    palette = Image.fromarray(np.array([[0, 1]], np.uint8), "P")
    palette.putpalette([255, 0, 0, 0, 255, 0])
    palette.save(tmp_path / "p.png", transparency=1)  # index 1 (green) is transparent
    shown = target_image(TargetSpec(image="p.png"), 2, 1, tmp_path, background=blue)
    np.testing.assert_allclose(shown[0], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)

    block = np.zeros((2, 2, 4), np.uint8)
    block[0, :] = (255, 0, 0, 255)  # the top row opaque red, the bottom row transparent white
    block[1, :] = (255, 255, 255, 0)
    Image.fromarray(block, "RGBA").save(tmp_path / "b.png")
    np.testing.assert_allclose(target_image(TargetSpec(image="b.png"), 1, 1, tmp_path, background=blue)[0, 0],
                               [0.5, 0.0, 0.5], atol=1e-12)


def test_an_exr_target_with_colours_above_its_alpha_is_refused(tmp_path):
    import OpenEXR

    pixels = np.array([[[0.8, 0.2, 0.2, 0.5]]], np.float32)  # not premultiplied: red 0.8 over alpha 0.5
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"RGBA": pixels}) as f:
        f.write(str(tmp_path / "straight.exr"))
    with pytest.raises(InputError, match=r"^target.image: .*straight.exr: colours above their alpha"):
        target_image(TargetSpec(image="straight.exr"), 1, 1, tmp_path, background=BLACK)


def test_a_grey_exr_target_is_grey_and_one_without_colour_channels_is_refused_by_what_it_has(tmp_path):
    import OpenEXR

    grey = np.array([[0.25, 0.5]], np.float32)
    write_exr(tmp_path / "grey.exr", grey)  # a single channel is written as Y
    np.testing.assert_allclose(target_image(TargetSpec(image="grey.exr"), 2, 1, tmp_path, background=BLACK)[0],
                               [[0.25] * 3, [0.5] * 3])
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Z": grey}) as f:
        f.write(str(tmp_path / "depth.exr"))
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Y": grey, "RY": grey, "BY": grey}) as f:
        f.write(str(tmp_path / "chroma.exr"))  # luminance and chroma: not a grey image
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION},
                      {f"diffuse.{c}": grey for c in "RGB"}) as f:  # a layer of a multi-layer render
        f.write(str(tmp_path / "layer.exr"))
    for name, channels in (("depth.exr", "Z"), ("chroma.exr", "BY, RY, Y"), ("layer.exr", "diffuse")):
        with pytest.raises(InputError, match=f"^target.image: .*{name}: an EXR needs R, G and B channels "
                                             rf"\(or Y alone, with or without A\), and this one has {channels} "
                                             r"\(layers or channels of other names are not read: give the colour as "
                                             r"the top-level R, G and B\)$"):
            target_image(TargetSpec(image=name), 2, 1, tmp_path, background=BLACK)
