"""Image losses with their gradients, selected by name (:data:`LOSSES`).

- ``mse``: mean squared error in linear RGB over every pixel (ray) and channel of every view.
- ``lab``: mean squared CIE76 colour difference (Delta E*ab) over every pixel, divided by 100**2;
  CIELAB from linear RGB (sRGB primaries, D65 white) through colour-science's matrix, the
  conversion :mod:`vdinv.colorimetry` takes from colour-science (tested against it).
- ``de2000``: mean CIEDE2000 over every pixel, divided by 100: the score of every report. Its
  gradient w.r.t. each pixel's CIELAB is closed-form in L* (only the lightness term depends on it)
  and taken by central differences of :data:`DE2000_STEP` in a* and b* (the formula is a closed
  form of the three values per pixel), then chained through the CIELAB Jacobian. Unlike the
  squared losses it weighs errors as the score does: linearly, and with CIEDE2000's own
  lightness, chroma and hue weights.

Both are compiled per-pixel passes (numba, parallel): colour-science's CIEDE2000 took three
quarters of a design step. :func:`ciede2000` is tested against colour-science's to 1e-9.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba as nb
import numpy as np

_DELTA = 6.0 / 29.0


def mse(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean squared error over every ray (pixel) and channel of every camera, and its gradient.

    ``images`` and ``targets``: lists of arrays of equal shapes, linear RGB (or any encoding both
    share). The mean runs over all cameras' rays together, so each ray counts equally.
    """
    count = sum(t.size for t in targets)
    grads = [np.empty(np.shape(img)) for img in images]
    loss = sum(_squared_error(np.ascontiguousarray(img, dtype=np.float64),
                              np.ascontiguousarray(tgt, dtype=np.float64), 2.0 / count, g)
               for img, tgt, g in zip(images, targets, grads, strict=True))
    return loss / count, grads


@nb.njit(parallel=True, cache=True)
def _squared_error(image, target, scale, grad):
    """Sum of squared differences of two equally shaped arrays, writing ``scale * (image - target)``
    into ``grad``: one pass over memory (numpy's temporaries made the loss cost as much as the render)."""
    a, b, g = image.reshape(-1), target.reshape(-1), grad.reshape(-1)
    total = 0.0
    for i in nb.prange(a.size):
        d = a[i] - b[i]
        g[i] = d * scale
        total += d * d
    return total


@lru_cache(maxsize=1)
def _rgb_to_xyz_over_white() -> np.ndarray:
    """colour-science's linear sRGB -> XYZ matrix, rows divided by the D65 white's XYZ."""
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


@nb.njit(parallel=True, cache=True)
def _lab_pass(image, target, m, scale, grad):
    """Sum over pixels (P, 3) of the squared CIE76 difference, writing ``scale`` times its
    gradient w.r.t. ``image`` into ``grad``."""
    total = 0.0
    for p in nb.prange(image.shape[0]):
        l1, a1, b1, _, _, _ = _to_lab(target[p], m)
        l2, a2, b2, sx, sy, sz = _to_lab(image[p], m)
        dl, da, db = l2 - l1, a2 - a1, b2 - b1
        total += dl * dl + da * da + db * db
        _pull_back(2.0 * dl, 2.0 * da, 2.0 * db, sx, sy, sz, m, scale, grad[p])
    return total


@nb.njit(parallel=True, cache=True)
def _de2000_pass(image, target, m, step, scale, grad):
    """Sum over pixels (P, 3) of CIEDE2000 (target as reference), writing ``scale`` times its
    gradient w.r.t. ``image`` into ``grad``: in L* in closed form, in a* and b* by central
    differences of ``step``."""
    total = 0.0
    for p in nb.prange(image.shape[0]):
        l1, a1, b1, _, _, _ = _to_lab(target[p], m)
        l2, a2, b2, sx, sy, sz = _to_lab(image[p], m)
        de, gl = _ciede2000_terms(l1, a1, b1, l2, a2, b2)
        total += de
        ga = (ciede2000(l1, a1, b1, l2, a2 + step, b2) - ciede2000(l1, a1, b1, l2, a2 - step, b2)) / (2.0 * step)
        gb = (ciede2000(l1, a1, b1, l2, a2, b2 + step) - ciede2000(l1, a1, b1, l2, a2, b2 - step)) / (2.0 * step)
        _pull_back(gl, ga, gb, sx, sy, sz, m, scale, grad[p])
    return total


def _per_pixel(kernel, images: list[np.ndarray], targets: list[np.ndarray], norm: float,
               *args) -> tuple[float, list[np.ndarray]]:
    """Runs a per-pixel pass over every view; the loss is its sum over all pixels divided by
    ``norm`` times the pixel count, and so is each gradient."""
    count = sum(t.size // 3 for t in targets)
    m = _rgb_to_xyz_over_white()
    loss, grads = 0.0, []
    for img, tgt in zip(images, targets, strict=True):
        flat = np.ascontiguousarray(img, dtype=np.float64).reshape(-1, 3)
        grad = np.empty_like(flat)
        loss += kernel(flat, np.ascontiguousarray(tgt, dtype=np.float64).reshape(-1, 3), m, *args,
                       1.0 / (count * norm), grad)
        grads.append(grad.reshape(np.shape(img)))
    return loss / (count * norm), grads


def lab_loss(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean squared CIE76 difference / 100**2 over every pixel of every view, and its gradient."""
    return _per_pixel(_lab_pass, images, targets, 1e4)


DE2000_STEP = 1e-3  # CIELAB units


def de2000_loss(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean CIEDE2000 / 100 over every pixel of every view, and its gradient."""
    return _per_pixel(_de2000_pass, images, targets, 100.0, DE2000_STEP)


LOSSES = {"mse": mse, "lab": lab_loss, "de2000": de2000_loss}


def weighted_loss(name: str, images: list[np.ndarray], targets: list[np.ndarray],
                  weights: tuple[float, ...] | None = None) -> tuple[float, list[np.ndarray]]:
    """The loss ``name`` of :data:`LOSSES` with view ``v``'s pixels counting ``weights[v]`` times,
    as if the view were listed that many times (None or all 1: the plain loss), and its gradients."""
    if weights is None or all(w == 1.0 for w in weights):
        return LOSSES[name](images, targets)
    sizes = [t.size for t in targets]
    total = sum(w * n for w, n in zip(weights, sizes, strict=True))
    loss, grads = 0.0, []
    for img, tgt, w, n in zip(images, targets, weights, sizes):
        value, (grad,) = LOSSES[name]([img], [tgt])
        loss += w * n / total * value
        grads.append(grad * (w * n / total))
    return loss, grads
