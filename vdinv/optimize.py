"""Gradient-based design of heights and colours, with the seed's ablation techniques as options.

The optimiser is independent of the forward model: a :class:`Problem` maps heights (any grid shape,
mm) and colours (the same leading shape, then optional face axis, then channels; linear RGB in
[0, 1]) to a loss and its gradients at any resolution. Each step is "gradient step, then project".
The colour variables it optimises are those of a :class:`vdinv.colour_params.ColorModel`: the
colours themselves (default), or in gamut mode logits over a printer palette, whose colours are
convex mixes of the palette and so printable by construction.

Techniques, combinable, named in a ``+``-joined configuration string (``plain`` is none of them):

- ``barrier``: a quadratic penalty ``barrier_weight * mean(dist^2)`` on how far heights (relative
  to ``k_h``) and colours lie outside their bounds; keeps them near the bounds, not exactly in.
- ``clamp``: projection of heights onto ``[0, k_h]`` and colours onto ``[0, 1]`` after every step.
- ``subdivide``: coarse to fine. Start with ``2**subdivide_levels`` times fewer cells per axis, and
  split every cell into two equal ones along each axis at fixed steps (the schedule is computed
  before the loop); a split does not change the rendered image.
- ``perturb``: basin hopping. Every ``perturb_every`` steps, ``perturb_tries`` random jumps
  (explicit seeded generator) of the heights and colour variables of a random subset of cells and
  of cells hidden from every camera (zero gradient), each followed by ``perturb_polish`` gradient
  steps; the best of them replaces the design if it beats the unperturbed design polished alike.
- ``smooth``: annealed step sharpness: training with a logistic step whose temperature falls
  geometrically from ``smooth_tau_start_mm`` to ``smooth_tau_end_mm``.
- ``heightsmooth``: a height-smoothness penalty, ``heightsmooth_weight`` times the mean squared
  difference of neighbouring heights relative to ``k_h``.

Without ``smooth`` the training step is ``train_step`` (default: the exact pixel average ``box``).

In gamut mode colours need neither ``barrier`` nor ``clamp`` (they lie in [0, 1] by construction:
their barrier is zero and their projection the identity); both still act on the heights.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from vdinv.cameras import View, frame
from vdinv.colour_params import RGB, ColorModel
from vdinv.config import INTERNAL
from vdinv.errors import InputError, check_choice, check_number
from vdinv.steps import Step

TECHNIQUES = ("barrier", "clamp", "subdivide", "perturb", "smooth", "heightsmooth")
METHODS = ("adam", "gd")
INITS = ("uniform", "random")  # the seed's starting configurations, the columns of its ablation
PATTERN_INITS = ("ridges",)  # structured starts for 3D grids (:func:`ridges`)
# "view": along one view's rays (:func:`ridge_lines`); "azimuth": one ground direction (:func:`ridge_direction`)
RIDGE_ALONG = ("x", "y", "view", "azimuth")
LINE_RIDGES = ("view", "azimuth")  # the ``ridge_along`` values that rasterise :class:`RidgeLines`


def parse_config(config: str) -> tuple[str, ...]:
    """Techniques of a configuration string such as ``subdivide+barrier``; ``plain`` is none."""
    if config == "plain":
        return ()
    names = tuple(config.split("+"))
    for name in names:
        check_choice("config", name, TECHNIQUES)
    if len(set(names)) != len(names):
        raise InputError("config", f"technique named twice in {config!r}")
    return names


MAX_STEPS = 1_000_000  # a loss history of that many steps is 8 MB; far more is a typo (and memory runs out)


@dataclass(frozen=True, kw_only=True)
class OptimizerSettings:
    """Optimiser settings. Learning rates are per step: mm for heights, colour units for colours
    (logit units for the logits of gamut mode)."""

    techniques: tuple[str, ...] = field(default=(), metadata={INTERNAL: True})  # from a configuration's name
    method: str = "adam"
    steps: int = 800
    lr_height_mm: float = 0.05
    lr_color: float = 0.02
    lr_final_fraction: float = 0.1
    train_step: Step = field(default_factory=Step)
    barrier_weight: float = 1e3
    subdivide_levels: int = 3
    perturb_every: int = 40
    perturb_fraction: float = 0.1
    perturb_tries: int = 4
    perturb_polish: int = 10
    perturb_until: float = 0.75
    smooth_tau_start_mm: float = 0.5
    smooth_tau_end_mm: float = 0.01
    heightsmooth_weight: float = 1e-2

    def __post_init__(self) -> None:
        for name in self.techniques:
            check_choice("techniques", name, TECHNIQUES)
        check_choice("method", self.method, METHODS)
        check_number("steps", self.steps, 1, MAX_STEPS, integer=True)
        if "subdivide" in self.techniques and self.steps <= self.subdivide_levels:
            raise InputError("steps", f"{self.steps} steps cannot reach full resolution through "
                                      f"{self.subdivide_levels} subdivisions: at least {self.subdivide_levels + 1}")
        check_number("lr_height_mm", self.lr_height_mm, 0.0, lo_open=True)
        check_number("lr_color", self.lr_color, 0.0, lo_open=True)
        check_number("lr_final_fraction", self.lr_final_fraction, 0.0, 1.0)
        check_number("barrier_weight", self.barrier_weight, 0.0)
        check_number("subdivide_levels", self.subdivide_levels, 0, 12, integer=True)
        check_number("perturb_every", self.perturb_every, 1, integer=True)
        check_number("perturb_fraction", self.perturb_fraction, 0.0, 1.0)
        check_number("perturb_tries", self.perturb_tries, 1, integer=True)
        check_number("perturb_polish", self.perturb_polish, 0, integer=True)
        check_number("perturb_until", self.perturb_until, 0.0, 1.0)
        check_number("smooth_tau_start_mm", self.smooth_tau_start_mm, 0.0, lo_open=True)
        check_number("smooth_tau_end_mm", self.smooth_tau_end_mm, 0.0, self.smooth_tau_start_mm, lo_open=True)
        check_number("heightsmooth_weight", self.heightsmooth_weight, 0.0)

    def uses(self, technique: str) -> bool:
        return technique in self.techniques


class Problem(Protocol):
    """A forward model with a loss: what the optimiser needs."""

    max_height_mm: float

    def loss_grad(self, heights: np.ndarray, colors: np.ndarray, step: Step, *, sample: int = 0
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """Loss and its gradients w.r.t. heights (mm) and colours (linear RGB). ``sample`` is the
        optimiser's step, the same for every evaluation within it (its perturbations compare like
        with like), for a problem that samples its pixels differently from step to step."""


@dataclass(frozen=True)
class Schedule:
    """Per-step plan computed before the loop: resolution level, step function and learning-rate
    factor of each step.

    ``levels[t]`` counts the splits still to come at step ``t``; ``splits`` are the steps before
    which every cell is split.
    """

    levels: np.ndarray
    steps: tuple[Step, ...]
    splits: tuple[int, ...]
    lr_scale: np.ndarray


def make_schedule(settings: OptimizerSettings) -> Schedule:
    """The coarse-to-fine levels (equal numbers of steps per level), the annealed steps, and a
    cosine decay of the learning rate from 1 to ``lr_final_fraction`` over the run."""
    n = settings.steps
    depth = settings.subdivide_levels if settings.uses("subdivide") else 0
    levels = depth - (np.arange(n) * (depth + 1)) // n
    splits = tuple(int(t) for t in np.flatnonzero(np.diff(levels)) + 1)
    if settings.uses("smooth"):
        ratio = settings.smooth_tau_end_mm / settings.smooth_tau_start_mm
        taus = settings.smooth_tau_start_mm * ratio ** (np.arange(n) / max(n - 1, 1))
        steps = tuple(Step(name="logistic", tau_mm=float(t)) for t in taus)
    else:
        steps = (settings.train_step,) * n
    f = settings.lr_final_fraction
    lr_scale = f + (1.0 - f) * 0.5 * (1.0 + np.cos(np.pi * np.arange(n) / n))
    return Schedule(levels, steps, splits, lr_scale)


def split_cells(array: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """Split every cell into two equal ones along each of ``axes``."""
    for axis in axes:
        array = np.repeat(array, 2, axis=axis)
    return array


def split_axes(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The grid axes that coarse-to-fine refines: all but those of length 1 (a single row stays one)."""
    return tuple(a for a, n in enumerate(shape) if n > 1)


def initial_design(kind: str, shape: tuple[int, ...], color_tail: tuple[int, ...], max_height_mm: float,
                   rng: np.random.Generator, color_model: ColorModel = RGB, *, ridge_period: int = 10,
                   ridge_along: str = "y", ridge_width: int = 1, ridge_lines: RidgeLines | None = None,
                   pitch_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Heights (``shape``, mm) and colour variables (``shape + color_tail[:-1]`` and the model's
    variables) of the start. ``uniform``: every height ``k_h / 2`` and the model's uniform start
    (mid grey 0.5 for :data:`~vdinv.colour_params.RGB`); ``random``: heights uniform in ``[0, k_h]``
    and the model's random draws (colours uniform in [0, 1] per channel for ``RGB``), independently
    per cell and face; ``ridges``: the heights of :func:`ridges` and the uniform colours."""
    check_choice("init", kind, INITS + PATTERN_INITS)
    colors_shape = shape + color_tail[:-1]
    if kind == "uniform":
        return np.full(shape, 0.5 * max_height_mm), color_model.uniform(colors_shape)
    if kind == "ridges":
        return (ridges(shape, max_height_mm, ridge_period, ridge_along, ridge_width, lines=ridge_lines,
                       pitch_mm=pitch_mm), color_model.uniform(colors_shape))
    return rng.uniform(0.0, max_height_mm, shape), color_model.draw(colors_shape, rng)


@dataclass(frozen=True)
class RidgeLines:
    """The lines that ridges following a view run along: the ground traces of its rays. They meet
    at ``focus`` (x, y) mm, the ground point below a perspective view's eye, or are parallel to
    ``direction`` (x, y) for an orthographic view (``focus`` None). ``axis``: the grid axis they
    run closer to, "x" or "y"."""

    focus: tuple[float, float] | None
    direction: tuple[float, float]
    axis: str


def ridge_lines(view: View, grid_size_mm: tuple[float, float], field: str = "design.ridge_view") -> RidgeLines:
    """The :class:`RidgeLines` of ``view`` over a grid of ``grid_size_mm`` (mm). A view from straight
    above has no ground direction, and a perspective eye above the grid's band across its ridges
    sends rays every way: both are refused, naming ``field``."""
    f = frame(view, grid_size_mm)
    d = f.forward[:2]
    if np.hypot(*d) < 1e-9:
        raise InputError(field, "a view from straight above (elevation 90) has no ground direction for ridges")
    axis = "y" if abs(d[1]) >= abs(d[0]) else "x"
    if view.projection == "orthographic":
        return RidgeLines(None, (float(d[0]), float(d[1])), axis)
    eye = f.back(view.distance_mm)
    a = 1 if axis == "y" else 0
    if 0.0 <= eye[a] <= grid_size_mm[a]:
        raise InputError(field, f"the view's eye is above the grid's band ({axis} = {eye[a]:.1f} mm in "
                                f"[0, {grid_size_mm[a]:.1f}]): its rays fan out every way, so no ridges follow them")
    return RidgeLines((float(eye[0]), float(eye[1])), (float(d[0]), float(d[1])), axis)


def ridge_direction(azimuth_deg: float) -> RidgeLines:
    """Parallel :class:`RidgeLines` along the ground direction ``(cos a, sin a)`` of azimuth ``a``
    (degrees, measured like a view's: 0 along +x, 90 along +y). At 45 degrees the ridges are
    staircases of single cells along the grid's diagonal, whose every step shows a -x, a +x, a -y
    and a +y wall."""
    a = np.radians(check_number("design.ridge_azimuth_deg", azimuth_deg, 0.0, 180.0, hi_open=True))
    d = (round(float(np.cos(a)), 12), round(float(np.sin(a)), 12))  # 45 degrees: equal parts, slope exactly 1
    return RidgeLines(None, d, "y" if abs(d[1]) >= abs(d[0]) else "x")


def ridges(shape: tuple[int, int], max_height_mm: float, period: int, along: str, width: int = 1, *,
           lines: RidgeLines | None = None, pitch_mm: float = 1.0) -> np.ndarray:
    """Heights (ny, nx) mm of ridges ``width`` bars wide and ``k_h`` tall running along ``along``
    ("x" or "y"), one every ``period`` bars across it, on a floor of height 0; the pattern is
    centred on the grid. Wider ridges keep lateral bleed from mixing their two walls, at the cost of
    more tops that every view shares. ``along = "view"`` or ``"azimuth"`` runs them along ``lines``
    instead (:func:`ridge_lines`, :func:`ridge_direction`; bars of ``pitch_mm``): each ridge is the
    line through the cell where a straight ridge along ``lines.axis`` would cross the grid's middle
    (inside the grid or, for the ridges that enter it only elsewhere, outside), rasterised one run
    of ``width`` cells per row (or column), so a perspective view's ridges fan out from below its
    eye. Runs in neighbouring rows overlap or meet at a corner: ridges one bar wide along a
    diagonal are staircases of cells that touch only at their corners.

    With the ridges along y, views from -x and +x see the ridges' walls and tops only when the gaps
    are at most ``k_h / tan(elevation)`` wide, and a view along y looks down the channels onto the
    floor: three wall directions and a floor that the views do not share. Along a perspective
    view's rays, that view sees no side walls even at the edges of its image."""
    check_choice("ridge_along", along, RIDGE_ALONG)
    if len(shape) != 2:
        raise InputError("init", f"ridges need a 2D grid, got shape {shape}")
    if along in LINE_RIDGES and lines is None:
        raise InputError("ridge_along", f"{along!r} needs the ridge lines")
    axis = lines.axis if along in LINE_RIDGES else along
    n, m = (shape[1], shape[0]) if axis == "y" else (shape[0], shape[1])  # cells across, cells along
    check_number("ridge_period", period, 2, max(n, 2), integer=True)
    check_number("ridge_width", width, 1, period - 1, integer=True)
    span = n - width  # where a ridge may start
    offset = (span - span // period * period) // 2  # the same margin before the first ridge as after the last
    starts = np.arange(offset, span + 1, period)  # first cell of each ridge across the grid's middle
    # each ridge's cell across, per cell along: straight, or along its line through the middle
    across = np.broadcast_to(starts[:, None], (len(starts), m)).astype(np.float64)
    if along in LINE_RIDGES:
        # every ridge of the family that crosses the grid, also those that cross the middle outside it
        # (a diagonal's corners): per cell along, the cell across is affine in the ridge's start
        base, unit = _line_across(np.array([0.0, 1.0]), lines, axis, m, pitch_mm)
        slope = unit - base
        lo = np.min((-width - base) / slope)  # slope > 0: the start that first reaches cell -width
        hi = np.max((n - base) / slope)  # ... and the last that still reaches cell n
        starts = offset + period * np.arange(np.floor((lo - offset) / period), np.ceil((hi - offset) / period) + 1)
        across = _line_across(starts, lines, axis, m, pitch_mm)
    first = np.floor(np.round(across, 9) + 0.5).astype(int)  # (ridges, m); a tie to within 1e-9 rounds up
    profile = np.zeros((m, n))
    rows = np.arange(m)
    for k in range(width):
        cells = first + k
        inside = (cells >= 0) & (cells < n)
        profile[np.broadcast_to(rows, cells.shape)[inside], cells[inside]] = max_height_mm
    return profile if axis == "y" else profile.T.copy()


def _line_across(starts: np.ndarray, lines: RidgeLines, axis: str, m: int, pitch_mm: float) -> np.ndarray:
    """Cells across (ridges, m), fractional, of the ridges along ``lines`` that cross the grid's
    middle at cells ``starts`` across, per cell along (bars of ``pitch_mm``)."""
    a, b = (0, 1) if axis == "y" else (1, 0)  # across, along (x, y indices)
    middle = 0.5 * m * pitch_mm
    centres = (starts + 0.5) * pitch_mm  # where each ridge crosses the middle, mm across
    along_mm = (np.arange(m) + 0.5) * pitch_mm
    if lines.focus is None:
        slope = np.full_like(centres, lines.direction[a] / lines.direction[b])
    else:
        slope = (centres - lines.focus[a]) / (middle - lines.focus[b])
    return (centres[:, None] + slope[:, None] * (along_mm[None, :] - middle)) / pitch_mm - 0.5


def _outside(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Signed distance outside ``[lo, hi]`` (0 inside)."""
    return np.minimum(x - lo, 0.0) + np.maximum(x - hi, 0.0)


def penalties(heights: np.ndarray, colors: np.ndarray, settings: OptimizerSettings,
              max_height_mm: float) -> tuple[float, np.ndarray, np.ndarray]:
    """The barrier and height-smoothness penalties and their gradients."""
    loss, gh, gc = 0.0, np.zeros_like(heights), np.zeros_like(colors)
    if settings.uses("barrier"):
        dh = _outside(heights / max_height_mm, 0.0, 1.0)
        dc = _outside(colors, 0.0, 1.0)
        w = settings.barrier_weight
        loss += w * (np.mean(dh**2) + np.mean(dc**2))
        gh += w * 2.0 * dh / (dh.size * max_height_mm)
        gc += w * 2.0 * dc / dc.size
    if settings.uses("heightsmooth"):
        w = settings.heightsmooth_weight / max_height_mm**2
        count = sum(heights.size - heights.size // heights.shape[a] for a in range(heights.ndim))
        for axis in range(heights.ndim):
            d = np.diff(heights, axis=axis)
            loss += w * float(np.vdot(d, d)) / count
            g = 2.0 * w * d / count
            pad = [(0, 0)] * heights.ndim
            pad[axis] = (1, 0)
            gh += np.pad(g, pad)
            pad[axis] = (0, 1)
            gh -= np.pad(g, pad)
    return loss, gh, gc


@dataclass
class _State:
    """Parameters (heights, colour variables) with their Adam moments (zeros under plain gradient
    descent)."""

    h: np.ndarray
    c: np.ndarray
    mh: np.ndarray
    vh: np.ndarray
    mc: np.ndarray
    vc: np.ndarray

    @classmethod
    def start(cls, h: np.ndarray, c: np.ndarray) -> "_State":
        return cls(h, c, np.zeros_like(h), np.zeros_like(h), np.zeros_like(c), np.zeros_like(c))

    def split(self, axes: tuple[int, ...]) -> "_State":
        return _State(*(split_cells(a, axes) for a in (self.h, self.c, self.mh, self.vh, self.mc, self.vc)))

    def replaced(self, h: np.ndarray, c: np.ndarray, mask_h: np.ndarray, mask_c: np.ndarray) -> "_State":
        """New parameters, with the moments of the replaced cells reset."""
        return _State(h, c, np.where(mask_h, 0.0, self.mh), np.where(mask_h, 0.0, self.vh),
                      np.where(mask_c, 0.0, self.mc), np.where(mask_c, 0.0, self.vc))


def adam_direction(g: np.ndarray, m: np.ndarray, v: np.ndarray, t: int,
                    beta1: float = 0.9, beta2: float = 0.999) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adam's bias-corrected step direction for gradient ``g`` at step ``t`` (from 1), and the
    updated first and second moments ``m`` and ``v``."""
    m = beta1 * m + (1 - beta1) * g
    v = beta2 * v + (1 - beta2) * g * g
    return (m / (1 - beta1**t)) / (np.sqrt(v / (1 - beta2**t)) + 1e-12), m, v


@dataclass(frozen=True)
class Result:
    """Final heights (mm), colours (linear RGB) and colour variables (the colours themselves, or
    the logits of gamut mode), the per-step training loss, and how many perturbations were kept."""

    heights: np.ndarray
    colors: np.ndarray
    color_vars: np.ndarray
    loss_history: np.ndarray
    accepted_perturbations: int


def project(heights: np.ndarray, colors: np.ndarray, max_height_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Heights (mm) clipped to ``[0, max_height_mm]`` and colours (linear RGB) to [0, 1]: the
    nearest printable design."""
    return np.clip(heights, 0.0, max_height_mm), np.clip(colors, 0.0, 1.0)


class _Descent:
    """One problem, one settings object, one schedule, one colour model: gradient steps and
    perturbation hops."""

    def __init__(self, problem: Problem, settings: OptimizerSettings, schedule: Schedule, color_model: ColorModel):
        self.problem, self.settings, self.schedule, self.color_model = problem, settings, schedule, color_model
        self.k_h = problem.max_height_mm

    def evaluate(self, state: _State, t: int) -> tuple[float, np.ndarray, np.ndarray]:
        """Training loss (model loss plus penalties) at step ``t`` and its gradients w.r.t. the
        heights and the colour variables."""
        colors = self.color_model.colors(state.c)
        loss, gh, gc = self.problem.loss_grad(state.h, colors, self.schedule.steps[t], sample=t)
        extra, ph, pc = penalties(state.h, colors, self.settings, self.k_h)
        return loss + extra, gh + ph, self.color_model.grad(state.c, gc + pc)

    def advance(self, state: _State, t: int, grads: tuple[np.ndarray, np.ndarray] | None = None) -> _State:
        """One gradient step with the learning rate of step ``t``, then the projection if clamping."""
        s = self.settings
        gh, gc = grads if grads is not None else self.evaluate(state, t)[1:]
        lr_h, lr_c = s.lr_height_mm * self.schedule.lr_scale[t], s.lr_color * self.schedule.lr_scale[t]
        if s.method == "adam":
            dh, mh, vh = adam_direction(gh, state.mh, state.vh, t + 1)
            dc, mc, vc = adam_direction(gc, state.mc, state.vc, t + 1)
            state = _State(state.h - lr_h * dh, state.c - lr_c * dc, mh, vh, mc, vc)
        else:
            state = _State(state.h - lr_h * gh, state.c - lr_c * gc, state.mh, state.vh, state.mc, state.vc)
        if s.uses("clamp"):
            state = replace(state, h=np.clip(state.h, 0.0, self.k_h), c=self.color_model.project(state.c))
        return state

    def polish(self, state: _State, t: int) -> tuple[float, _State]:
        """``perturb_polish`` gradient steps at step ``t``'s settings, then the loss reached."""
        for _ in range(self.settings.perturb_polish):
            state = self.advance(state, t)
        return self.evaluate(state, t)[0], state

    def hop(self, state: _State, t: int, grads: tuple[np.ndarray, np.ndarray],
            rng: np.random.Generator) -> tuple[_State, bool]:
        """Basin hopping: random jumps of some cells (always including hidden ones with some
        probability), each polished by a few gradient steps, against the unperturbed design polished
        alike; the lowest loss wins."""
        s, spatial = self.settings, state.h.ndim
        gh, gc = grads
        hidden = (gh == 0) & np.all((gc == 0).reshape(state.h.shape + (-1,)), axis=-1)
        best_loss, best = self.polish(state, t)
        won = False
        for _ in range(s.perturb_tries):
            chosen = (rng.random(state.h.shape) < s.perturb_fraction) | (hidden & (rng.random(state.h.shape) < 0.5))
            chosen_c = chosen.reshape(chosen.shape + (1,) * (state.c.ndim - spatial))
            h_try = np.where(chosen, rng.uniform(0.0, self.k_h, state.h.shape), state.h)
            c_try = np.where(chosen_c, self.color_model.draw(state.c.shape[:-1], rng), state.c)
            loss, candidate = self.polish(state.replaced(h_try, c_try, chosen, chosen_c), t)
            if loss < best_loss:
                best_loss, best, won = loss, candidate, True
        return best, won


@dataclass(frozen=True)
class Checkpoint:
    """Everything needed to continue a run exactly: the next step, the parameters with their Adam
    moments, the loss history so far, the kept perturbations and the generator's state."""

    step: int
    arrays: dict[str, np.ndarray]
    history: np.ndarray
    accepted: int
    rng_state: dict


def optimize(problem: Problem, heights: np.ndarray, color_vars: np.ndarray, settings: OptimizerSettings, *,
             rng: np.random.Generator, progress: Callable[[int, float], None] | None = None,
             resume: Checkpoint | None = None, checkpoint_every: int = 0,
             on_checkpoint: Callable[[Checkpoint], None] | None = None,
             refine: tuple[int, ...] | None = None, color_model: ColorModel = RGB) -> Result:
    """Optimise from the given start (at the schedule's coarsest resolution when subdividing).

    ``heights`` (shape S, mm), ``color_vars``: the colour variables of ``color_model`` (S + tail;
    under the default :data:`~vdinv.colour_params.RGB` the colours, linear RGB; see
    :func:`initial_design`). ``rng`` drives perturbations; the result is deterministic for a given
    generator state. ``progress(step, loss)`` is called after each step; ``on_checkpoint`` every
    ``checkpoint_every`` steps, and a run continued from its ``resume`` checkpoint ends exactly as
    an uninterrupted one. ``refine`` names the grid axes that subdivision splits (default: all of
    them).
    """
    refine = tuple(range(heights.ndim)) if refine is None else refine
    schedule = make_schedule(settings)
    descent = _Descent(problem, settings, schedule, color_model)
    state = _State.start(heights.astype(np.float64), color_vars.astype(np.float64))
    history = np.empty(settings.steps)
    last_perturb = int(settings.perturb_until * settings.steps)
    accepted, first = 0, 0
    if resume is not None:
        state = _State(**resume.arrays)
        first, accepted = resume.step, resume.accepted
        history[:first] = resume.history
        rng.bit_generator.state = resume.rng_state
    for t in range(first, settings.steps):
        if t in schedule.splits:
            state = state.split(refine)
        loss, gh, gc = descent.evaluate(state, t)
        if settings.uses("perturb") and 0 < t < last_perturb and t % settings.perturb_every == 0:
            state, won = descent.hop(state, t, (gh, gc), rng)
            accepted += won
            loss, gh, gc = descent.evaluate(state, t)
        history[t] = loss
        state = descent.advance(state, t, (gh, gc))
        if progress is not None:
            progress(t, loss)
        if on_checkpoint is not None and checkpoint_every and (t + 1) % checkpoint_every == 0 and t + 1 < settings.steps:
            on_checkpoint(Checkpoint(t + 1, dict(vars(state)), history[:t + 1].copy(), accepted,
                                     rng.bit_generator.state))
    return Result(state.h, color_model.colors(state.c), state.c, history, accepted)


def coarse_shape(shape: tuple[int, ...], settings: OptimizerSettings, refine: tuple[int, ...] | None = None, *,
                 names: tuple[str, ...] | None = None) -> tuple[int, ...]:
    """The starting grid shape: the ``refine`` axes (default: all) of ``shape`` divided by
    ``2**subdivide_levels`` when subdividing. ``names``: what errors call each axis (a scene's
    ``grid.ny`` and ``grid.nx``); without them, an error names ``subdivide_levels``."""
    if not settings.uses("subdivide"):
        return shape
    refine = tuple(range(len(shape))) if refine is None else refine
    factor = 2 ** settings.subdivide_levels
    for axis in refine:
        if shape[axis] % factor and names is None:
            raise InputError("subdivide_levels", f"grid axis {axis} has {shape[axis]} cells, not divisible by "
                                                 f"2**{settings.subdivide_levels}")
        if shape[axis] % factor:
            raise InputError(names[axis], f"{shape[axis]} bars, which coarse to fine cannot halve subdivide_levels = "
                                          f"{settings.subdivide_levels} times: a multiple of {factor}")
    return tuple(n // factor if a in refine else n for a, n in enumerate(shape))

