"""What each view should show: a colour, a named pattern or an image, as linear RGB at the view's
resolution (height, width, 3), row 0 at the top."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv.errors import InputError, check_array, check_choice, check_number

FITS = ("stretch", "crop")  # how an image of another aspect ratio fills the view
PATTERN_PARAMETERS = {"colors": ("stripes", "checker", "gradient"), "period_px": ("stripes", "checker"),
                      "angle_deg": ("stripes", "gradient"), "cells": ("random",), "cells_y": ("random",),
                      "seed": ("random",)}  # which patterns each parameter shapes


@dataclass(frozen=True, kw_only=True)
class TargetSpec:
    """Exactly one of ``color`` (linear RGB), ``hex`` (sRGB, ``"#rrggbb"``), ``pattern`` or ``image``
    (PNG/JPEG, sRGB-decoded, or EXR, linear; a path relative to the scene file).

    Pattern parameters, each only for the patterns named: ``colors`` (stripes, checker, gradient: two
    linear-RGB colours; default black and white), ``period_px`` (stripes and checker, 1 to 1e6
    pixels, one whole cycle of both colours: a checker's squares are half of it; default an eighth
    of the width), ``angle_deg`` (stripes and gradient, counter-clockwise as the image is displayed;
    default 0: the colour changes from left to right, at 90 from bottom to top), ``cells`` and
    ``cells_y`` (random: blocks of uniformly random linear RGB, ``cells`` along the width, default
    8, and ``cells_y`` down the height, default square blocks) and ``seed`` (random, default 0).

    An image with transparency (a PNG's alpha, straight; an EXR's ``A``, premultiplied as OpenEXR
    stores it) asks for the scene's background where it is transparent: it is composited over
    ``render.background`` in linear light before it is resampled.

    ``fit`` (image targets only): how an image whose aspect ratio is not the view's fills it,
    ``"stretch"`` (the default: the whole image, scaled along each axis on its own) or ``"crop"``
    (the largest centred region of the view's aspect ratio, scaled alike along both axes).
    """

    color: tuple[float, float, float] | None = None
    hex: str | None = None
    pattern: str | None = None
    image: str | None = None
    colors: tuple[tuple[float, float, float], ...] | None = None
    period_px: float | None = None
    angle_deg: float | None = None
    cells: int | None = None
    cells_y: int | None = None
    seed: int | None = None
    fit: str | None = None

    def __post_init__(self) -> None:
        given = [k for k in ("color", "hex", "pattern", "image") if getattr(self, k) is not None]
        if len(given) != 1:
            raise InputError("target", f"give exactly one of color, hex, pattern, image (got {', '.join(given) or 'none'})")
        if self.color is not None:
            check_array("target.color", self.color, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
        if self.hex is not None:
            _hex_to_srgb(self.hex)
        if self.pattern is not None:
            check_choice("target.pattern", self.pattern, tuple(PATTERNS))
        article = "an" if given[0] == "image" else "a"
        kind = f"the {self.pattern} pattern" if self.pattern else f"{article} {given[0]} target"
        for name, patterns in PATTERN_PARAMETERS.items():
            if getattr(self, name) is not None and self.pattern not in patterns:
                names = " and ".join(", ".join(patterns).rsplit(", ", 1))
                raise InputError(f"target.{name}", f"applies only to the {names} pattern{'s' * (len(patterns) > 1)}, "
                                                   f"not to {kind}")
        if self.fit is not None:
            if self.image is None:
                raise InputError("target.fit", f"applies only to an image target, not to {kind}")
            check_choice("target.fit", self.fit, FITS)
        if self.colors is not None:
            check_array("target.colors", self.colors, ndim=2, lo=0.0, hi=1.0, shape={0: 2, 1: 3})
        if self.period_px is not None:
            check_number("target.period_px", self.period_px, 1.0, 1e6)  # below a pixel, a pattern is aliasing
        if self.angle_deg is not None:
            check_number("target.angle_deg", self.angle_deg, -360.0, 360.0)
        for name in ("cells", "cells_y"):
            if getattr(self, name) is not None:
                check_number(f"target.{name}", getattr(self, name), 1, 4096, integer=True)
        if self.seed is not None:
            check_number("target.seed", self.seed, 0, integer=True)


def _hex_to_srgb(text: str) -> np.ndarray:
    digits = text[1:] if text.startswith("#") else ""
    if len(digits) != 6 or any(ch not in "0123456789abcdefABCDEF" for ch in digits):
        raise InputError("target.hex", f"expected '#rrggbb', got {text!r}")
    return np.array([int(digits[i:i + 2], 16) for i in (0, 2, 4)]) / 255.0


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear RGB (the sRGB transfer function, colour-science)."""
    import colour

    return np.asarray(colour.cctf_decoding(np.asarray(encoded, dtype=np.float64), function="sRGB"))


def _two_colours(spec: TargetSpec) -> tuple[np.ndarray, np.ndarray]:
    return tuple(np.asarray(c, dtype=np.float64) for c in (spec.colors or ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))))


def _position(spec: TargetSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pixel position (px) along ``angle_deg``, counter-clockwise as displayed (``y`` runs down)."""
    theta = np.radians(spec.angle_deg or 0.0)
    return x * np.cos(theta) - y * np.sin(theta)


def _period(spec: TargetSpec, x: np.ndarray) -> float:
    return spec.period_px or x.shape[1] / 8.0


def _stripes(spec: TargetSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    a, b = _two_colours(spec)
    pick = (np.floor(_position(spec, x, y) / (_period(spec, x) / 2)) % 2).astype(bool)
    return np.where(pick[..., None], b, a)


def _checker(spec: TargetSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    a, b = _two_colours(spec)
    half = _period(spec, x) / 2
    pick = ((np.floor(x / half) + np.floor(y / half)) % 2).astype(bool)
    return np.where(pick[..., None], b, a)


def _random(spec: TargetSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    height, width = x.shape
    cells = spec.cells or 8
    cell_x = width / cells
    rows = spec.cells_y or int(np.ceil(height / cell_x))
    cell_y = height / rows if spec.cells_y else cell_x
    colors = np.random.default_rng(spec.seed or 0).uniform(0.0, 1.0, (rows, cells, 3))
    return colors[np.minimum((y // cell_y).astype(int), rows - 1), np.minimum((x // cell_x).astype(int), cells - 1)]


def _gradient(spec: TargetSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    a, b = _two_colours(spec)
    along = _position(spec, x, y)
    lo, hi = along.min(), along.max()
    w = ((along - lo) / max(hi - lo, 1e-12))[..., None]
    return (1 - w) * a + w * b


# every named pattern: linear RGB (height, width, 3) of a spec at pixel centres x, y (px, row 0 at the top)
PATTERNS = {"stripes": _stripes, "checker": _checker, "random": _random, "gradient": _gradient}


def _pattern(spec: TargetSpec, width: int, height: int) -> np.ndarray:
    x, y = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return PATTERNS[spec.pattern](spec, x, y)


def _read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Linear RGB (h, w, 3) premultiplied by alpha, and the alpha (h, w) in [0, 1] of an image that
    has one (else ``None``), from an EXR (linear) or a PNG/JPEG (sRGB-encoded)."""
    if not path.is_file():
        raise InputError("target.image", f"{'a folder, not an image file' if path.is_dir() else 'file not found'}: "
                                         f"{path}")
    if path.suffix.lower() == ".exr":
        from vdinv.imaging import read_exr_rgba

        try:
            linear, alpha = read_exr_rgba(path)
        except InputError as err:
            raise InputError("target.image", str(err)) from None
        check_array(f"target.image ({path})", linear, ndim=3, lo=0.0, hi=1.0)
        if alpha is not None:
            check_array(f"target.image ({path}) alpha", alpha, ndim=2, lo=0.0, hi=1.0)
            if np.any(linear > alpha[..., None] + 1e-6):  # a premultiplied colour is at most its alpha
                raise InputError("target.image", f"{path}: colours above their alpha; an EXR's colours are "
                                                 "premultiplied by its A channel, so each must lie in [0, A]")
        return linear, alpha
    from PIL import Image, ImageOps, UnidentifiedImageError

    try:
        with warnings.catch_warnings():  # the warning of an image too large to trust is an error, in one line
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
        with img:
            kind = _sixteen_bit_png_kind(path)
            if kind is not None:
                raise InputError("target.image", f"{path}: a 16-bit {kind} PNG, which Pillow reads as its high bytes "
                                                 "only; give the image as an 8-bit PNG, or as an EXR in linear light")
            if img.mode not in DECODED_MODES:
                raise InputError("target.image", f"{path}: {img.mode} pixels have no sRGB encoding to decode; give "
                                                 "an 8-bit PNG or JPEG (sRGB), a 16-bit grey PNG, or an EXR (linear)")
            img = ImageOps.exif_transpose(img)  # a camera's JPEG shows as it is meant to stand
            if img.mode == "La":  # premultiplied grey: Pillow converts it to nothing but straight LA
                img = img.convert("LA")
            alpha = None
            if img.mode.startswith("I"):  # 16-bit greyscale: 0 to 65535 (convert("RGB") would clip it at 255)
                levels = np.asarray(img, dtype=np.float64)
                if levels.min() < 0.0 or levels.max() > 65535.0:  # Pillow's "I" also holds 32-bit TIFFs
                    raise InputError("target.image", f"{path}: grey levels from {levels.min():g} to {levels.max():g}, "
                                                     "not those of a 16-bit grey image (0 to 65535); give an 8-bit "
                                                     "or 16-bit image, or an EXR in linear light")
                encoded = np.repeat(levels[..., None] / 65535.0, 3, axis=-1)
                if "transparency" in img.info:  # the one grey level that is transparent
                    alpha = (levels != img.info["transparency"]).astype(np.float64)
            elif {"A", "a"} & set(img.getbands()) or "transparency" in img.info:  # straight alpha once converted
                rgba = np.asarray(img.convert("RGBA"), dtype=np.float64) / 255.0
                encoded, alpha = rgba[..., :3], rgba[..., 3]
            else:
                encoded = np.asarray(img.convert("RGB"), dtype=np.float64) / 255.0
    except Image.DecompressionBombWarning as warning:
        raise InputError("target.image", f"{path}: too large to decode safely ({warning}); give a smaller image "
                                         "(targets are resampled to the view's resolution)") from None
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as err:
        raise InputError("target.image", f"cannot read {path}: {err}") from None
    linear = srgb_to_linear(encoded)
    return (linear, None) if alpha is None else (linear * alpha[..., None], alpha)


# Pillow's pixel modes that hold sRGB-encoded values (8 bits a channel, palettes, CMYK JPEGs) or
# 16-bit greys, with or without alpha
DECODED_MODES = {"1", "L", "LA", "La", "P", "PA", "RGB", "RGBA", "RGBa", "RGBX", "CMYK", "YCbCr", "LAB", "HSV",
                 "I;16", "I;16L", "I;16B", "I;16N", "I"}


def _sixteen_bit_png_kind(path: Path) -> str | None:
    """``"colour"``, ``"colour and alpha"`` or ``"grey and alpha"`` when ``path`` is a PNG of 16-bit
    samples of that kind (its header's bit depth and colour type), which Pillow reads as 8 bits;
    else ``None`` (16-bit grey alone Pillow reads whole)."""
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR" or head[24] != 16:
        return None
    return {2: "colour", 4: "grey and alpha", 6: "colour and alpha"}.get(head[25])


def _resample(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """Linear-light resampling to (height, width), one axis after the other: along an axis that
    shrinks, exact area averages; along one that grows (or keeps its length), linear interpolation
    between pixel centres, the edge pixels held beyond them."""
    return _along(_along(image, height, 0), width, 1)


def _linear_at(image: np.ndarray, where: np.ndarray, axis: int) -> np.ndarray:
    """``image`` linearly interpolated at fractional pixel indices ``where`` along ``axis``."""
    lo = np.clip(np.floor(where).astype(int), 0, image.shape[axis] - 1)
    hi = np.minimum(lo + 1, image.shape[axis] - 1)
    frac = np.expand_dims(where - lo, tuple(a for a in range(image.ndim) if a != axis))
    return (1.0 - frac) * np.take(image, lo, axis=axis) + frac * np.take(image, hi, axis=axis)


def _along(image: np.ndarray, n: int, axis: int) -> np.ndarray:
    """``image`` resampled to ``n`` pixels along ``axis`` (see :func:`_resample`)."""
    m = image.shape[axis]
    if m == n:
        return image
    if m > n:  # the running sum, sampled linearly at the new pixels' edges, differenced: box averages
        shape = list(image.shape)
        shape[axis] = 1
        running = np.concatenate([np.zeros(shape), np.cumsum(image, axis=axis)], axis=axis)
        edges = _linear_at(running, np.linspace(0.0, m, n + 1), axis)
        return np.diff(edges, axis=axis) * (n / m)
    centres = np.clip((np.arange(n) + 0.5) * (m / n) - 0.5, 0.0, m - 1.0)
    return _linear_at(image, centres, axis)


def _centre_crop(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """The largest centred region of ``image`` with the aspect ratio ``width : height``, whole
    pixels (at least one along each axis)."""
    h, w = image.shape[:2]
    if w * height > h * width:  # wider than the view
        keep = max(1, round(h * width / height))
        return image[:, (w - keep) // 2:(w - keep) // 2 + keep]
    keep = max(1, round(w * height / width))
    return image[(h - keep) // 2:(h - keep) // 2 + keep]


def target_image(spec: TargetSpec, width: int, height: int, base_dir: Path, *,
                 background: tuple[float, float, float]) -> np.ndarray:
    """The target of one view as linear RGB (height, width, 3); an image's transparent pixels show
    ``background`` (linear RGB, the scene's ``render.background``)."""
    if spec.color is not None:
        return np.broadcast_to(np.asarray(spec.color, dtype=np.float64), (height, width, 3)).copy()
    if spec.hex is not None:
        return np.broadcast_to(srgb_to_linear(_hex_to_srgb(spec.hex)), (height, width, 3)).copy()
    if spec.pattern is not None:
        return _pattern(spec, width, height)
    image, alpha = _read_image(base_dir / spec.image)
    if alpha is not None:  # premultiplied colour over the background
        image = image + (1.0 - alpha[..., None]) * np.asarray(background, dtype=np.float64)
    if spec.fit == "crop":
        image = _centre_crop(image, width, height)
    return _resample(image, width, height)
