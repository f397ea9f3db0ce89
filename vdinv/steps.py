"""Colour along one ray coordinate: a piecewise-constant signal seen through a step function.

This is the 1D core shared by the 2D strip model and by every slice of the 3D heightfield model.
Along a ray coordinate ``y`` (mm) the colour is piecewise constant:

    colour(y) = L[0] + sum_k H(y - b[k]) * (L[k+1] - L[k])

with ``K`` non-decreasing breakpoints ``b`` (mm) and ``K + 1`` levels ``L`` (linear RGB or any
channel count): ``L[0]`` below the first breakpoint, ``L[K]`` above the last. A ray (hard, logistic)
or a pixel interval (box) sees the signal through a step ``S`` in place of ``H``:

- ``hard``: ``S = 1 if y > b else 0``, at ray heights ``y`` (evaluation; zero gradient).
- ``logistic``: ``S = sigmoid((y - b) / tau)``, temperature ``tau`` in mm. Terms with
  ``|y - b| > LOGISTIC_WINDOW tau`` (16) are taken as exactly 0 or 1: the neglected tail is below 1.2e-7.
- ``box``: ``S = clip((e_hi - b) / (e_hi - e_lo), 0, 1)``, the exact average of ``H`` over the pixel
  interval ``[e_lo, e_hi]``; piecewise linear in ``b``, no temperature.

Fast path: ``S`` is 1 above a per-breakpoint threshold, 0 below it, and non-trivial only inside a
narrow window, so a pixel's value is a prefix sum plus a few sparse terms. Forward and gradient
cost ``O((K + m) log m)`` plus the window entries. :func:`composite_dense` evaluates the same sum
with the full ``m x K`` step matrix: it is the naive reference the fast path is tested and
benchmarked against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vdinv.errors import InputError, check_choice, check_number

STEP_NAMES = ("hard", "logistic", "box")
LOGISTIC_WINDOW = 16.0  # in temperatures; sigmoid(-16) = 1.1e-7


@dataclass(frozen=True, kw_only=True)
class Step:
    """A step function by name; ``tau_mm`` is the logistic temperature in mm."""

    name: str = "box"
    tau_mm: float = 0.05

    def __post_init__(self) -> None:
        check_choice("name", self.name, STEP_NAMES)
        check_number("tau_mm", self.tau_mm, 0.0, lo_open=True)


@dataclass(frozen=True)
class Rays:
    """The rays of one 1D image, by the edges of their pixel intervals.

    ``edges`` (m + 1,) in mm, strictly increasing and contiguous; ray ``p`` runs through the pixel
    centre ``(edges[p] + edges[p + 1]) / 2``.
    """

    edges: np.ndarray

    def __post_init__(self) -> None:
        e = np.asarray(self.edges, dtype=np.float64)
        if e.ndim != 1 or e.size < 2 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
            raise InputError("rays.edges", "expected at least 2 finite, strictly increasing edges (mm)")
        object.__setattr__(self, "edges", e)

    @classmethod
    def uniform(cls, lo_mm: float, hi_mm: float, count: int) -> "Rays":
        """``count`` equal pixels covering ``[lo_mm, hi_mm]``."""
        check_number("rays", count, 1, integer=True)
        return cls(np.linspace(lo_mm, hi_mm, int(count) + 1))

    @property
    def centers(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def count(self) -> int:
        return self.edges.size - 1


@dataclass(frozen=True)
class StepSupport:
    """Where the step matrix ``S[p, k]`` is not trivially 0 or 1.

    ``S[p, k] = 1`` for ``p >= full[k]`` outside the window, ``0`` below it; the window entries are
    listed as ``(k[i], p[i])`` with values ``s[i]`` and derivatives ``ds[i] = dS/db``.
    """

    full: np.ndarray
    k: np.ndarray
    p: np.ndarray
    s: np.ndarray
    ds: np.ndarray


def _window_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All pairs ``(k, p)`` with ``lo[k] <= p < hi[k]``, as two flat index arrays."""
    counts = hi - lo
    k = np.repeat(np.arange(lo.size), counts)
    starts = np.cumsum(counts) - counts
    p = lo[k] + (np.arange(k.size) - starts[k])
    return k, p


def step_support(breaks: np.ndarray, rays: Rays, step: Step) -> StepSupport:
    """The sparse structure of ``S`` for sorted ``breaks`` (K,) in mm."""
    y = rays.centers
    if step.name == "hard":
        full = np.searchsorted(y, breaks, side="right")
        empty = np.zeros(0, dtype=np.int64)
        return StepSupport(full, empty, empty, np.zeros(0), np.zeros(0))
    if step.name == "logistic":
        width = LOGISTIC_WINDOW * step.tau_mm
        lo = np.searchsorted(y, breaks - width, side="left")
        hi = np.searchsorted(y, breaks + width, side="right")
        k, p = _window_pairs(lo, hi)
        s = 0.5 * (1.0 + np.tanh(0.5 * (y[p] - breaks[k]) / step.tau_mm))
        return StepSupport(hi, k, p, s, -s * (1.0 - s) / step.tau_mm)
    # box: the breakpoint falls inside at most one pixel, the one whose interval holds it.
    e = rays.edges
    pix = np.searchsorted(e, breaks, side="right") - 1
    inside = (pix >= 0) & (pix < rays.count)
    k = np.flatnonzero(inside)
    p = pix[inside]
    width = e[p + 1] - e[p]
    full = np.where(inside, pix + 1, np.where(pix < 0, 0, rays.count))
    return StepSupport(full, k, p, (e[p + 1] - breaks[k]) / width, -1.0 / width)


def _bincount_rows(index: np.ndarray, weights: np.ndarray, length: int) -> np.ndarray:
    """``out[i] = sum of weights[j] over j with index[j] == i``, for 2D ``weights`` (J, C)."""
    return np.stack([np.bincount(index, weights[:, c], minlength=length) for c in range(weights.shape[1])], 1)


def composite(breaks: np.ndarray, levels: np.ndarray, rays: Rays, step: Step) -> tuple[np.ndarray, StepSupport]:
    """Pixel values (m, C) of the signal; also returns the support needed by :func:`composite_grad`.

    ``breaks`` (K,) non-decreasing, mm. ``levels`` (K + 1, C), any colour encoding (it passes through
    linearly; vdinv uses linear RGB).
    """
    sup = step_support(breaks, rays, step)
    jumps = np.diff(levels, axis=0)
    m = rays.count
    values = levels[0] + np.cumsum(_bincount_rows(sup.full, jumps, m + 1)[:m], axis=0)
    if sup.k.size:
        values += _bincount_rows(sup.p, sup.s[:, None] * jumps[sup.k], m)
    return values, sup


def composite_grad(breaks: np.ndarray, levels: np.ndarray, sup: StepSupport,
                   grad_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of a scalar loss w.r.t. ``breaks`` (K,) and ``levels`` (K + 1, C).

    ``grad_values`` (m, C) is the loss gradient w.r.t. the pixel values of :func:`composite`.
    """
    jumps = np.diff(levels, axis=0)
    K = breaks.size
    suffix = np.concatenate([np.cumsum(grad_values[::-1], axis=0)[::-1], np.zeros((1, grad_values.shape[1]))])
    grad_jumps = suffix[sup.full]
    grad_breaks = np.zeros(K)
    if sup.k.size:
        g = grad_values[sup.p]
        grad_jumps += _bincount_rows(sup.k, sup.s[:, None] * g, K)
        grad_breaks = np.bincount(sup.k, sup.ds * np.einsum("ic,ic->i", g, jumps[sup.k]), minlength=K)
    grad_levels = np.zeros_like(levels)
    grad_levels[0] = suffix[0]
    grad_levels[1:] += grad_jumps
    grad_levels[:-1] -= grad_jumps
    return grad_breaks, grad_levels


def step_matrix_dense(breaks: np.ndarray, rays: Rays, step: Step) -> tuple[np.ndarray, np.ndarray]:
    """The full step matrix ``S`` (m, K) and ``dS/db`` (m, K), straight from the definitions."""
    if step.name == "hard":
        s = (rays.centers[:, None] > breaks[None, :]).astype(np.float64)
        return s, np.zeros_like(s)
    if step.name == "logistic":
        s = 0.5 * (1.0 + np.tanh(0.5 * (rays.centers[:, None] - breaks[None, :]) / step.tau_mm))
        return s, -s * (1.0 - s) / step.tau_mm
    lo, hi = rays.edges[:-1, None], rays.edges[1:, None]
    raw = (hi - breaks[None, :]) / (hi - lo)
    inside = (raw > 0.0) & (raw <= 1.0)  # the pixel holding b, its lower edge included, as the fast path
    return np.clip(raw, 0.0, 1.0), np.where(inside, -1.0 / (hi - lo), 0.0)


def composite_dense(breaks: np.ndarray, levels: np.ndarray, rays: Rays, step: Step,
                    grad_values: np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None):
    """Naive ``O(m K)`` reference of :func:`composite` (and of its gradient if ``grad_values``: the
    loss's gradient w.r.t. the values, or a function that gives it from the values, so that a loss of
    the values themselves needs one step matrix, not two)."""
    s, ds = step_matrix_dense(breaks, rays, step)
    jumps = np.diff(levels, axis=0)
    values = levels[0] + s @ jumps
    if grad_values is None:
        return values
    if callable(grad_values):
        grad_values = grad_values(values)
    grad_breaks = np.einsum("pk,pc,kc->k", ds, grad_values, jumps)
    grad_jumps = s.T @ grad_values
    grad_levels = np.zeros_like(levels)
    grad_levels[0] = grad_values.sum(0)
    grad_levels[1:] += grad_jumps
    grad_levels[:-1] -= grad_jumps
    return values, grad_breaks, grad_levels
