"""The seed's 2D strip model: a row of strips seen by orthographic cameras from the left or right.

Geometry (mm): ``n`` strips of equal width ``w = total_width_mm / n`` cover ``x in [0, n w]``;
strip ``i`` spans ``[i w, (i + 1) w]`` and rises from ``z = 0`` to ``heights[i]``. It stands on a base
plate under ``[0, n w]``. Colours are linear RGB (any channel count) per strip, ``(n, C)``, or per
face, ``(n, 3, C)`` in the order top, -x wall, +x wall.

A camera looks from the ``left`` (towards +x) or the ``right`` (towards -x), down at
``elevation_deg``. Its parallel rays are labelled by the height ``y`` (mm) at which they cross the
camera's reference line, the near edge of the row (``x = 0`` for the left camera, ``x = n w`` for the
right one). With the slope ``s = tan(elevation)`` and strips indexed from the camera's side
(``j = 0`` nearest), a ray clears strip ``j`` iff ``y > theta_j = h_j + s (j + 1) w`` (its far top
corner). With the running maximum ``M_j`` of the thetas (and ``M_-1 = 0``, the near bottom corner
of the row), the ray lands on strip ``j`` iff ``M_{j-1} < y <= M_j``: on its near wall up to
``a_j = max(h_j + s j w, M_{j-1})`` (the near top corner), on its top above. Below ``0`` a ray hits
the front of the base plate, above ``M_{n-1}`` it misses the row (background). The colour along
``y`` is thus piecewise constant with breakpoints ``0, a_0, M_0, a_1, M_1, ...`` and is evaluated by
:mod:`vdinv.steps`.

The seed (its section 3.2) prints the slope as ``dx/dy``; with the direction written as
``(cos el, -sin el)`` the slope is ``-dy/dx = tan el``, which the brute-force ray caster confirms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vdinv.errors import InputError, check_array, check_choice, check_number
from vdinv.steps import Rays, Step, StepSupport, composite, composite_grad

SIDES = ("left", "right")
FACES = ("top", "-x", "+x")


@dataclass(frozen=True, kw_only=True)
class Camera2D:
    """An orthographic camera on one side of the row; ``rays`` label heights (mm) on its reference line."""

    side: str
    elevation_deg: float
    rays: Rays

    def __post_init__(self) -> None:
        check_choice("side", self.side, SIDES)
        check_number("elevation_deg", self.elevation_deg, 0.0, 90.0, lo_open=True, hi_open=True)

    @property
    def slope(self) -> float:
        """``tan(elevation)``: how far the ray drops (mm) per mm travelled along x."""
        return math.tan(math.radians(self.elevation_deg))

    @property
    def near_wall(self) -> int:
        """Index in :data:`FACES` of the wall that faces this camera."""
        return 1 if self.side == "left" else 2

    @classmethod
    def covering(cls, side: str, elevation_deg: float, count: int, *, total_width_mm: float,
                 max_height_mm: float) -> "Camera2D":
        """``count`` equal pixels from the row's near bottom corner (``y = 0``) to the ray that
        grazes the far top corner of a row of maximal strips (``y = k_h + s n w``): every point of
        every possible design is seen, and rays above the design see the background."""
        cam = cls(side=side, elevation_deg=elevation_deg, rays=Rays.uniform(0.0, 1.0, count))
        return cls(side=side, elevation_deg=elevation_deg,
                   rays=Rays.uniform(0.0, max_height_mm + cam.slope * total_width_mm, count))


@dataclass(frozen=True, kw_only=True)
class StripScene:
    """Everything but the design: cameras, row width (mm), height bound (mm), base and background
    colours (linear RGB, ``C`` channels)."""

    cameras: tuple[Camera2D, ...]
    total_width_mm: float
    max_height_mm: float
    base_color: tuple[float, ...] = (0.0, 0.0, 0.0)
    background: tuple[float, ...] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.cameras:
            raise InputError("cameras", "at least one camera is required")
        check_number("total_width_mm", self.total_width_mm, 0.0, lo_open=True)
        check_number("max_height_mm", self.max_height_mm, 0.0, lo_open=True)
        check_array("base_color", self.base_color, ndim=1, lo=0.0, hi=1.0)
        check_array("background", self.background, ndim=1, lo=0.0, hi=1.0, shape={0: len(self.base_color)})

    @property
    def channels(self) -> int:
        return len(self.base_color)


def check_design(heights: object, colors: object, scene: StripScene) -> tuple[np.ndarray, np.ndarray]:
    """Validate a user's design: heights (n,) in ``[0, k_h]`` mm, colours (n, C) or (n, 3, C) in [0, 1]."""
    h = check_array("heights", heights, ndim=1, lo=0.0, hi=scene.max_height_mm)
    if h.size == 0:
        raise InputError("heights", "at least one strip is required")
    c = check_array("colors", colors, ndim=(2, 3), lo=0.0, hi=1.0, shape={0: h.size})
    if c.shape[-1] != scene.channels:
        raise InputError("colors", f"last axis must have {scene.channels} channels like base_color, got shape {c.shape}")
    if c.ndim == 3 and c.shape[1] != len(FACES):
        raise InputError("colors", f"per-face colours need shape (n, 3, C) in the order {', '.join(FACES)}")
    return h, c


def face_colors(colors: np.ndarray) -> np.ndarray:
    """Per-face colours (n, 3, C) from per-strip (n, C) or per-face (n, 3, C) colours."""
    return colors if colors.ndim == 3 else np.repeat(colors[:, None, :], len(FACES), axis=1)


@dataclass(frozen=True)
class _BreakTape:
    record: np.ndarray   # (n,) index of the strip holding the running max M_j, -1 for M_-1
    nu_wins: np.ndarray  # (n,) whether a_j is the near corner (else M_{j-1})


def camera_breaks(heights: np.ndarray, camera: Camera2D, width_mm: float) -> tuple[np.ndarray, _BreakTape]:
    """Breakpoints (2n + 1,) in mm along the camera's ray label ``y``, strips in camera order."""
    n = heights.size
    h = heights if camera.side == "left" else heights[::-1]
    s = camera.slope
    theta = h + s * width_mm * np.arange(1, n + 1)
    nu = h + s * width_mm * np.arange(n)
    running = np.maximum.accumulate(np.concatenate([[0.0], theta]))
    previous = running[:-1]
    breaks = np.empty(2 * n + 1)
    breaks[0] = 0.0
    breaks[1::2] = np.maximum(nu, previous)
    breaks[2::2] = running[1:]
    record = np.maximum.accumulate(np.where(theta > previous, np.arange(n), -1))
    return breaks, _BreakTape(record, nu >= previous)


def camera_breaks_grad(tape: _BreakTape, grad_breaks: np.ndarray, camera: Camera2D) -> np.ndarray:
    """Gradient w.r.t. the heights (n,), strip order, from the gradient w.r.t. the breakpoints.

    The running max passes its gradient to the arg-max strip; ties go to the earlier strip.
    """
    grad_near = grad_breaks[1::2]
    grad_max = grad_breaks[2::2].copy()
    grad_max[:-1] += np.where(tape.nu_wins[1:], 0.0, grad_near[1:])
    n = grad_max.size
    held = tape.record >= 0
    grad_h = np.bincount(tape.record[held], grad_max[held], minlength=n)
    grad_h += np.where(tape.nu_wins, grad_near, 0.0)
    return grad_h if camera.side == "left" else grad_h[::-1]


def camera_levels(faces: np.ndarray, camera: Camera2D, scene: StripScene) -> np.ndarray:
    """Levels (2n + 2, C): base, then (near wall, top) per strip in camera order, then background."""
    f = faces if camera.side == "left" else faces[::-1]
    levels = np.empty((2 * f.shape[0] + 2, f.shape[2]))
    levels[0] = scene.base_color
    levels[1:-1:2] = f[:, camera.near_wall]
    levels[2:-1:2] = f[:, 0]
    levels[-1] = scene.background
    return levels


def camera_levels_grad(grad_levels: np.ndarray, camera: Camera2D) -> np.ndarray:
    """Gradient w.r.t. the face colours (n, 3, C) from the gradient w.r.t. the levels."""
    n = (grad_levels.shape[0] - 2) // 2
    grad = np.zeros((n, len(FACES), grad_levels.shape[1]))
    grad[:, camera.near_wall] = grad_levels[1:-1:2]
    grad[:, 0] = grad_levels[2:-1:2]
    return grad if camera.side == "left" else grad[::-1]


@dataclass(frozen=True)
class RenderTape:
    """What :func:`render_grad` needs from :func:`render`."""

    colors_ndim: int
    cameras: tuple[Camera2D, ...]
    breaks: tuple[np.ndarray, ...]
    levels: tuple[np.ndarray, ...]
    supports: tuple[StepSupport, ...]
    break_tapes: tuple[_BreakTape, ...]


def render(heights: np.ndarray, colors: np.ndarray, scene: StripScene, step: Step) -> tuple[list[np.ndarray], RenderTape]:
    """What every camera sees: one (m, C) array of linear colours per camera, rays by ascending ``y``.

    ``heights`` (n,) mm and ``colors`` (n, C) or (n, 3, C) linear RGB are taken as given (no bound
    checks, so an optimiser may step outside the bounds; use :func:`check_design` on user input).
    """
    width = scene.total_width_mm / heights.size
    faces = face_colors(colors)
    images, breaks_all, levels_all, supports, tapes = [], [], [], [], []
    for cam in scene.cameras:
        breaks, tape = camera_breaks(heights, cam, width)
        levels = camera_levels(faces, cam, scene)
        values, support = composite(breaks, levels, cam.rays, step)
        images.append(values)
        breaks_all.append(breaks)
        levels_all.append(levels)
        supports.append(support)
        tapes.append(tape)
    return images, RenderTape(colors.ndim, scene.cameras, tuple(breaks_all), tuple(levels_all),
                              tuple(supports), tuple(tapes))


def render_grad(tape: RenderTape, grad_images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Gradients w.r.t. heights (n,) and colours (shaped as given to :func:`render`)."""
    n = tape.breaks[0].size // 2
    grad_h = np.zeros(n)
    grad_faces = np.zeros((n, len(FACES), tape.levels[0].shape[1]))
    for cam, breaks, levels, support, btape, g in zip(tape.cameras, tape.breaks, tape.levels,
                                                       tape.supports, tape.break_tapes, grad_images):
        grad_breaks, grad_levels = composite_grad(breaks, levels, support, g)
        grad_h += camera_breaks_grad(btape, grad_breaks, cam)
        grad_faces += camera_levels_grad(grad_levels, cam)
    return grad_h, grad_faces if tape.colors_ndim == 3 else grad_faces.sum(axis=1)
