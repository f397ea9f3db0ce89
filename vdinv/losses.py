"""Image losses with their gradients, selected by name (:data:`LOSSES`).

- ``mse``: mean squared error in linear RGB over every pixel (ray) and channel of every view.
- ``lab``: mean squared CIE76 colour difference (Delta E*ab) over every pixel, divided by 100**2;
  CIELAB from linear RGB (sRGB primaries, D65 white) through colour-science's matrix, the
  conversion :mod:`vdinv.colorimetry` takes from colour-science (tested against it).
- ``de2000``: mean CIEDE2000 over every pixel, divided by 100: the colour difference every report
  scores with (the reports take its mean over the object's pixels only, the loss over all). Its
  gradient w.r.t. each pixel's CIELAB is closed-form in L* (only the lightness term depends on it)
  and taken by central differences of :data:`DE2000_STEP` in a* and b* (one-sided across the
  formula's jump at opposite hues; the formula is a closed form of the three values per pixel),
  then chained through the CIELAB Jacobian. Unlike the
  squared losses it weighs errors as the score does: linearly, and with CIEDE2000's own
  lightness, chroma and hue weights.

Each is a compiled per-pixel function (:func:`pixel_loss`, numba) that one parallel pass runs over
an image's pixels, and that the analytic renderer runs inside its fused loss-and-gradient pass
(:func:`vdinv.heightfield.render_views_loss_grad`): colour-science's CIEDE2000 took three quarters
of a design step. :func:`ciede2000` is tested against colour-science's to 1e-9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache, lru_cache

import numba as nb
import numpy as np

from vdinv.errors import InputError
from vdinv.jit_cache import compile_once

_DELTA = 6.0 / 29.0


@lru_cache(maxsize=1)
def rgb_to_xyz_over_white() -> np.ndarray:
    """colour-science's linear sRGB -> XYZ matrix (3, 3), rows divided by the D65 white's XYZ: the
    ``m`` every per-pixel loss takes."""
    import colour

    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    return colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ / colour.xy_to_XYZ(d65)[:, None]


@nb.njit(cache=True, inline="always")
def _compand(t):
    """The CIELAB companding function of a white-relative tristimulus value, and its derivative."""
    if t > _DELTA**3:
        c = np.cbrt(t)
        return c, 1.0 / (3.0 * c * c)
    return t / (3.0 * _DELTA**2) + 4.0 / 29.0, 1.0 / (3.0 * _DELTA**2)


@nb.njit(cache=True, inline="always")
def _to_lab(rgb, m):
    """CIELAB (L*, a*, b*) of one linear-RGB pixel ``rgb`` (3,) through ``m`` (white-relative XYZ
    from RGB), and the companding slopes of X, Y and Z (for the Jacobian, :func:`_pull_back`)."""
    fx, sx = _compand(m[0, 0] * rgb[0] + m[0, 1] * rgb[1] + m[0, 2] * rgb[2])
    fy, sy = _compand(m[1, 0] * rgb[0] + m[1, 1] * rgb[1] + m[1, 2] * rgb[2])
    fz, sz = _compand(m[2, 0] * rgb[0] + m[2, 1] * rgb[1] + m[2, 2] * rgb[2])
    return 116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz), sx, sy, sz


@nb.njit(cache=True, inline="always")
def _pull_back(gl, ga, gb, sx, sy, sz, m, scale, out):
    """Writes ``scale`` times the gradient w.r.t. linear RGB of a pixel's loss whose gradient
    w.r.t. its CIELAB is ``(gl, ga, gb)`` into ``out`` (3,)."""
    for j in range(3):
        out[j] = scale * (116.0 * gl * sy * m[1, j] + 500.0 * ga * (sx * m[0, j] - sy * m[1, j])
                          + 200.0 * gb * (sy * m[1, j] - sz * m[2, j]))


@nb.njit(cache=True)
def ciede2000(l1, a1, b1, l2, a2, b2):
    """CIEDE2000 from reference (l1, a1, b1) to test (l2, a2, b2), CIELAB, with k_L = k_C = k_H = 1
    (Sharma, Wu and Dalal 2005); tested against colour-science's."""
    return _ciede2000_terms(l1, a1, b1, l2, a2, b2)[0]


@nb.njit(cache=True, inline="always")
def _ciede2000_terms(l1, a1, b1, l2, a2, b2):
    """CIEDE2000 and its derivative w.r.t. the test's lightness ``l2`` (closed form: only the
    lightness term depends on it); 0 where the two colours coincide."""
    c_mean = 0.5 * (math.hypot(a1, b1) + math.hypot(a2, b2))
    g = 0.5 * (1.0 - math.sqrt(c_mean**7 / (c_mean**7 + 25.0**7)))
    p1, p2 = (1.0 + g) * a1, (1.0 + g) * a2
    c1, c2 = math.hypot(p1, b1), math.hypot(p2, b2)
    h1 = math.degrees(math.atan2(b1, p1)) % 360.0 if c1 > 0.0 else 0.0
    h2 = math.degrees(math.atan2(b2, p2)) % 360.0 if c2 > 0.0 else 0.0
    chroma = c1 * c2
    dh = h2 - h1
    if chroma == 0.0:
        dh = 0.0
    elif dh > 180.0:
        dh -= 360.0
    elif dh < -180.0:
        dh += 360.0
    d_hue = 2.0 * math.sqrt(chroma) * math.sin(math.radians(0.5 * dh))
    h_mean = h1 + h2
    if chroma != 0.0:
        if abs(h1 - h2) <= 180.0:
            h_mean *= 0.5
        elif h_mean < 360.0:
            h_mean = 0.5 * (h_mean + 360.0)
        else:
            h_mean = 0.5 * (h_mean - 360.0)
    t = (1.0 - 0.17 * math.cos(math.radians(h_mean - 30.0)) + 0.24 * math.cos(math.radians(2.0 * h_mean))
         + 0.32 * math.cos(math.radians(3.0 * h_mean + 6.0)) - 0.20 * math.cos(math.radians(4.0 * h_mean - 63.0)))
    c_bar = 0.5 * (c1 + c2)
    l_bar = 0.5 * (l1 + l2) - 50.0
    s_l = 1.0 + 0.015 * l_bar * l_bar / math.sqrt(20.0 + l_bar * l_bar)
    s_c = 1.0 + 0.045 * c_bar
    s_h = 1.0 + 0.015 * c_bar * t
    r_t = (-math.sin(math.radians(60.0 * math.exp(-(((h_mean - 275.0) / 25.0) ** 2))))
           * 2.0 * math.sqrt(c_bar**7 / (c_bar**7 + 25.0**7)))
    dl, dc, dhh = (l2 - l1) / s_l, (c2 - c1) / s_c, d_hue / s_h
    de = math.sqrt(dl * dl + dc * dc + dhh * dhh + r_t * dc * dhh)
    if de == 0.0:
        return 0.0, 0.0
    ds_l = 0.0075 * l_bar * (40.0 + l_bar * l_bar) / (20.0 + l_bar * l_bar) ** 1.5  # d s_l / d l2
    return de, dl * (1.0 - dl * ds_l) / (s_l * de)


@nb.njit(cache=True, inline="always")
def _mse_pixel(rgb, target, m, scale, grad):
    """The squared error of one pixel ``rgb`` (C,) against ``target`` (C,), any encoding both share,
    summed over channels; writes ``scale`` times its gradient w.r.t. ``rgb`` into ``grad`` (``m`` unused)."""
    total = 0.0
    for c in range(rgb.shape[0]):
        d = rgb[c] - target[c]
        grad[c] = 2.0 * scale * d
        total += d * d
    return total


@nb.njit(cache=True, inline="always")
def _lab_pixel(rgb, target, m, scale, grad):
    """The squared CIE76 difference of one linear-RGB pixel ``rgb`` (3,) from ``target`` (3,);
    writes ``scale`` times its gradient w.r.t. ``rgb`` into ``grad``."""
    l1, a1, b1, _, _, _ = _to_lab(target, m)
    l2, a2, b2, sx, sy, sz = _to_lab(rgb, m)
    dl, da, db = l2 - l1, a2 - a1, b2 - b1
    _pull_back(2.0 * dl, 2.0 * da, 2.0 * db, sx, sy, sz, m, scale, grad)
    return dl * dl + da * da + db * db


DE2000_STEP = 1e-3  # CIELAB units
DE2000_JUMP = 5.0  # one-sided slopes further apart than this straddle a jump (CIEDE2000 per CIELAB unit;
# smooth slopes are below about 1.5 and change by far less than this over 2e-3)


@nb.njit(cache=True, inline="always")
def _de2000_pixel(rgb, target, m, scale, grad):
    """CIEDE2000 of one linear-RGB pixel ``rgb`` (3,) against ``target`` (3,), the reference;
    writes ``scale`` times its gradient w.r.t. ``rgb`` into ``grad``: in L* in closed form, in a*
    and b* by central differences of :data:`DE2000_STEP`."""
    l1, a1, b1, _, _, _ = _to_lab(target, m)
    l2, a2, b2, sx, sy, sz = _to_lab(rgb, m)
    de, gl = _ciede2000_terms(l1, a1, b1, l2, a2, b2)
    step = DE2000_STEP
    ga = _slope(ciede2000(l1, a1, b1, l2, a2 - step, b2), de, ciede2000(l1, a1, b1, l2, a2 + step, b2), step)
    gb = _slope(ciede2000(l1, a1, b1, l2, a2, b2 - step), de, ciede2000(l1, a1, b1, l2, a2, b2 + step), step)
    _pull_back(gl, ga, gb, sx, sy, sz, m, scale, grad)
    return de


@nb.njit(cache=True, inline="always")
def _slope(below, at, above, step):
    """The derivative from values a ``step`` below, at and above a point: the central difference,
    or where the two one-sided ones differ by more than :data:`DE2000_JUMP` the smaller of them.
    CIEDE2000 jumps where the hue difference passes 180 degrees (its mean hue turns by 180), and a
    central difference across the jump would be the jump over twice the step."""
    back, forth = (at - below) / step, (above - at) / step
    if abs(forth - back) <= DE2000_JUMP:
        return 0.5 * (back + forth)
    return back if abs(back) < abs(forth) else forth


@dataclass(frozen=True)
class Loss:
    """What the code needs to know of a loss besides its per-pixel function: ``code``, its branch of
    :func:`pixel_loss`; ``norm``, what the mean over pixels is divided by (None: the channel count,
    a mean over channels too); ``cielab``, whether it reads CIELAB (its ``m`` is
    :func:`rgb_to_xyz_over_white`); ``axis_label``, the plots' label of its curves."""

    code: int
    norm: float | None
    cielab: bool
    axis_label: str


LOSSES = {"mse": Loss(0, None, False, "mse loss\n(linear RGB, all pixels)"),
          "lab": Loss(1, 1e4, True, "lab loss\n(CIE76² / 100², all pixels)"),
          "de2000": Loss(2, 100.0, True, "de2000 loss\n(CIEDE2000 / 100, all pixels)")}


@nb.njit(cache=True, inline="always")
def pixel_loss(code, rgb, target, m, scale, grad):
    """The per-pixel loss of code ``code`` (:data:`LOSSES`), ``f(rgb, target, m, scale, grad) -> value``:
    what :func:`weighted_loss`'s pass and the analytic renderer's fused pass run per pixel (a
    compile-time constant ``code`` in both, so the branch goes). A code with no branch here gives
    NaN (tests/test_colour_pipeline.py checks that every loss has its own)."""
    if code == 0:
        return _mse_pixel(rgb, target, m, scale, grad)
    if code == 1:
        return _lab_pixel(rgb, target, m, scale, grad)
    if code == 2:
        return _de2000_pixel(rgb, target, m, scale, grad)
    return math.nan


def loss_matrix(name: str) -> np.ndarray:
    """The ``m`` that :func:`pixel_loss` takes for the loss ``name``: :func:`rgb_to_xyz_over_white`
    for the CIELAB losses; the others read none (a placeholder, so that they load no colour-science)."""
    return rgb_to_xyz_over_white() if LOSSES[name].cielab else np.eye(3)


def view_scales(name: str, targets: list[np.ndarray], weights: tuple[float, ...] | None = None) -> list[float]:
    """Per view, what one pixel's value of the loss ``name`` counts in the total: view ``v``'s
    pixels count ``weights[v]`` times (None: once), as if the view were listed that many times,
    and the total is the mean over all pixels so counted, divided by the loss's norm."""
    weights = (1.0,) * len(targets) if weights is None else weights
    channels = {np.shape(t)[-1] for t in targets}
    if len(channels) > 1:
        raise InputError("targets", f"the views' images differ in their channel count (last axis): {sorted(channels)}")
    pixels = [t.size // t.shape[-1] for t in targets]
    norm = LOSSES[name].norm or targets[0].shape[-1]
    total = sum(w * n for w, n in zip(weights, pixels, strict=True))
    return [w / (total * norm) for w in weights]


@cache
def _image_pass(name: str):
    """The parallel loop of the loss ``name`` over an image's pixels (P, C): returns the sum of
    ``scale`` times each pixel's value and writes ``scale`` times its gradient into ``grad`` (P, C)."""
    code = LOSSES[name].code

    @nb.njit(parallel=True, cache=True)
    def run(image, target, m, scale, grad):
        total = 0.0
        for p in nb.prange(image.shape[0]):
            total += scale * pixel_loss(code, image[p], target[p], m, scale, grad[p])
        return total

    return compile_once(run)


def weighted_loss(name: str, images: list[np.ndarray], targets: list[np.ndarray],
                  weights: tuple[float, ...] | None = None) -> tuple[float, list[np.ndarray]]:
    """The loss ``name`` of :data:`LOSSES` of ``images`` against ``targets`` (lists of equally
    shaped (height, width, C) arrays), the views weighted as :func:`view_scales` says, and its
    gradients w.r.t. the images."""
    m = loss_matrix(name)
    loss, grads = 0.0, []
    for img, tgt, scale in zip(images, targets, view_scales(name, targets, weights), strict=True):
        flat = np.ascontiguousarray(img, dtype=np.float64).reshape(-1, np.shape(img)[-1])
        grad = np.empty_like(flat)
        loss += _image_pass(name)(flat, np.ascontiguousarray(tgt, dtype=np.float64).reshape(flat.shape), m, scale,
                                  grad)
        grads.append(grad.reshape(np.shape(img)))
    return loss, grads


def mse(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean squared error over every pixel and channel of every view, and its gradient
    (``images`` and ``targets``: lists of equally shaped arrays in any encoding both share)."""
    return weighted_loss("mse", images, targets)
