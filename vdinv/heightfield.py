"""The strip model generalised to bar heightfields seen from any direction (method.md section 3).

A design is a grid of ``ny x nx`` square bars of pitch ``p`` (mm): bar ``(iy, ix)`` covers
``[ix p, (ix+1) p] x [iy p, (iy+1) p]`` and rises from ``z = 0`` to ``h[iy, ix]``. Colours are linear
RGB per bar ``(ny, nx, C)`` or per face ``(ny, nx, 5, C)`` in the order top, -x, +x, -y, +y.

Each ray is traced through the cells it crosses over the grid's footprint (Amanatides-Woo). For a
crossed cell ``k`` with entry and exit parameters, ``theta_k = h_k - z(exit_k)`` is how far the bar
rises above the ray where it leaves the cell, and ``nu_k = h_k - z(entry_k)`` where it enters. With
the running max ``M_k`` (``M_-1 = -z`` where the ray enters the footprint: positive means it enters
below the base top and sees the base) the breakpoints ``M_-1, a_0, M_0, a_1, M_1, ...`` with
``a_k = max(nu_k, M_{k-1})`` are those of the 2D model, and the ray (label 0) sees
``L_0 + sum_k S(b_k) (L_{k+1} - L_k)``: the base below ``M_-1``, then per cell the wall it enters
through and the top, and the background once it leaves the footprint. ``S`` is the step of
:mod:`vdinv.steps`, evaluated on ``-b`` (the ray passes above breakpoint ``b`` iff ``b < 0``):

- ``hard``: ``S = [b < 0]``;
- ``logistic``: ``S = sigmoid(-b / tau)``, exactly 1 beyond 36 temperatures;
- ``box``: ``S = clip(1/2 - b / (2 w), 0, 1)``, the fraction of the pixel's vertical extent that
  passes above ``b``, where ``w`` is half that extent measured as a height at the breakpoint.
  Orthographic rays of one image column share their cells and differ by a pure height offset, so
  this is exact along the column; for perspective rays ``w`` is the first-order spread of the
  pixel's rays where they cross the cell wall. Lateral sub-samples average across each pixel's width.

Forward and gradient are compiled per-ray loops (numba, parallel): each ray stops as soon as the
step of its running max is exactly 0, and starts where it first comes within the step's window of
the tallest bar. The gradient pass re-traces each ray and accumulates into per-thread buffers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np

from vdinv.cameras import RayBundle, View, rays
from vdinv.steps import LOGISTIC_WINDOW, Step

FACES = ("top", "-x", "+x", "-y", "+y")
MODES = {"hard": 0, "logistic": 1, "box": 2}
BASE, BACKGROUND = -2, -1


@nb.njit(cache=True, inline="always")
def _step(b, half, mode, tau):
    """S and dS/db for breakpoint ``b`` (mm); ``half`` is the box half-width (mm)."""
    if mode == 0:
        return (1.0 if b < 0.0 else 0.0), 0.0
    if mode == 1:
        if b < -LOGISTIC_WINDOW * tau:
            return 1.0, 0.0
        if b > LOGISTIC_WINDOW * tau:
            return 0.0, 0.0
        s = 0.5 * (1.0 + math.tanh(-0.5 * b / tau))
        return s, -s * (1.0 - s) / tau
    if b <= -half:
        return 1.0, 0.0
    if b >= half:
        return 0.0, 0.0
    return 0.5 - 0.5 * b / half, -0.5 / half


@nb.njit(cache=True, inline="always")
def _half_width(t, axis, d, up, persp, half_ds):
    """Half the pixel's vertical spread, as a height (mm) where the ray crosses a wall of ``axis``
    (0 where no box step needs it: ``half_ds`` is 0)."""
    if half_ds == 0.0:
        return 0.0
    scale = t if persp else 1.0
    if axis < 0:
        return half_ds * scale * abs(up[2])
    return half_ds * scale * abs(up[2] - up[axis] * d[2] / d[axis])


@nb.njit(cache=True, inline="always")
def _jump(value, grad, g, grad_faces, faces, base, background, prev, new, s):
    """Add ``s`` times the jump from level ``prev`` to level ``new`` (codes: face row, BASE or
    BACKGROUND); returns ``g . jump`` for the breakpoint's gradient."""
    dot = 0.0
    for c in range(value.shape[0]):
        lo = faces[prev, c] if prev >= 0 else (base[c] if prev == BASE else background[c])
        hi = faces[new, c] if new >= 0 else (base[c] if new == BASE else background[c])
        value[c] += s * (hi - lo)
        dot += g[c] * (hi - lo)
    if grad and s != 0.0:
        for c in range(value.shape[0]):
            if new >= 0:
                grad_faces[new, c] += s * g[c]
            if prev >= 0:
                grad_faces[prev, c] -= s * g[c]
    return dot


@nb.njit(cache=True)
def _trace(o, d, up, persp, half_ds, h, faces, per_face, pitch, zmax, mode, tau, base, base_depth, background,
           value, grad, g, grad_h, grad_faces):
    """One ray: writes its colour into ``value`` (C,); with ``grad``, adds ``g``-weighted gradients.

    Level codes are rows of ``faces``: ``cell * 5 + face`` with per-face colours, ``cell`` otherwise.
    """
    ny, nx = h.shape
    nf = 5 if per_face else 1
    inf = np.inf
    t0, t1, ax_in = 0.0, inf, -1
    for a in range(2):
        extent = (nx if a == 0 else ny) * pitch
        if d[a] != 0.0:
            ta, tb = (0.0 - o[a]) / d[a], (extent - o[a]) / d[a]
            lo, hi = min(ta, tb), max(ta, tb)
            if lo > t0:
                t0, ax_in = lo, a
            t1 = min(t1, hi)
        elif o[a] < 0.0 or o[a] > extent:
            t1 = -inf
    for c in range(value.shape[0]):
        value[c] = background[c]
    if not t1 > t0:
        return  # misses the footprint
    # window (mm) within which a breakpoint's step is neither 0 nor 1
    if mode == 1:
        window = LOGISTIC_WINDOW * tau
    elif mode == 2:
        window = _half_width(t1, -1, d, up, persp, half_ds)
        for a in range(2):
            if d[a] != 0.0:
                window = max(window, _half_width(t1, a, d, up, persp, half_ds))
    else:
        window = 0.0
    t_start = t0
    if d[2] < 0.0:
        t_z = (zmax + window + 1e-9 - o[2]) / d[2]
        if t_z > t0:
            t_start = t_z
    if not t1 > t_start:
        return
    mid = t_start > t0
    px, py = o[0] + t_start * d[0], o[1] + t_start * d[1]
    ix = min(max(int(math.floor(px / pitch)), 0), nx - 1)
    iy = min(max(int(math.floor(py / pitch)), 0), ny - 1)
    step_x = 1 if d[0] > 0.0 else -1
    step_y = 1 if d[1] > 0.0 else -1
    tmax_x = ((ix + (1 if d[0] > 0.0 else 0)) * pitch - o[0]) / d[0] if d[0] != 0.0 else inf
    tmax_y = ((iy + (1 if d[1] > 0.0 else 0)) * pitch - o[1]) / d[1] if d[1] != 0.0 else inf
    tdx = pitch / abs(d[0]) if d[0] != 0.0 else inf
    tdy = pitch / abs(d[1]) if d[1] != 0.0 else inf
    if mid:
        # every breakpoint so far is cleared: the ray is over the top of its first cell
        running, arg = -inf, -1
        s, ds = 1.0, 0.0
        prev = (iy * nx + ix) * nf
        _jump(value, grad, g, grad_faces, faces, base, background, BACKGROUND, prev, 1.0)
    else:
        # below the base plate (background), its side (base), then the wall of the first cell
        running, arg = -(o[2] + t0 * d[2]), -1
        half = _half_width(t0, ax_in, d, up, persp, half_ds)
        s, ds = _step(running - base_depth, half, mode, tau)
        if s == 0.0 and ds == 0.0:
            return
        _jump(value, grad, g, grad_faces, faces, base, background, BACKGROUND, BASE, s)
        face = 0 if ax_in < 0 else (1 if d[0] > 0.0 else 2) if ax_in == 0 else (3 if d[1] > 0.0 else 4)
        prev = (iy * nx + ix) * nf + (face if per_face else 0)
        s, ds = _step(running, half, mode, tau)
        _jump(value, grad, g, grad_faces, faces, base, background, BASE, prev, s)
    t_in, axis_in = t_start, ax_in
    near = running  # with (s, ds) the step of the last breakpoint, reused while it repeats
    while True:
        cell = iy * nx + ix
        hc = h[iy, ix]
        if not mid:
            nu = hc - (o[2] + t_in * d[2])
            near, src = (nu, cell) if nu >= running else (running, arg)
            if near != running or mode == 2:  # a hidden near corner repeats the running max's step
                s, ds = _step(near, _half_width(t_in, axis_in, d, up, persp, half_ds), mode, tau)
            dot = _jump(value, grad, g, grad_faces, faces, base, background, prev, cell * nf, s)
            if grad and src >= 0 and ds != 0.0:
                grad_h[src] += ds * dot
            prev = cell * nf
        mid = False
        if tmax_x < tmax_y:
            t_out, axis_out = tmax_x, 0
            leaves = not 0 <= ix + step_x < nx
            face = 1 if step_x > 0 else 2
            nxt = (cell + step_x) * nf + (face if per_face else 0)
        else:
            t_out, axis_out = tmax_y, 1
            leaves = not 0 <= iy + step_y < ny
            face = 3 if step_y > 0 else 4
            nxt = (cell + step_y * nx) * nf + (face if per_face else 0)
        if leaves:
            nxt = BACKGROUND
        theta = hc - (o[2] + t_out * d[2]) if t_out < inf else inf
        if theta > running:
            running, arg = theta, cell
            s, ds = _step(running, _half_width(t_out, axis_out, d, up, persp, half_ds) if t_out < inf else 1.0,
                          mode, tau)
        elif mode == 2 or near != running:
            s, ds = _step(running, _half_width(t_out, axis_out, d, up, persp, half_ds) if t_out < inf else 1.0,
                          mode, tau)
        dot = _jump(value, grad, g, grad_faces, faces, base, background, prev, nxt, s)
        if grad and arg >= 0 and ds != 0.0:
            grad_h[arg] += ds * dot
        prev = nxt
        if leaves or (s == 0.0 and ds == 0.0):
            return
        if axis_out == 0:
            ix += step_x
            tmax_x += tdx
        else:
            iy += step_y
            tmax_y += tdy
        t_in, axis_in = t_out, axis_out


@nb.njit(parallel=True, cache=True)
def _forward(origins, directions, up, persp, half_ds, h, faces, per_face, pitch, mode, tau, base, base_depth,
             background, out, blocks):
    zmax = h.max()
    count = origins.shape[0]
    for b in nb.prange(blocks):
        dummy_g = np.zeros(out.shape[1])
        dummy_h = np.zeros(1)
        dummy_f = np.zeros((1, out.shape[1]))
        for r in range(b * count // blocks, (b + 1) * count // blocks):
            _trace(origins[r], directions[r], up, persp, half_ds, h, faces, per_face, pitch, zmax, mode, tau, base,
                   base_depth, background, out[r], False, dummy_g, dummy_h, dummy_f)


@nb.njit(parallel=True, cache=True)
def _backward(origins, directions, up, persp, half_ds, h, faces, per_face, pitch, mode, tau, base, base_depth,
              background, grads, grad_h, grad_faces):
    zmax = h.max()
    blocks = grad_h.shape[0]
    count = origins.shape[0]
    for b in nb.prange(blocks):
        value = np.empty(grads.shape[1])
        for r in range(b * count // blocks, (b + 1) * count // blocks):
            _trace(origins[r], directions[r], up, persp, half_ds, h, faces, per_face, pitch, zmax, mode, tau, base,
                   base_depth, background, value, True, grads[r], grad_h[b], grad_faces[b])


def face_colors(colors: np.ndarray) -> np.ndarray:
    """Per-face colours (ny, nx, 5, C) from per-bar (ny, nx, C) or per-face colours."""
    return colors if colors.ndim == 4 else np.repeat(colors[:, :, None, :], len(FACES), axis=2)


@dataclass(frozen=True, kw_only=True)
class Canvas:
    """What every render shares: pitch (mm), the base plate under the footprint (its colour, linear
    RGB, and how far its sides reach below ``z = 0``, mm) and the background colour (linear RGB)."""

    pitch_mm: float
    base_color: tuple[float, ...] = (0.0, 0.0, 0.0)
    base_depth_mm: float = 0.0
    background: tuple[float, ...] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class _Prepared:
    bundle: RayBundle
    mode: int
    tau: float


PERSPECTIVE_BOX_ROWS = 4  # sub-pixel rows of a perspective box pixel, each box-averaged to first order


@lru_cache(maxsize=64)
def _prepare(view: View, grid_mm: tuple[float, float], step: Step, lateral_samples: int) -> _Prepared:
    """Rays for one view (cached: they depend on the view and the grid's size only). A box step
    integrates exactly along each orthographic pixel column, and to first order along each of
    ``PERSPECTIVE_BOX_ROWS`` sub-rows of a perspective pixel; a straight-down orthographic view has
    no vertical extent to integrate along, so there it averages square sub-samples of the hard step."""
    if step.name != "box":
        return _Prepared(rays(view, grid_mm), MODES[step.name], step.tau_mm)
    if view.projection == "orthographic" and view.elevation_deg > 90.0 - 1e-6:
        n = max(lateral_samples, 4)
        return _Prepared(rays(view, grid_mm, lateral_samples=n, vertical_samples=n), MODES["hard"], 1.0)
    rows = PERSPECTIVE_BOX_ROWS if view.projection == "perspective" else 1
    return _Prepared(rays(view, grid_mm, lateral_samples=lateral_samples, vertical_samples=rows), MODES["box"], 1.0)


def _kernel_args(heights, colors, view, canvas, step, lateral_samples):
    ny, nx = heights.shape
    prep = _prepare(view, (nx * canvas.pitch_mm, ny * canvas.pitch_mm), step, lateral_samples)
    faces = np.ascontiguousarray(colors.reshape(-1, colors.shape[-1]), dtype=np.float64)
    b = prep.bundle
    return prep, (b.origins, b.directions, b.up, b.perspective, 0.5 * b.pixel_height,
                  np.ascontiguousarray(heights, dtype=np.float64), faces, colors.ndim == 4, canvas.pitch_mm,
                  prep.mode, prep.tau, np.asarray(canvas.base_color, dtype=np.float64), canvas.base_depth_mm,
                  np.asarray(canvas.background, dtype=np.float64))


def render_view(heights: np.ndarray, colors: np.ndarray, view: View, canvas: Canvas, step: Step, *,
                lateral_samples: int = 4) -> np.ndarray:
    """The image (height, width, C) of one view, linear RGB, row 0 at the top.

    ``heights`` (ny, nx) mm; ``colors`` (ny, nx, C) or (ny, nx, 5, C) linear RGB. A ``box`` step
    averages ``lateral_samples`` sub-columns per pixel; other steps trace the pixel centre.
    """
    prep, args = _kernel_args(heights, colors, view, canvas, step, lateral_samples)
    out = np.empty((prep.bundle.origins.shape[0], colors.shape[-1]))
    _forward(*args, out, nb.get_num_threads())
    return out.reshape(view.height, view.width, prep.bundle.samples, -1).mean(axis=2)


def render_view_grad(heights: np.ndarray, colors: np.ndarray, view: View, canvas: Canvas, step: Step,
                     grad_image: np.ndarray, *, lateral_samples: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Gradients w.r.t. heights (ny, nx) and colours (shaped like ``colors``) of a scalar loss whose
    gradient w.r.t. the image of :func:`render_view` is ``grad_image`` (height, width, C)."""
    ny, nx = heights.shape
    prep, args = _kernel_args(heights, colors, view, canvas, step, lateral_samples)
    k = prep.bundle.samples
    grads = grad_image.reshape(-1, colors.shape[-1]) / k
    if k > 1:
        grads = np.repeat(grads, k, axis=0)
    blocks = nb.get_num_threads()
    grad_h = np.zeros((blocks, ny * nx))
    grad_f = np.zeros((blocks,) + args[6].shape)
    _backward(*args, np.ascontiguousarray(grads), grad_h, grad_f)
    return grad_h.sum(0).reshape(ny, nx), grad_f.sum(0).reshape(colors.shape)
