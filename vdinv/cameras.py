"""Views and their rays, in the conventions of ``shared/design/method.md`` section 4.

World (mm): x to the right, y away, z up; the grid occupies ``[0, nx p] x [0, ny p]`` with the
base top at ``z = 0``. A view with azimuth ``phi`` and elevation ``el`` (degrees) looks along

    forward = (cos phi cos el, sin phi cos el, -sin el)

(azimuth 0: a camera on the -x side looking towards +x; elevation 90 looks straight down) at a
target point (default: the centre of the base top). Image right is ``(sin phi, -cos phi, 0)``,
image up is ``cross(right, forward)``. Pixel row 0 is the top of the image, column 0 the left;
rays go through pixel centres. Orthographic views span ``extent_mm`` horizontally; perspective
views put the eye at ``target - forward * distance_mm`` with a horizontal field of view
``fov_deg`` (Mitsuba's default ``fov_axis = "x"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vdinv.errors import InputError, check_array, check_choice, check_number

PROJECTIONS = ("orthographic", "perspective")
PROJECTION_KEYS = {"orthographic": ("extent_mm",), "perspective": ("distance_mm", "fov_deg")}  # what each needs
MIN_ELEVATION_DEG = 0.5  # a view closer to the horizon than this sees the plate edge-on (and its white reference black)
MAX_DISTANCE_MM = 1e6  # a kilometre: the farthest eye, the widest orthographic image
STRAIGHT_DOWN_DEG = 1e-6  # an orthographic view this close to 90 degrees is straight down for the box step


@dataclass(frozen=True, kw_only=True)
class View:
    """One camera. Angles in degrees, lengths in mm, ``resolution`` as (width, height) pixels."""

    azimuth_deg: float = 0.0
    elevation_deg: float = 45.0
    projection: str = "orthographic"
    resolution: tuple[int, int] = (128, 128)
    extent_mm: float | None = None
    distance_mm: float | None = None
    fov_deg: float | None = None
    target_mm: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("resolution", "target_mm"):  # tuples, whatever sequence was given: a view is hashable
            value = getattr(self, name)
            if isinstance(value, (list, np.ndarray)):
                object.__setattr__(self, name, tuple(value.tolist() if isinstance(value, np.ndarray) else value))
        check_number("azimuth_deg", self.azimuth_deg, -360.0, 360.0)
        check_number("elevation_deg", self.elevation_deg, MIN_ELEVATION_DEG, 90.0)
        check_choice("projection", self.projection, PROJECTIONS)
        if len(self.resolution) != 2:
            raise InputError("resolution", f"expected [width, height], got {self.resolution!r}")
        for v in self.resolution:
            check_number("resolution", v, 1, 8192, integer=True)
        for name in PROJECTION_KEYS[self.projection]:
            if getattr(self, name) is None:
                raise InputError(name, f"a{'n' * (self.projection == 'orthographic')} {self.projection} view needs {name}"
                                       + (", the image width in mm" if name == "extent_mm" else ""))
        if self.extent_mm is not None:  # checked whichever the projection: a library caller may give all three
            check_number("extent_mm", self.extent_mm, 0.0, MAX_DISTANCE_MM, lo_open=True)
        if self.distance_mm is not None:
            check_number("distance_mm", self.distance_mm, 0.0, MAX_DISTANCE_MM, lo_open=True)
        if self.fov_deg is not None:
            check_number("fov_deg", self.fov_deg, 0.0, 180.0, lo_open=True, hi_open=True)
        if self.target_mm is not None:
            check_array("target_mm", self.target_mm, ndim=1, lo=-MAX_DISTANCE_MM, hi=MAX_DISTANCE_MM, shape={0: 3})

    @property
    def width(self) -> int:
        return int(self.resolution[0])

    @property
    def height(self) -> int:
        return int(self.resolution[1])


@dataclass(frozen=True)
class Frame:
    """A view's orthonormal frame and target point, world coordinates (mm)."""

    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    target: np.ndarray

    def back(self, distance_mm: float) -> np.ndarray:
        """The point ``distance_mm`` back from the target, against ``forward`` (mm): a perspective
        view's eye, an area light's centre."""
        return self.target - distance_mm * self.forward


def grid_centre(grid_size_mm: tuple[float, float]) -> np.ndarray:
    """The centre (mm) of the plate's top over a grid of ``grid_size_mm = (nx p, ny p)``: where a
    view without ``target_mm`` looks."""
    return np.array([grid_size_mm[0] / 2, grid_size_mm[1] / 2, 0.0])


def frame(view: View, grid_size_mm: tuple[float, float]) -> Frame:
    """Frame of ``view`` over a grid of ``grid_size_mm = (nx p, ny p)``."""
    phi, el = math.radians(view.azimuth_deg), math.radians(view.elevation_deg)
    forward = np.array([math.cos(phi) * math.cos(el), math.sin(phi) * math.cos(el), -math.sin(el)])
    right = np.array([math.sin(phi), -math.cos(phi), 0.0])
    up = np.cross(right, forward)
    target = grid_centre(grid_size_mm) if view.target_mm is None else np.asarray(view.target_mm, dtype=np.float64)
    return Frame(forward, right, up, target)


@dataclass(frozen=True)
class RayBundle:
    """Rays of one view, row-major over (height, width, lateral sub-samples).

    ``origins`` and ``directions`` (R, 3), mm; directions are not normalised: a perspective ray is
    ``forward + sx right + sy up`` with ``(sx, sy)`` on the image plane at unit distance, an
    orthographic one is ``forward``. ``pixel_height`` is the height of one of a pixel's sub-rows
    (``vertical_samples`` of :func:`rays`) in the units of ``sy`` (mm for orthographic, image-plane
    units for perspective). ``across`` (3,) is the step from one lateral sub-sample to the next in
    the same units (``size / lateral_samples`` times the frame's ``right``), which
    :meth:`shifted` moves the rays by.
    """

    origins: np.ndarray
    directions: np.ndarray
    up: np.ndarray
    perspective: bool
    pixel_height: float
    samples: int
    across: np.ndarray

    def shifted(self, fraction: float) -> RayBundle:
        """The same rays with every lateral sub-sample moved across its pixel by ``fraction`` of the
        sub-samples' spacing (a shift of 1 puts each where its right-hand neighbour was): a
        perspective ray's image-plane point moves, an orthographic ray's origin (mm)."""
        if fraction == 0.0:
            return self
        step = fraction * self.across
        if self.perspective:
            return replace(self, directions=self.directions + step)
        return replace(self, origins=self.origins + step)


def rays(view: View, grid_size_mm: tuple[float, float], *, lateral_samples: int = 1,
         vertical_samples: int = 1) -> RayBundle:
    """Rays through the centres of ``lateral_samples x vertical_samples`` equal sub-pixels of every
    pixel (one ray through each pixel centre by default)."""
    f = frame(view, grid_size_mm)
    w, h = view.width, view.height
    n = lateral_samples
    if view.projection == "orthographic":
        size = view.extent_mm / w
    else:
        size = 2.0 * math.tan(math.radians(view.fov_deg) / 2.0) / w
    sub = (np.arange(n) + 0.5) / n - 0.5
    sub_y = (np.arange(vertical_samples) + 0.5) / vertical_samples - 0.5
    cols = (np.arange(w) + 0.5 - w / 2)[None, :, None, None] + sub[None, None, None, :]
    rows = (h / 2 - np.arange(h) - 0.5)[:, None, None, None] - sub_y[None, None, :, None]
    sx = np.broadcast_to(cols * size, (h, w, sub_y.size, n)).reshape(-1)
    sy = np.broadcast_to(rows * size, (h, w, sub_y.size, n)).reshape(-1)
    if view.projection == "orthographic":
        # far enough back that the origins stand above every breakpoint a box step reaches: a pixel's
        # height, measured as a height on a wall, is its size over cos(el), and grows without bound
        # towards 90 degrees (straight down, within STRAIGHT_DOWN_DEG, has no box step); and by as much
        # again as the look-at point lies from the grid (a target_mm along the line of sight moves nothing)
        steep = max(math.cos(math.radians(view.elevation_deg)), math.cos(math.radians(90.0 - STRAIGHT_DOWN_DEG)))
        back = (4.0 * (view.extent_mm * max(1.0, h / w) + sum(grid_size_mm)) + 1e3 + 4.0 * size / steep
                + float(np.linalg.norm(f.target - grid_centre(grid_size_mm))))
        origins = f.target + sx[:, None] * f.right + sy[:, None] * f.up - back * f.forward
        directions = np.broadcast_to(f.forward, origins.shape).copy()
    else:
        eye = f.back(view.distance_mm)
        directions = f.forward + sx[:, None] * f.right + sy[:, None] * f.up
        origins = np.broadcast_to(eye, directions.shape).copy()
    return RayBundle(origins, directions, f.up, view.projection == "perspective", size / vertical_samples,
                     sub_y.size * n, size / n * f.right)
