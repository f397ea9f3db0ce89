"""The strip model generalised to bar heightfields seen from any direction (method.md section 3).

A design is a grid of ``ny x nx`` square bars of pitch ``p`` (mm): bar ``(iy, ix)`` covers
``[ix p, (ix+1) p] x [iy p, (iy+1) p]`` and rises from ``z = 0`` to ``h[iy, ix]``. Colours are linear
RGB per bar ``(ny, nx, C)`` or per face ``(ny, nx, 5, C)`` in the order top, -x, +x, -y, +y.

Each ray is traced through the cells it crosses over the grid's footprint (Amanatides-Woo). For a
crossed cell ``k`` with entry and exit parameters, ``theta_k = h_k - z(exit_k)`` is how far the bar
rises above the ray where it leaves the cell, and ``nu_k = h_k - z(entry_k)`` where it enters. (A
perspective ray can rise, from an eye below the tallest bars: its lowest point over a cell is where
it enters, so it takes ``theta_k = nu_k``; it then meets a wall or nothing, never a top.) With
the running max ``M_k`` (``M_-1 = -z`` where the ray enters the footprint: positive means it enters
below the base top and sees the base) the breakpoints ``M_-1, a_0, M_0, a_1, M_1, ...`` with
``a_k = max(nu_k, M_{k-1})`` are those of the 2D model, and the ray (label 0) sees
``L_0 + sum_k S(b_k) (L_{k+1} - L_k)``: the base below ``M_-1``, then per cell the wall it enters
through and the top, and the background once it leaves the footprint. The base plate's side
(``Canvas.plate_sides``) has the base colour, or continues the wall of the border cell the ray
enters, as the printed mesh does. ``S`` is the step of
:mod:`vdinv.steps`, evaluated on ``-b`` (the ray passes above breakpoint ``b`` iff ``b < 0``):

- ``hard``: ``S = [b < 0]``;
- ``logistic``: ``S = sigmoid(-b / tau)``, exactly 0 or 1 beyond ``LOGISTIC_WINDOW`` (16)
  temperatures, which neglects a tail below 1.2e-7;
- ``box``: ``S = clip(1/2 - b / (2 w), 0, 1)``, the fraction of the pixel's vertical extent that
  passes above ``b``, where ``w`` is half that extent measured as a height at the breakpoint.
  Orthographic rays of one image column share their cells and differ by a pure height offset, so
  this is exact along the column; for perspective rays ``w`` is the first-order spread of the
  pixel's rays where they cross the cell wall, which grows along the ray, so the share of them that
  clears every breakpoint so far is ``S`` of the largest ``b / w``, each breakpoint with the ``w``
  where it lies, and the running breakpoint is the one of that largest ratio (entry margins ``nu``
  included, with per-bar colours too). Lateral sub-samples average across each pixel's width.

Summed by parts, that is ``sum_k (S(b_{k-1}) - S(b_k)) L_k``, taking ``S = 1`` below ``L_0`` and
``S = 0`` above the last level: a level counts only where the steps on either side of it differ,
and with per-bar colours a wall and the top above it are one level, so the breakpoint ``a_k``
between them drops out. Forward and gradient are compiled per-ray loops (numba, parallel, one variant
per pass and colour layout, the step mode an argument): each ray starts where it first comes within
the step's window of the tallest bar (a rising one ends where it leaves that window, but for the
``box`` step) and stops as soon as the step of its running max is exactly 0. The gradient pass
re-traces each ray and accumulates into per-thread buffers; the threads take chunks of pixels in turn.
The fused pass of an optimiser's step (:func:`render_views_loss_grad`) traces each ray once: it
records the crossings that carry a gradient on a small per-thread tape, evaluates the loss's
per-pixel function (:func:`vdinv.losses.pixel_loss`) on the finished pixel, and replays the tape with
that pixel's gradient (1.6 times faster than render, loss and gradient pass in ``bench/analytic.py``).
Level codes index one table of colours, the bars' or faces', then the base's and the background's,
and the gradient buffers have a row for each and a slot for "no height", so no branch picks them.
The loops use numpy's error model (no division in them can be by zero: numba's zero checks go) and
each ray's setup multiplies by the reciprocals of its direction's components instead of dividing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, lru_cache

import numba as nb
import numpy as np

from vdinv.allocator import retain_freed_memory
from vdinv.cameras import STRAIGHT_DOWN_DEG, RayBundle, View, rays
from vdinv.errors import check_choice, check_number
from vdinv.jit_cache import compile_once
from vdinv.losses import LOSSES, loss_matrix, pixel_loss, view_scales
from vdinv.steps import LOGISTIC_WINDOW, Step

retain_freed_memory()  # each render allocates and frees its images: keep them off fresh pages

FACES = ("top", "-x", "+x", "-y", "+y")
MODES = {"hard": 0, "logistic": 1, "box": 2}
PLATE_SIDES = ("base", "walls")


@nb.njit(cache=True, error_model="numpy")
def _step(b, half, mode, tau):
    """S and dS/db for breakpoint ``b`` (mm); ``half`` is the box half-width (mm)."""
    if mode == 0:
        return (1.0 if b < 0.0 else 0.0), 0.0
    if mode == 1:
        if b < -LOGISTIC_WINDOW * tau:
            return 1.0, 0.0
        if b > LOGISTIC_WINDOW * tau:
            return 0.0, 0.0
        inv_tau = 1.0 / tau  # loop-invariant: the compiler hoists it out of the ray loop
        e = math.exp(b * inv_tau)
        s = 1.0 / (1.0 + e)
        return s, -s * s * e * inv_tau
    if b <= -half:
        return 1.0, 0.0
    if b >= half:
        return 0.0, 0.0
    return 0.5 - 0.5 * b / half, -0.5 / half


@nb.njit(cache=True)
def _half_width(t, axis, d0, d1, d2, up, persp, half_ds):
    """Half the pixel's vertical spread, as a height (mm) where the ray (direction ``d``) crosses a
    wall of ``axis`` or, with ``axis`` -1, the top (0 where no box step needs it: ``half_ds`` is 0)."""
    if half_ds == 0.0:
        return 0.0
    scale = t if persp else 1.0
    if axis < 0:
        return half_ds * scale * abs(up[2])
    return half_ds * scale * abs(up[2] - up[axis] * d2 / (d0 if axis == 0 else d1))


@nb.njit(cache=True, inline="always")
def _beyond(b, w, running, w_run):
    """For the ``box`` step: whether breakpoint ``b`` (mm), crossed where the pixel's rays spread by
    the half-width ``w`` (mm), lies beyond the running breakpoint ``running`` (half-width
    ``w_run``). To first order the ray at offset ``delta`` in [-1, 1] of the pixel passes above
    ``b`` iff ``delta w > b``, so the share of the pixel's rays that clear every breakpoint so far is
    ``S`` of the largest ``b / w``, each breakpoint taken with the width where it lies."""
    if running == -np.inf:
        return b > running
    return b * w_run > running * w


@nb.njit(cache=True)
def _slab(o, d, inv_d, extent):
    """Parameters where a ray (origin ``o``, direction ``d`` along one axis, ``inv_d = 1 / d``) enters
    and leaves ``[0, extent]`` along that axis."""
    if d != 0.0:
        ta, tb = (0.0 - o) * inv_d, (extent - o) * inv_d
        return min(ta, tb), max(ta, tb)
    if o < 0.0 or o > extent:
        return -np.inf, -np.inf
    return -np.inf, np.inf


@nb.njit(cache=True, inline="always")
def _scatter(lo, hi, src, w, g, levels, nc, grad_pixel, grad_h, grad_faces):
    """Adds one crossing's share of the gradients, given the pixel colour's gradient ``grad_pixel``
    (nc,): ``w`` times it to level ``lo``'s colour, and ``g = weight * dS/db`` times its dot product
    with the colour step ``levels[hi] - levels[lo]`` to height ``src``."""
    dot = 0.0
    for c in range(nc):
        grad_faces[lo, c] += w * grad_pixel[c]
        dot += grad_pixel[c] * (levels[hi, c] - levels[lo, c])
    grad_h[src] += g * dot


@nb.njit(cache=True, inline="always")
def _cross(lo, hi, s_lo, s, ds, src, weight, levels, grad, nc, pixels, p, grad_h, grad_faces, record, tape):
    """The ray crosses the breakpoint from level ``lo`` to level ``hi`` (rows of ``levels``) with
    step ``s`` and ``ds = dS/db``, ``b`` depending on height ``src`` (``h.size``: none). The ray sees
    ``lo`` with weight ``s_lo - s``, ``s_lo`` being the step of the breakpoint below it; without
    ``grad`` that adds to the colour ``pixels[p]``, with ``grad`` ``pixels[p]`` is the colour's
    gradient and this adds to those of ``lo`` and of the height (the gradient buffers have a row
    for every level and a slot for "none", which the caller drops). With ``record`` (and without
    ``grad``) a crossing that has a gradient is also appended to ``tape`` (see :func:`_replay`), or,
    when it only repeats the last entry's height term from where that one ended (no colour weight,
    the same height and ``weight * ds``), merged into it: the terms telescope. Returns ``s``."""
    w = weight * (s_lo - s)
    if grad:
        if w != 0.0 or ds != 0.0:
            _scatter(lo, hi, src, w, weight * ds, levels, nc, pixels[p], grad_h, grad_faces)
    else:
        if w != 0.0:
            for c in range(nc):
                pixels[p, c] += w * levels[lo, c]
        if record and (ds != 0.0 or (w != 0.0 and lo < levels.shape[0] - 2)):  # the base and background are fixed
            codes, weights, cursor = tape
            n = cursor[0]
            g = weight * ds
            if (w == 0.0 and 0 < n <= codes.shape[0] and codes[n - 1, 1] == lo and codes[n - 1, 2] == src
                    and weights[n - 1, 1] == g):
                # the same step again: its height terms telescope, so the last entry spans both levels
                codes[n - 1, 1] = hi
                return s
            if n < codes.shape[0]:
                codes[n, 0], codes[n, 1], codes[n, 2] = lo, hi, src
                weights[n, 0], weights[n, 1] = w, g
            cursor[0] = n + 1
    return s


@nb.njit(cache=True, inline="always")
def _replay(tape, levels, nc, grad_pixel, grad_h, grad_faces):
    """What :func:`_cross` with ``grad`` adds (:func:`_scatter`), for the crossings ``tape``
    recorded: ``codes`` (n, 3) rows ``lo, hi, src`` and ``weights`` (n, 2) rows ``w, weight * ds``,
    the first ``cursor[0]`` of them; ``grad_pixel`` (nc,) is the pixel colour's gradient."""
    codes, weights, cursor = tape
    for e in range(cursor[0]):
        _scatter(codes[e, 0], codes[e, 1], codes[e, 2], weights[e, 0], weights[e, 1], levels, nc, grad_pixel,
                 grad_h, grad_faces)


@nb.njit(cache=True, inline="always")
def _trace(origins, directions, r, up, persp, half_ds, h, levels, per_face, pitch, zmax, mode, tau, base_depth,
           plate_walls, grad, weight, nc, pixels, p, grad_h, grad_faces, record, tape):
    """Ray ``r`` of pixel ``p``, with weight ``weight``: adds to the pixel's colour or, with ``grad``,
    to the gradients (see :func:`_cross`).

    Level codes are rows of ``faces``: ``cell * 5 + face`` with per-face colours, ``cell`` otherwise;
    per-bar colours make a wall and the top above it one level, so the breakpoint between them drops out.
    """
    ny, nx = h.shape
    base, background, none = levels.shape[0] - 2, levels.shape[0] - 1, h.size  # level codes; no height
    nf = 5 if per_face else 1
    inf = np.inf
    o0, o1, o2 = origins[r, 0], origins[r, 1], origins[r, 2]
    d0, d1, d2 = directions[r, 0], directions[r, 1], directions[r, 2]
    inv0 = 1.0 / d0 if d0 != 0.0 else inf  # reciprocals: inf where the ray does not move along the axis
    inv1 = 1.0 / d1 if d1 != 0.0 else inf
    t0, t1 = _slab(o0, d0, inv0, nx * pitch)
    ax_in = 0 if t0 > 0.0 else -1
    t0 = max(t0, 0.0)
    lo, hi = _slab(o1, d1, inv1, ny * pitch)
    if lo > t0:
        t0, ax_in = lo, 1
    t1 = min(t1, hi)
    t_start, t_end = t0, inf
    if t1 > t0 and d2 != 0.0:
        # window (mm) within which a breakpoint's step is neither 0 nor 1
        if mode == 1:
            window = LOGISTIC_WINDOW * tau
        elif mode == 2:
            window = _half_width(t1, -1, d0, d1, d2, up, persp, half_ds)
            if d0 != 0.0:
                window = max(window, _half_width(t1, 0, d0, d1, d2, up, persp, half_ds))
            if d1 != 0.0:
                window = max(window, _half_width(t1, 1, d0, d1, d2, up, persp, half_ds))
        else:
            window = 0.0
        # a falling ray starts where it is that far above the tallest bar, and a rising one ends
        # there (but for the box step, whose running step takes each crossing's own width)
        if d2 < 0.0:
            t_start = max(t0, (zmax + window + 1e-9 - o2) / d2)
        elif mode != 2:
            t_end = (zmax + window + 1e-9 - o2) / d2
    if not t1 > t_start:  # misses the footprint, or passes above everything on it
        _cross(background, background, 1.0, 0.0, 0.0, none, weight, levels, grad, nc, pixels, p, grad_h,
               grad_faces, record, tape)
        return
    mid = t_start > t0
    ix = min(max(int(math.floor((o0 + t_start * d0) / pitch)), 0), nx - 1)
    iy = min(max(int(math.floor((o1 + t_start * d1) / pitch)), 0), ny - 1)
    step_x = 1 if d0 > 0.0 else -1
    step_y = 1 if d1 > 0.0 else -1
    tmax_x = ((ix + (1 if d0 > 0.0 else 0)) * pitch - o0) * inv0 if d0 != 0.0 else inf
    tmax_y = ((iy + (1 if d1 > 0.0 else 0)) * pitch - o1) * inv1 if d1 != 0.0 else inf
    tdx, tdy = pitch * abs(inv0), pitch * abs(inv1)
    box = mode == 2
    if mid:
        # every breakpoint so far is cleared: the ray is over the top of its first cell
        running, arg, w_run = -inf, none, 1.0
        s, ds, s_prev = 1.0, 0.0, 1.0
        prev = (iy * nx + ix) * nf
    else:
        # below the base plate (background), its side (the base, or the first cell's wall continued
        # down with ``plate_walls``), then the wall of the first cell
        running, arg = -(o2 + t0 * d2), none
        face = 0 if ax_in < 0 else (1 if d0 > 0.0 else 2) if ax_in == 0 else (3 if d1 > 0.0 else 4)
        prev = (iy * nx + ix) * nf + (face if per_face else 0)
        side = prev if plate_walls and ax_in >= 0 else base
        half = _half_width(t0, ax_in, d0, d1, d2, up, persp, half_ds)
        s, ds = _step(running - base_depth, half, mode, tau)
        s_prev = _cross(background, side, 1.0, s, ds, none, weight, levels, grad, nc, pixels, p, grad_h,
                        grad_faces, record, tape)
        if s == 0.0 and ds == 0.0:
            return
        s, ds = _step(running, half, mode, tau)
        w_run = half
        s_prev = _cross(side, prev, s_prev, s, ds, none, weight, levels, grad, nc, pixels, p, grad_h,
                        grad_faces, record, tape)
    t_in, axis_in = t_start, ax_in
    near = running  # with (s, ds) the step of the last breakpoint, reused while it repeats
    while True:
        cell = iy * nx + ix
        hc = h[iy, ix]
        if (per_face or box) and not mid:
            nu = hc - (o2 + t_in * d2)
            if box:  # the near corner joins the running breakpoint where it is beyond it (see _beyond)
                w_nu = _half_width(t_in, axis_in, d0, d1, d2, up, persp, half_ds)
                if _beyond(nu, w_nu, running, w_run):
                    running, arg, w_run = nu, cell, w_nu
                    s, ds = _step(running, w_run, mode, tau)
                near, src = running, arg
            else:  # (the hard and logistic steps take no half-width)
                near, src = (nu, cell) if nu >= running else (running, arg)
                if near != running:  # a hidden near corner repeats the running max's step
                    s, ds = _step(near, 1.0, mode, tau)
            if per_face:
                s_prev = _cross(prev, cell * nf, s_prev, s, ds, src, weight, levels, grad, nc, pixels, p,
                                grad_h, grad_faces, record, tape)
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
        if leaves or t_out > t_end:
            leaves, nxt = True, background
        # how far the bar rises above the ray's lowest point over the cell: where it leaves the cell,
        # or for a rising ray where it enters it
        t_low, axis_low = (t_out, axis_out) if d2 <= 0.0 else (t_in, axis_in)
        theta = hc - (o2 + t_low * d2) if t_out < inf else (-inf if d2 > 0.0 else inf)  # straight up or down
        if box:
            w_theta = _half_width(t_low, axis_low, d0, d1, d2, up, persp, half_ds) if t_out < inf else 1.0
            if _beyond(theta, w_theta, running, w_run):
                running, arg, w_run = theta, cell, w_theta
                s, ds = _step(running, w_run, mode, tau)
        elif theta > running or near != running:
            if theta > running:
                running, arg = theta, cell
            s, ds = _step(running, 1.0, mode, tau)
        near = running
        s_prev = _cross(prev, nxt, s_prev, s, ds, arg, weight, levels, grad, nc, pixels, p, grad_h,
                        grad_faces, record, tape)
        prev = nxt
        if leaves:  # the background, as if a breakpoint with step 0 followed it
            _cross(background, background, s, 0.0, 0.0, none, weight, levels, grad, nc, pixels, p,
                   grad_h, grad_faces, record, tape)
            return
        if s == 0.0 and ds == 0.0:
            return
        if axis_out == 0:
            ix += step_x
            tmax_x += tdx
        else:
            iy += step_y
            tmax_y += tdy
        t_in, axis_in = t_out, axis_out


CHUNK = 64  # pixels per work chunk; the threads take chunks in turn, as an image's rows differ in cost
PAD = 8  # rows of per-thread scalars are 8 values (64 bytes) long, so that no two threads write one cache line


@cache
def _kernel(grad: bool, nc: int, per_face: bool):
    """The parallel loop over pixels for one pass, channel count and colour layout (``per_face``: a
    row of colours per face, else per bar), compile-time constants of its code. The step ``mode`` of
    :data:`MODES` is an argument, so that one compiled kernel serves the three (a branch taken the
    same way for every ray costs little; a constant ``per_face`` or loss code saves 5-20% of the
    time, so those stay compiled in). Without ``grad`` it writes each pixel's colour, the mean of its
    rays' (``pixels`` (P, nc); rays are row-major over pixels and their sub-samples); with ``grad``
    ``pixels`` is the image gradient and it adds to the per-thread gradient buffers of
    :func:`_buffers`. ``levels`` are the colours of :func:`_levels`."""

    # Nothing here allocates: without the runtime's reference counting (numba's own allocation-free
    # helpers do the same) it does not incref and decref the arrays of every inlined call, per ray.
    @nb.njit(cache=True, _nrt=False, error_model="numpy")
    def chunk(first, last, mode, origins, directions, up, persp, half_ds, h, levels, pitch, zmax, tau, base_depth,
              plate_walls, pixels, grad_h, grad_faces, tape):
        k = origins.shape[0] // pixels.shape[0]
        weight = 1.0 / k
        for p in range(first, last):
            if not grad:
                for c in range(nc):  # per channel: assigning the row calls memset, per pixel
                    pixels[p, c] = 0.0
            for r in range(p * k, (p + 1) * k):
                _trace(origins, directions, r, up, persp, half_ds, h, levels, per_face, pitch, zmax, mode, tau,
                       base_depth, plate_walls, grad, weight, nc, pixels, p, grad_h, grad_faces, False, tape)

    @nb.njit(parallel=True, cache=True)
    def run(mode, origins, directions, up, persp, half_ds, h, levels, pitch, tau, base_depth, plate_walls, pixels,
            grad_h, grad_faces):
        zmax = h.max()
        count = pixels.shape[0]
        blocks = grad_h.shape[0]
        unused = (np.empty((0, 3), np.int32), np.empty((0, 2)), np.zeros(1, np.int64))  # no tape: nothing recorded
        for b in nb.prange(blocks):
            for c in range(b, (count + CHUNK - 1) // CHUNK, blocks):
                chunk(c * CHUNK, min((c + 1) * CHUNK, count), mode, origins, directions, up, persp, half_ds, h,
                      levels, pitch, zmax, tau, base_depth, plate_walls, pixels, grad_h[b], grad_faces[b], unused)

    return compile_once(run)


@cache
def _fused_kernel(nc: int, per_face: bool, loss: int):
    """The pass of :func:`render_views_loss_grad` over one view, compile-time constants as in
    :func:`_kernel` and the loss's code (:data:`vdinv.losses.LOSSES`), the step ``mode`` an
    argument. Per pixel it traces the rays, recording the crossings that carry a gradient on its
    thread's tape (``codes`` (threads, n, 3), ``weights`` (threads, n, 2), ``cursors`` (threads,
    PAD); ``n`` bounds a pixel's crossings), writes the colour into ``pixels`` (P, nc), adds ``scale`` times the pixel's loss against
    ``targets`` (P, nc) to ``totals`` (threads, PAD), and replays the tape with the loss's gradient
    w.r.t. the pixel (``grad_pixels`` (threads, PAD, nc)) into the gradient buffers. Each ray is
    traced once, where render and gradient pass trace it twice."""

    @nb.njit(cache=True, _nrt=False, error_model="numpy")
    def chunk(first, last, mode, origins, directions, up, persp, half_ds, h, levels, pitch, zmax, tau, base_depth,
              plate_walls, pixels, targets, m, scale, grad_h, grad_faces, tape, grad_pixel, total):
        k = origins.shape[0] // pixels.shape[0]
        weight = 1.0 / k
        for p in range(first, last):
            for c in range(nc):
                pixels[p, c] = 0.0
            tape[2][0] = 0
            for r in range(p * k, (p + 1) * k):
                _trace(origins, directions, r, up, persp, half_ds, h, levels, per_face, pitch, zmax, mode, tau,
                       base_depth, plate_walls, False, weight, nc, pixels, p, grad_h, grad_faces, True, tape)
            total[0] += scale * pixel_loss(loss, pixels[p], targets[p], m, scale, grad_pixel[0])
            _replay(tape, levels, nc, grad_pixel[0], grad_h, grad_faces)

    @nb.njit(parallel=True, cache=True)
    def run(mode, origins, directions, up, persp, half_ds, h, levels, pitch, tau, base_depth, plate_walls, pixels,
            targets, m, scale, grad_h, grad_faces, codes, weights, cursors, grad_pixels, totals):
        zmax = h.max()
        count = pixels.shape[0]
        blocks = grad_h.shape[0]
        for b in nb.prange(blocks):
            for c in range(b, (count + CHUNK - 1) // CHUNK, blocks):
                chunk(c * CHUNK, min((c + 1) * CHUNK, count), mode, origins, directions, up, persp, half_ds, h, levels,
                      pitch, zmax, tau, base_depth, plate_walls, pixels, targets, m, scale, grad_h[b], grad_faces[b],
                      (codes[b], weights[b], cursors[b]), grad_pixels[b], totals[b])

    return compile_once(run)


def face_colors(colors: np.ndarray) -> np.ndarray:
    """Per-face colours (ny, nx, 5, C) from per-bar (ny, nx, C) or per-face colours."""
    return colors if colors.ndim == 4 else np.repeat(colors[:, :, None, :], len(FACES), axis=2)


@dataclass(frozen=True, kw_only=True)
class Canvas:
    """What every render shares: pitch (mm), the base plate under the footprint (its colour, linear
    RGB, and how far its sides reach below ``z = 0``, mm), what its sides show (``plate_sides``:
    ``"base"``, the base colour; ``"walls"``, each border bar's outer wall continued down, in that
    wall's colour, as :mod:`vdinv.mesh` prints it) and the background colour (linear RGB)."""

    pitch_mm: float
    base_color: tuple[float, ...] = (0.0, 0.0, 0.0)
    base_depth_mm: float = 0.0
    plate_sides: str = "base"
    background: tuple[float, ...] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_choice("plate_sides", self.plate_sides, PLATE_SIDES)


@dataclass(frozen=True)
class _Prepared:
    bundle: RayBundle
    mode: int
    tau: float


PERSPECTIVE_BOX_ROWS = 4  # sub-pixel rows of a perspective box pixel, each box-averaged to first order, at least
PERSPECTIVE_ROW_DEG = 0.5  # and as many more as keep each sub-row within this angle (coarse, wide-angle pixels)
MASK_SAMPLES = 4  # sub-columns per pixel of the coverage masks (vdinv.predict_stage), whatever the scene renders with


def box_sampling(view: View, lateral_samples: int) -> tuple[int, int, str]:
    """How the ``box`` step samples a pixel of ``view``: sub-samples across and down, and the step
    each traces. A box step integrates exactly along each orthographic pixel column, and to first
    order along each sub-row of a perspective pixel: ``PERSPECTIVE_BOX_ROWS`` of them, or more
    where a pixel spans over ``PERSPECTIVE_BOX_ROWS * PERSPECTIVE_ROW_DEG`` degrees at the image's
    centre (the first order's error grows with the square of a sub-row's angle: 16 x 12 pixels at a
    fov of 120 degrees, 4.7e-3 mean absolute error against 8 x 8 supersampling with 4 sub-rows). A
    straight-down orthographic view has no vertical extent to integrate along, so there it averages
    square sub-samples of the hard step."""
    if view.projection == "orthographic":
        if view.elevation_deg > 90.0 - STRAIGHT_DOWN_DEG:
            n = max(lateral_samples, 4)
            return n, n, "hard"
        return lateral_samples, 1, "box"
    pixel_deg = math.degrees(2.0 * math.atan(math.tan(math.radians(view.fov_deg) / 2.0) / view.width))
    return lateral_samples, max(PERSPECTIVE_BOX_ROWS, math.ceil(pixel_deg / PERSPECTIVE_ROW_DEG)), "box"


@lru_cache(maxsize=64)
def _rays(view: View, grid_mm: tuple[float, float], across: int, down: int) -> RayBundle:
    """The rays of one view with ``across`` x ``down`` sub-samples per pixel (cached: they depend on
    the view and the grid's size only, not on the step's temperature)."""
    return rays(view, grid_mm, lateral_samples=across, vertical_samples=down)


def _prepare(view: View, grid_mm: tuple[float, float], step: Step, lateral_samples: int,
             lateral_shift: float = 0.0) -> _Prepared:
    """Rays for one view, sampled as :func:`box_sampling` says for the box step, one per pixel
    centre otherwise, each moved across its pixel by ``lateral_shift`` of the lateral sub-samples'
    spacing (:meth:`vdinv.cameras.RayBundle.shifted`), and the step mode and temperature the
    kernels take."""
    if step.name != "box":
        return _Prepared(_rays(view, grid_mm, 1, 1).shifted(lateral_shift), MODES[step.name], step.tau_mm)
    across, down, mode = box_sampling(view, lateral_samples)
    return _Prepared(_rays(view, grid_mm, across, down).shifted(lateral_shift), MODES[mode], 1.0)


def _tape(threads: int, entries: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-thread tapes of ``entries`` crossings for :func:`_fused_kernel` (see :func:`_cross`)."""
    return (np.empty((threads, entries, 3), np.int32), np.empty((threads, entries, 2)),
            np.zeros((threads, PAD), np.int64))


def _levels(colors: np.ndarray, canvas: Canvas) -> np.ndarray:
    """The colour (linear RGB) of every level code, (rows + 2, C): the rows of ``colors`` (per bar
    or per face), then the base, then the background (single-channel renders, such as masks, take
    the first channel of the canvas's colours)."""
    nc = colors.shape[-1]
    return np.concatenate([colors.reshape(-1, nc), np.asarray(canvas.base_color, dtype=np.float64)[None, :nc],
                           np.asarray(canvas.background, dtype=np.float64)[None, :nc]]).astype(np.float64)


def eye_obstruction(heights: np.ndarray, eye: np.ndarray, pitch_mm: float) -> str | None:
    """Why a perspective eye at ``eye`` (mm) cannot look at the bars ``heights`` (ny, nx, mm) of
    pitch ``pitch_mm``, or None where it can: from inside a bar every ray would show that bar's top,
    and from below the plate's top (``z < 0``) the plate's underside, which the model does not draw."""
    x, y, z = (float(c) for c in eye)
    where = f"the eye at ({x:.4g}, {y:.4g}, {z:.4g}) mm"
    if z < 0.0:
        return f"{where} is below the plate's top: a perspective view must look from z >= 0"
    ix, iy = math.floor(x / pitch_mm), math.floor(y / pitch_mm)
    ny, nx = heights.shape
    if 0 <= ix < nx and 0 <= iy < ny and z < heights[iy, ix]:
        return (f"{where} is inside bar (iy, ix) = ({iy}, {ix}) of height {heights[iy, ix]:.4g} mm: a perspective "
                f"view must look from outside the bars")
    return None


def _arguments(heights, levels, view, canvas, step, lateral_samples, lateral_shift=0.0):
    """The leading arguments of both kernels, and the step mode their variant takes."""
    ny, nx = heights.shape
    check_number("lateral_samples", lateral_samples, 1, integer=True)  # none would render nothing, silently
    prep = _prepare(view, (nx * canvas.pitch_mm, ny * canvas.pitch_mm), step, lateral_samples, lateral_shift)
    b = prep.bundle
    reason = eye_obstruction(heights, b.origins[0], canvas.pitch_mm) if b.perspective else None
    if reason is not None:  # (orthographic rays start far above the grid: vdinv.cameras.rays)
        raise ValueError(reason)
    return (b.origins, b.directions, b.up, b.perspective, 0.5 * b.pixel_height,
            np.ascontiguousarray(heights, dtype=np.float64), levels, canvas.pitch_mm, prep.tau, canvas.base_depth_mm,
            canvas.plate_sides == "walls"), prep.mode


def _buffers(heights: np.ndarray, colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-thread gradient buffers: heights (threads, ny * nx + 1), the last slot taking what
    depends on no height, and levels (threads, rows + 2, C), as :func:`_levels` orders them."""
    threads, nc = nb.get_num_threads(), colors.shape[-1]
    return np.zeros((threads, heights.size + 1)), np.zeros((threads, colors.size // nc + 2, nc))


def _gradients(grad_h: np.ndarray, grad_levels: np.ndarray, heights: np.ndarray, colors: np.ndarray):
    """The gradients w.r.t. heights and colours from the per-thread buffers of :func:`_buffers`."""
    return grad_h[:, :-1].sum(0).reshape(heights.shape), grad_levels[:, :-2].sum(0).reshape(colors.shape)


def render_view(heights: np.ndarray, colors: np.ndarray, view: View, canvas: Canvas, step: Step, *,
                lateral_samples: int = 4) -> np.ndarray:
    """The image (height, width, C) of one view, linear RGB, row 0 at the top.

    ``heights`` (ny, nx) mm; ``colors`` (ny, nx, C) or (ny, nx, 5, C) linear RGB. A ``box`` step
    averages ``lateral_samples`` sub-columns per pixel; other steps trace the pixel centre.
    """
    threads = nb.get_num_threads()
    image = np.empty((view.height * view.width, colors.shape[-1]))
    args, mode = _arguments(heights, _levels(colors, canvas), view, canvas, step, lateral_samples)
    none = np.zeros((threads, 0))
    _kernel(False, colors.shape[-1], colors.ndim == 4)(mode, *args, image, none, none[:, :, None])
    return image.reshape(view.height, view.width, -1)


def first_hits(heights: np.ndarray, origins: np.ndarray, directions: np.ndarray, pitch_mm: float) -> np.ndarray:
    """The face each ray (``origins`` and ``directions`` (R, 3), mm, from anywhere, rising or
    falling) meets first on the bars of ``heights`` (ny, nx, mm): its level code ``cell * 5 + face``
    (:data:`FACES` order), or ``5 * heights.size`` where the ray leaves the footprint or passes above
    everything. It is the ``hard`` pass of :func:`render_view` with every face's code as its colour,
    so the rays cross the cells exactly as the views' do."""
    codes = np.arange(len(FACES) * heights.size + 2, dtype=np.float64)[:, None]
    codes[-1] = codes[-2]  # the background: the same "nothing" as the base, which no ray from above z = 0 reaches
    image = np.empty((origins.shape[0], 1))
    none = np.zeros((nb.get_num_threads(), 0))
    _kernel(False, 1, True)(MODES["hard"], np.ascontiguousarray(origins, dtype=np.float64),
                            np.ascontiguousarray(directions, dtype=np.float64), np.zeros(3), False, 0.0,
                            np.ascontiguousarray(heights, dtype=np.float64), codes, pitch_mm, 1.0, 0.0, False,
                            image, none, none[:, :, None])
    return np.rint(image[:, 0]).astype(np.int64)


def render_views_loss_grad(heights: np.ndarray, colors: np.ndarray, views: Sequence[View], canvas: Canvas,
                           step: Step, targets: Sequence[np.ndarray], loss: str,
                           weights: tuple[float, ...] | None = None, *, lateral_samples: int = 4,
                           lateral_shift: float = 0.0) -> tuple[float, list[np.ndarray], np.ndarray, np.ndarray]:
    """The loss ``loss`` (:data:`vdinv.losses.LOSSES`, views weighted by ``weights``) of the
    images of :func:`render_view` against ``targets`` (one (height, width, C) array per view,
    linear RGB), the images, and the loss's gradients w.r.t. heights (ny, nx) and colours (shaped
    like ``colors``): equal to :func:`vdinv.losses.weighted_loss` followed by
    :func:`render_views_grad`, in one fused pass per view that traces each ray once. Every ray is
    moved across its pixel by ``lateral_shift`` of the lateral sub-samples' spacing (see
    :func:`_prepare`; 0: the sub-samples of :func:`render_view`)."""
    threads, nc = nb.get_num_threads(), colors.shape[-1]
    levels = _levels(colors, canvas)
    grad_h, grad_levels = _buffers(heights, colors)
    grad_pixels, totals = np.empty((threads, PAD, nc)), np.zeros((threads, PAD))
    m = loss_matrix(loss)
    images = []
    for view, target, scale in zip(views, targets, view_scales(loss, list(targets), weights), strict=True):
        args, mode = _arguments(heights, levels, view, canvas, step, lateral_samples, lateral_shift)
        image = np.empty((view.height * view.width, nc))
        # a ray crosses at most nx + ny - 1 cells, each with two breakpoints, and three more
        tape = _tape(threads, args[0].shape[0] // image.shape[0] * (2 * sum(heights.shape) + 3))
        _fused_kernel(nc, colors.ndim == 4, LOSSES[loss].code)(
            mode, *args, image, np.ascontiguousarray(target, dtype=np.float64).reshape(image.shape), m, scale, grad_h,
            grad_levels, *tape, grad_pixels, totals)
        images.append(image.reshape(view.height, view.width, nc))
    return (float(totals[:, 0].sum()), images, *_gradients(grad_h, grad_levels, heights, colors))


def render_views_grad(heights: np.ndarray, colors: np.ndarray, views: Sequence[View], canvas: Canvas, step: Step,
                      grad_images: Sequence[np.ndarray], *, lateral_samples: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Gradients w.r.t. heights (ny, nx) and colours (shaped like ``colors``) of a scalar loss whose
    gradients w.r.t. the images of :func:`render_view` of ``views`` are ``grad_images`` (one
    (height, width, C) array per view). The views share one set of per-thread buffers."""
    levels = _levels(colors, canvas)
    grad_h, grad_levels = _buffers(heights, colors)
    for view, grad_image in zip(views, grad_images, strict=True):
        args, mode = _arguments(heights, levels, view, canvas, step, lateral_samples)
        grads = np.ascontiguousarray(grad_image, dtype=np.float64).reshape(-1, colors.shape[-1])
        _kernel(True, colors.shape[-1], colors.ndim == 4)(mode, *args, grads, grad_h, grad_levels)
    return _gradients(grad_h, grad_levels, heights, colors)


def render_view_grad(heights: np.ndarray, colors: np.ndarray, view: View, canvas: Canvas, step: Step,
                     grad_image: np.ndarray, *, lateral_samples: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """:func:`render_views_grad` of one view."""
    return render_views_grad(heights, colors, (view,), canvas, step, (grad_image,), lateral_samples=lateral_samples)
