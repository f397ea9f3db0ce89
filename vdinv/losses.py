"""Image losses with their gradients, selected by name (:data:`LOSSES`).

- ``mse``: mean squared error in linear RGB over every pixel (ray) and channel of every view.
- ``lab``: mean squared CIE76 colour difference (Delta E*ab) over every pixel, divided by 100**2;
  differentiable CIELAB from linear RGB (sRGB primaries, D65 white), the same conversion that
  :mod:`vdinv.colorimetry` takes from colour-science (tested against it).
- ``de2000``: mean CIEDE2000 (colour-science's, the score of every report) over every pixel,
  divided by 100. Its gradient w.r.t. each pixel's CIELAB is taken by central differences of
  :data:`DE2000_STEP` in L*, a* and b* (the formula is a closed form of those three values per
  pixel), then chained through the CIELAB Jacobian. Unlike the squared losses it weighs errors as
  the score does: linearly, and with CIEDE2000's own lightness, chroma and hue weights.
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

_DELTA = 6.0 / 29.0
_LAB = np.array([[0.0, 116.0, 0.0], [500.0, -500.0, 0.0], [0.0, 200.0, -200.0]])  # (L, a, b) from f(X, Y, Z)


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


def _f(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CIELAB companding function and its derivative."""
    cube = t > _DELTA**3
    safe = np.where(cube, t, 1.0)
    value = np.where(cube, np.cbrt(safe), t / (3 * _DELTA**2) + 4.0 / 29.0)
    slope = np.where(cube, 1.0 / (3.0 * np.cbrt(safe) ** 2), 1.0 / (3 * _DELTA**2))
    return value, slope


@lru_cache(maxsize=1)
def _rgb_to_xyz_over_white() -> np.ndarray:
    """colour-science's linear sRGB -> XYZ matrix, rows divided by the D65 white's XYZ."""
    import colour

    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    return colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ / colour.xy_to_XYZ(d65)[:, None]


def lab(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CIELAB (..., 3) of linear RGB (..., 3), and the Jacobian (..., 3 Lab, 3 RGB)."""
    m = _rgb_to_xyz_over_white()
    f, slope = _f(rgb @ m.T)
    jac = np.einsum("li,...i,ij->...lj", _LAB, slope, m)
    out = f @ _LAB.T
    out[..., 0] -= 16.0
    return out, jac


def lab_loss(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean squared CIE76 difference / 100**2 over every pixel of every view, and its gradient."""
    count = sum(t.size // 3 for t in targets)
    loss, grads = 0.0, []
    for img, tgt in zip(images, targets):
        li, jac = lab(img)
        d = li - lab(tgt)[0]
        loss += float(np.vdot(d, d))
        grads.append(np.einsum("...l,...lj->...j", d, jac) * (2.0 / (count * 1e4)))
    return loss / (count * 1e4), grads


DE2000_STEP = 1e-3  # CIELAB units


def de2000_loss(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean CIEDE2000 / 100 over every pixel of every view, and its gradient."""
    import colour

    count = sum(t.size // 3 for t in targets)
    loss, grads = 0.0, []
    for img, tgt in zip(images, targets, strict=True):
        li, jac = lab(img)
        ref = lab(tgt)[0]
        loss += float(colour.delta_E(ref, li, method="CIE 2000").sum())
        slope = np.empty_like(li)
        for k in range(3):
            step = np.zeros(3)
            step[k] = DE2000_STEP
            slope[..., k] = (colour.delta_E(ref, li + step, method="CIE 2000")
                             - colour.delta_E(ref, li - step, method="CIE 2000")) / (2 * DE2000_STEP)
        grads.append(np.einsum("...l,...lj->...j", slope, jac) / (count * 100.0))
    return loss / (count * 100.0), grads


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
