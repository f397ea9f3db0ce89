"""Scene files (TOML): the grid, how to render it, the views with their targets, and the design run.

    name = "figure1-rgb"
    [grid]      nx, ny, pitch_mm, max_height_mm, colors = "bar" | "faces"
    [render]    background, base_color, base_depth_mm, step, tau_mm, lateral_samples, shading = "none" | "sky",
                shading_samples
    [design]    config, init, ridge_period, ridge_along, ridge_width, ridge_view, ridge_azimuth_deg,
                loss, seed, checkpoint_every, printer (gamut mode), jitter, [design.optimizer] ...
    [lighting]  kind = "environment" | "area", radiance, and for "area": azimuth_deg, elevation_deg,
                distance_mm, size_mm, ambient
    [check]     tier, spp, seed, max_mean_delta_e, max_p95_delta_e, max_noise
    [finetune]  iterations, color_iterations, spp, lr_height_mm, lr_color, loss, height_gradient,
                laplacian, seed, checkpoint_every, log_every
    [[views]]   azimuth_deg, elevation_deg, projection, resolution, extent_mm | distance_mm + fov_deg,
                target_mm, weight, target = { color | hex | pattern | image, ... }

Lengths in mm, angles in degrees, colours linear RGB in [0, 1] (``hex`` is sRGB). Unknown keys and
bad values are rejected with the key's full name; image paths are relative to the scene file.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from vdinv.cameras import MAX_DISTANCE_MM, MIN_ELEVATION_DEG, PROJECTION_KEYS, Frame, View, frame
from vdinv.config import INTERNAL, from_mapping, read_toml, to_mapping
from vdinv.design3d import HeightfieldProblem
from vdinv.designs import MAX_HEIGHT_MM, MAX_PITCH_MM
from vdinv.errors import InputError, check_array, check_choice, check_number
from vdinv.heightfield import FACES, MASK_SAMPLES, Canvas, box_sampling
from vdinv.losses import LOSSES
from vdinv.materials import TIERS
from vdinv.optimize import (INITS, PATTERN_INITS, RIDGE_ALONG, OptimizerSettings, RidgeLines, parse_config,
                            ridge_direction, ridge_lines, ridges)
from vdinv.printers import DEFAULT_PRINTER, Printer, load_printer, shipped_printers
from vdinv.shading import SkyShading
from vdinv.steps import STEP_NAMES, Step
from vdinv.targets import TargetSpec, target_image

COLOR_MODES = ("bar", "faces")
SHADINGS = ("none", "sky")  # the analytic model's light: none (each face its albedo), or the uniform sky
LIGHTS = ("environment", "area")
SCENE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
SEED_MAX = 2**32 - 1  # Mitsuba's sampler seeds are 32-bit
MAX_CHECK_SPP = 65536  # the most samples per pixel a check renders a view with
HEIGHT_GRADIENTS = ("projective", "analytic")
MAX_RADIANCE = 1e6  # only the light's shape matters (renders are divided by a white reference)
MIN_RADIANCE = 1e-6  # a dimmer channel renders its white reference black in Mitsuba's float32
MIN_LIGHT_MM = 0.01  # the smallest area light: a smaller one lights nothing next to the ambient term
MAX_PIXELS = 2**24  # the views' pixels in all
MAX_RAYS = 2**27  # the box step's and the masks' rays over the views: the analytic renderer keeps 64 bytes each


@dataclass(frozen=True, kw_only=True)
class GridSpec:
    nx: int
    ny: int
    pitch_mm: float
    max_height_mm: float
    colors: str = "bar"

    def __post_init__(self) -> None:
        check_number("grid.nx", self.nx, 1, 4096, integer=True)
        check_number("grid.ny", self.ny, 1, 4096, integer=True)
        check_number("grid.pitch_mm", self.pitch_mm, 0.0, MAX_PITCH_MM, lo_open=True)
        check_number("grid.max_height_mm", self.max_height_mm, 0.0, MAX_HEIGHT_MM, lo_open=True)
        check_choice("grid.colors", self.colors, COLOR_MODES)


@dataclass(frozen=True, kw_only=True)
class RenderSpec:
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_color: tuple[float, float, float] | None = None
    base_depth_mm: float = 0.0
    step: str = "box"
    tau_mm: float = 0.05
    lateral_samples: int = 4
    shading: str = "none"
    shading_samples: int = SkyShading.samples

    def __post_init__(self) -> None:
        check_array("render.background", self.background, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
        if self.base_color is not None:
            check_array("render.base_color", self.base_color, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
        check_number("render.base_depth_mm", self.base_depth_mm, 0.0, MAX_HEIGHT_MM)
        check_choice("render.step", self.step, STEP_NAMES)
        check_number("render.tau_mm", self.tau_mm, 0.0, MAX_HEIGHT_MM, lo_open=True)
        check_number("render.lateral_samples", self.lateral_samples, 1, 64, integer=True)
        check_choice("render.shading", self.shading, SHADINGS)
        SkyShading(samples=self.shading_samples)

    def canvas(self, pitch_mm: float) -> Canvas:
        base = self.background if self.base_color is None else self.base_color
        return Canvas(pitch_mm=pitch_mm, base_color=tuple(base), base_depth_mm=self.base_depth_mm,
                      background=tuple(self.background))

    def step_function(self) -> Step:
        return Step(name=self.step, tau_mm=self.tau_mm)


@dataclass(frozen=True, kw_only=True)
class ViewSpec(View):
    """A camera (the fields of :class:`vdinv.cameras.View`), its target, and its weight in the
    design and fine-tuning losses (its pixels count ``weight`` times; default 1)."""

    target: TargetSpec
    weight: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("weight", self.weight, 0.0, 1e3, lo_open=True)
        for projection, names in PROJECTION_KEYS.items():
            for name in names:
                if projection != self.projection and getattr(self, name) is not None:
                    raise InputError(name, f"applies only to {projection} views; this one is {self.projection} "
                                           f"(remove the key, or set projection = \"{projection}\")")

    def camera(self) -> View:
        return View(**{f.name: getattr(self, f.name) for f in fields(View)})


@dataclass(frozen=True, kw_only=True)
class DesignSpec:
    """How ``vdinv design`` optimises: techniques, initial configuration, loss, seed, checkpoints,
    and the printer of gamut mode.

    ``printer``: None (default) optimises colours in linear RGB; a shipped printer's name or the
    path of a profile .toml (relative to the scene file) optimises in gamut mode, colours as convex
    mixes of that printer's palette (:class:`vdinv.colour_params.PaletteMix`).

    ``init``: the seed's ``uniform`` or ``random`` start, or ``ridges``
    (:func:`vdinv.optimize.ridges`: one ridge ``ridge_width`` bars wide every ``ridge_period``
    bars, running along ``ridge_along``: "x", "y", "view", along the rays of view ``ridge_view``
    (its index in scene order, default 0; :func:`vdinv.optimize.ridge_lines`), or "azimuth", along
    the ground direction ``ridge_azimuth_deg`` (degrees in [0, 180), 0 along +x, 90 along +y;
    :func:`vdinv.optimize.ridge_direction`)), which starts at full resolution and so excludes
    ``subdivide``. The ridge keys matter only for ``init = "ridges"``, and the ``optimizer`` keys
    of a technique only where ``config`` names it: they are accepted and unused otherwise, so that
    one table serves every configuration of an ablation or of a sweep over ``config``.

    ``jitter`` (default true): each optimiser step moves the views' lateral sub-samples across their
    pixels by its own fraction of their spacing (:func:`vdinv.design3d.jitter_shift`), so that
    the design is scored over the whole pixel rather than at ``render.lateral_samples`` fixed
    columns, between which ridges narrower than their spacing could hide. The prediction and the
    metrics keep the centred sub-samples.
    """

    config: str = "subdivide+clamp+smooth"
    init: str = "uniform"
    ridge_period: int = 10
    ridge_along: str = "y"
    ridge_width: int = 1
    ridge_view: int = 0
    ridge_azimuth_deg: float = 45.0
    loss: str = "mse"
    seed: int = 0
    checkpoint_every: int = 100
    printer: str | None = None
    jitter: bool = True
    optimizer: OptimizerSettings = field(default_factory=lambda: OptimizerSettings(
        steps=600, lr_height_mm=0.05, lr_color=0.02, subdivide_levels=2, smooth_tau_start_mm=0.5,
        smooth_tau_end_mm=0.02))

    def __post_init__(self) -> None:
        techniques = parse_config(self.config)
        check_choice("design.init", self.init, INITS + PATTERN_INITS)
        check_number("design.ridge_period", self.ridge_period, 2, integer=True)
        check_choice("design.ridge_along", self.ridge_along, RIDGE_ALONG)
        check_number("design.ridge_width", self.ridge_width, 1, self.ridge_period - 1, integer=True)
        ridge_direction(self.ridge_azimuth_deg)
        if self.init in PATTERN_INITS and "subdivide" in techniques:
            raise InputError("design.init", f"{self.init!r} starts at full resolution: drop subdivide from "
                                            f"design.config ({self.config!r})")
        check_choice("design.loss", self.loss, tuple(LOSSES))
        check_number("design.seed", self.seed, 0, integer=True)
        check_number("design.checkpoint_every", self.checkpoint_every, 1, integer=True)
        if self.optimizer.techniques:
            raise InputError("design.optimizer.techniques", "set them with design.config")
        self.printer_profile()

    def settings(self, steps: int | None = None) -> OptimizerSettings:
        """The optimiser's settings with the techniques of ``config`` (and ``steps`` instead of the
        scene's, when given: checked with the techniques, which may need more steps)."""
        try:
            return replace(self.optimizer, techniques=parse_config(self.config),
                           steps=self.optimizer.steps if steps is None else steps)
        except InputError as err:  # a setting that does not fit the techniques of `config`
            raise err.within("design.optimizer") from None

    def printer_profile(self) -> Printer | None:
        """The printer of gamut mode, loaded, or None; errors name ``design.printer``."""
        if self.printer is None:
            return None
        if not (isinstance(self.printer, str) and (self.printer in shipped_printers() or self.printer.endswith(".toml"))):
            raise InputError("design.printer", f"expected a shipped printer ({', '.join(shipped_printers())}) "
                                               f"or the path of a profile .toml, got {self.printer!r}")
        try:
            return load_printer(self.printer)
        except InputError as err:
            raise InputError("design.printer", str(err)) from None


AREA_LIGHT = {"azimuth_deg": -60.0, "elevation_deg": 60.0, "distance_mm": 200.0, "size_mm": 100.0,
              "ambient": 0.1}  # an area light's keys, and their values when left out


@dataclass(frozen=True, kw_only=True)
class LightingSpec:
    """How the physically based renderer lights the print.

    ``environment``: a uniform environment of ``radiance`` (linear RGB; white is D65 white in
    Mitsuba's RGB variants) from every direction. ``area``: a square emitter of side ``size_mm``
    facing the grid's centre from ``azimuth_deg``/``elevation_deg`` (the conventions of the views)
    at ``distance_mm``, emitting ``radiance``, plus a uniform environment of ``ambient`` times
    ``radiance`` (defaults in :data:`AREA_LIGHT`; with an environment those keys do not apply).
    Renders are divided by a white reference under the same light, so only the light's shape
    matters, not its scale.
    """

    kind: str = "environment"
    radiance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    azimuth_deg: float | None = None
    elevation_deg: float | None = None
    distance_mm: float | None = None
    size_mm: float | None = None
    ambient: float | None = None

    def __post_init__(self) -> None:
        check_choice("lighting.kind", self.kind, LIGHTS)
        radiance = check_array("lighting.radiance", self.radiance, ndim=1, lo=0.0, hi=MAX_RADIANCE, shape={0: 3})
        if radiance.min() < MIN_RADIANCE:  # the white reference would be black in that channel: nothing to divide by
            raise InputError("lighting.radiance", f"each channel must lie in [{MIN_RADIANCE:g}, {MAX_RADIANCE:g}] "
                                                  f"(renders are divided by the white reference's), got "
                                                  f"{[float(v) for v in radiance]}")
        if self.kind == "environment":
            for name in AREA_LIGHT:
                if getattr(self, name) is not None:
                    raise InputError(f"lighting.{name}", 'applies only to kind = "area", not to the environment')
            return
        check_number("lighting.azimuth_deg", self.area("azimuth_deg"), -360.0, 360.0)
        check_number("lighting.elevation_deg", self.area("elevation_deg"), MIN_ELEVATION_DEG, 90.0)
        check_number("lighting.distance_mm", self.area("distance_mm"), 0.0, MAX_DISTANCE_MM, lo_open=True)
        check_number("lighting.size_mm", self.area("size_mm"), MIN_LIGHT_MM, MAX_DISTANCE_MM)
        check_number("lighting.ambient", self.area("ambient"), 0.0, MAX_RADIANCE)

    def area(self, name: str) -> float:
        """The area light's setting ``name`` (a key of :data:`AREA_LIGHT`): as given, else its default."""
        value = getattr(self, name)
        return AREA_LIGHT[name] if value is None else value

    def frame(self, grid_size_mm: tuple[float, float]) -> Frame:
        """The area light's frame: facing the centre of a grid ``grid_size_mm`` across (its
        ``target``) from ``azimuth_deg``/``elevation_deg``, as a view would."""
        return frame(View(azimuth_deg=self.area("azimuth_deg"), elevation_deg=self.area("elevation_deg"),
                          extent_mm=1.0), grid_size_mm)


@dataclass(frozen=True, kw_only=True)
class CheckSpec:
    """The pre-print fidelity check: the material tier, samples per pixel, the renderer's seed, the
    pass thresholds on the target-vs-render CIEDE2000 of every view (mean and 95th percentile over
    the object's pixels), and ``max_noise``: 0 to render every view with ``spp`` samples, else the
    largest mean ``render_noise`` (CIEDE2000 between the renders of alternate passes) a view may
    keep, each view rendered again with more samples until its noise is at most that, up to
    :data:`MAX_CHECK_SPP`."""

    tier: str = "surface"
    spp: int = 64
    seed: int = 0
    max_mean_delta_e: float = 3.0
    max_p95_delta_e: float = 6.0
    max_noise: float = 0.0

    def __post_init__(self) -> None:
        check_choice("check.tier", self.tier, TIERS)
        check_number("check.spp", self.spp, 1, MAX_CHECK_SPP, integer=True)
        check_number("check.seed", self.seed, 0, SEED_MAX, integer=True)
        check_number("check.max_mean_delta_e", self.max_mean_delta_e, 0.0, lo_open=True)
        check_number("check.max_p95_delta_e", self.max_p95_delta_e, 0.0, lo_open=True)
        check_number("check.max_noise", self.max_noise, 0.0)


@dataclass(frozen=True, kw_only=True)
class FinetuneSpec:
    """Fine-tuning in the physically based model (``vdinv finetune``): Adam for ``iterations``,
    colours alone for the first ``color_iterations``, then heights and colours; ``spp`` samples per
    pixel per render (a fresh seed each iteration); step sizes ``lr_height_mm`` (mm) and
    ``lr_color`` (palette-mix logits); the loss by name (:data:`vdinv.losses.LOSSES`); where the
    height gradient comes from (``analytic``, the default: the rendered images' loss gradients
    through the analytic ``box`` model's visibility Jacobian; ``projective``: Mitsuba's
    ``direct_projective``, which misses the colour change at an edge between two visible faces and
    so is right only where a moving edge's faces share a colour); the
    grid-Laplacian preconditioner ``(I + laplacian L)`` of the height gradient (0: none); a
    checkpoint every ``checkpoint_every`` iterations and CIEDE2000 logged every ``log_every``."""

    iterations: int = 100
    color_iterations: int = 40
    spp: int = 4
    lr_height_mm: float = 0.01
    lr_color: float = 0.1
    loss: str = "mse"
    height_gradient: str = "analytic"
    laplacian: float = 0.0
    seed: int = 0
    checkpoint_every: int = 10
    log_every: int = 5

    def __post_init__(self) -> None:
        check_number("finetune.iterations", self.iterations, 1, 100_000, integer=True)
        check_number("finetune.color_iterations", self.color_iterations, 0, self.iterations, integer=True)
        check_number("finetune.spp", self.spp, 1, 4096, integer=True)
        check_number("finetune.lr_height_mm", self.lr_height_mm, 0.0)
        check_number("finetune.lr_color", self.lr_color, 0.0)
        check_choice("finetune.loss", self.loss, tuple(LOSSES))
        check_choice("finetune.height_gradient", self.height_gradient, HEIGHT_GRADIENTS)
        check_number("finetune.laplacian", self.laplacian, 0.0)
        check_number("finetune.seed", self.seed, 0, SEED_MAX, integer=True)
        check_number("finetune.checkpoint_every", self.checkpoint_every, 1, integer=True)
        check_number("finetune.log_every", self.log_every, 1, integer=True)


@dataclass(frozen=True, kw_only=True)
class Scene:
    name: str
    description: str = ""
    grid: GridSpec
    render: RenderSpec = field(default_factory=RenderSpec)
    design: DesignSpec = field(default_factory=DesignSpec)
    lighting: LightingSpec = field(default_factory=LightingSpec)
    check: CheckSpec = field(default_factory=CheckSpec)
    finetune: FinetuneSpec = field(default_factory=FinetuneSpec)
    views: tuple[ViewSpec, ...]
    base_dir: str = field(default=".", metadata={INTERNAL: True})  # the scene file's folder
    source: str = field(default="", metadata={INTERNAL: True})  # the scene file, which later errors name

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not SCENE_NAME.fullmatch(self.name):
            raise InputError("name", f"{self.name!r}: 1 to 100 letters, digits, '.', '_' or '-', starting with a letter or "
                                     "digit, is required (run folders are named after it)")
        if not self.views:
            raise InputError("views", "at least one [[views]] table is required")
        check_number("design.ridge_view", self.design.ridge_view, 0, len(self.views) - 1, integer=True)
        lines = self.ridge_lines()
        if self.design.init == "ridges":  # a ridge period wider than the grid, named with the scene's file
            try:
                ridges((self.grid.ny, self.grid.nx), self.grid.max_height_mm, self.design.ridge_period,
                       self.design.ridge_along, self.design.ridge_width, lines=lines, pitch_mm=self.grid.pitch_mm)
            except InputError as err:
                raise err.within("design") from None
        pixels = sum(v.camera().width * v.camera().height for v in self.views)
        if pixels > MAX_PIXELS:
            raise InputError("views", f"{pixels} pixels in all; at most {MAX_PIXELS}: lower the resolutions")
        traced = sum(c.width * c.height * math.prod(box_sampling(c, n)[:2]) for c in (v.camera() for v in self.views)
                     for n in (self.render.lateral_samples, MASK_SAMPLES))  # the box step's and the masks' rays
        if traced > MAX_RAYS:
            raise InputError("render.lateral_samples", f"{self.render.lateral_samples} gives the views' pixels "
                                                       f"{traced} rays in all (the box step's and the coverage "
                                                       f"masks'); at most {MAX_RAYS} (the analytic renderer keeps "
                                                       "about 64 bytes per ray): lower it or the resolutions")
        for i, v in enumerate(self.views):
            self._check_eye(i, v.camera())
        light_rays = len(FACES) * self.grid.nx * self.grid.ny * self.render.shading_samples
        if self.render.shading == "sky" and light_rays > MAX_RAYS:
            raise InputError("render.shading_samples", f"{self.render.shading_samples} gives the light {light_rays} "
                                                       f"rays (5 faces per bar); at most {MAX_RAYS}: lower it")
        if self.render.shading == "sky" and self.lighting.kind != "environment":
            raise InputError("render.shading", '"sky" lights the faces as the uniform environment does, and this '
                                               f'scene\'s lighting.kind is "{self.lighting.kind}": use "none", or '
                                               'lighting.kind = "environment"')
        if self.lighting.kind == "area":
            distance = self.lighting.area("distance_mm")
            self._check_outside("lighting.distance_mm", distance, "the light",
                                self.lighting.frame(self.size_mm).back(distance))
        tune = self.finetune
        if tune.height_gradient == "projective" and tune.color_iterations < tune.iterations and \
                not any(v.projection == "perspective" for v in self.views):
            raise InputError("finetune.height_gradient", "'projective' moves heights through the perspective views, "
                                                         "and this scene has none: use 'analytic'")
        if tune.height_gradient == "projective" and tune.color_iterations < tune.iterations and \
                any(self.render.background):
            # Mitsuba's projective sampling gives the coverage (alpha) no gradient, so a bar's silhouette
            # moving over a coloured background goes unseen (an isolated bar: 0.066 against 0.0126 by
            # central differences; the analytic Jacobian, 0.0123)
            raise InputError("finetune.height_gradient", "'projective' gives no gradient where a silhouette moves "
                                                         "over the background, so it needs render.background = "
                                                         "[0, 0, 0]: use 'analytic' (the default)")

    def _check_eye(self, i: int, view: View) -> None:
        """A perspective eye inside the print sees nothing, and one below the plate's top (``z < 0``,
        only a lowered ``target_mm`` puts it there) would see the plate from beneath, which the
        analytic model does not draw."""
        if view.projection == "perspective":
            eye = frame(view, self.size_mm).back(view.distance_mm)
            self._check_outside(f"views[{i}].distance_mm", view.distance_mm, "the eye", eye)
            if eye[2] < 0.0:
                lowest = -view.distance_mm * math.sin(math.radians(view.elevation_deg))
                raise InputError(f"views[{i}].target_mm", f"z = {view.target_mm[2]:g} puts the eye below the "
                                                          f"plate's top, at z = {eye[2]:.3g} mm; the eye must look "
                                                          f"from z >= 0: raise z to at least {lowest:.3g}")

    def _check_outside(self, field: str, distance_mm: float, what: str, point: np.ndarray) -> None:
        """``point`` (mm), placed ``distance_mm`` away by ``field``, must lie outside the print's box
        (the grid, up to ``grid.max_height_mm``)."""
        (w, d), top = self.size_mm, self.grid.max_height_mm
        if 0.0 <= point[0] <= w and 0.0 <= point[1] <= d and point[2] <= top:
            raise InputError(field, f"{distance_mm:g} puts {what} inside the print, at ({point[0]:.3g}, "
                                    f"{point[1]:.3g}, {point[2]:.3g}) mm; move it out")

    @property
    def size_mm(self) -> tuple[float, float]:
        return (self.grid.nx * self.grid.pitch_mm, self.grid.ny * self.grid.pitch_mm)

    @property
    def color_tail(self) -> tuple[int, ...]:
        """Trailing shape of the colour array: (3,) per bar, (5, 3) per face."""
        return (5, 3) if self.grid.colors == "faces" else (3,)

    def identity(self) -> dict:
        """What a run's key hashes of the scene: its settings, wherever its file is (``base_dir``
        left out), the bytes of every target image it reads (by SHA-256; a missing image as
        ``None``) and the contents of the gamut mode's printer profile, so that a file edited in
        place makes a new scene. What changes no result is left out too: the ``description`` and
        how often the design and fine-tuning save checkpoints (a resume ends as an uninterrupted
        run does), so that editing them keeps a run's checkpoints and finished stages."""
        images = {}
        for v in self.views:
            if v.target.image is not None:
                path = Path(self.base_dir) / v.target.image
                images[v.target.image] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
        printer = self.design.printer_profile()
        results = replace(self, base_dir=".", source="", description="",
                          design=replace(self.design, checkpoint_every=1),
                          finetune=replace(self.finetune, checkpoint_every=1))
        return {"scene": to_mapping(results), "images": images,
                "design_printer": None if printer is None else to_mapping(printer)}

    def targets(self) -> tuple[np.ndarray, ...]:
        """Linear-RGB target images, one (height, width, 3) per view."""
        out = []
        for i, v in enumerate(self.views):
            try:
                out.append(target_image(v.target, v.camera().width, v.camera().height, Path(self.base_dir),
                                        background=self.render.background))
            except InputError as err:
                raise self.named(err.within(f"views[{i}]")) from None
        return tuple(out)

    def named(self, err: InputError) -> InputError:
        """``err``, about this scene's keys but found after loading (a target image, a view that sees
        nothing of the grid), with the scene's file prefixed where it came from one."""
        prefix = f"{self.source}:"
        return err.within(prefix) if self.source and not err.field.startswith(prefix) else err

    def problem(self, printer: Printer | None = None) -> HeightfieldProblem:
        """The design problem; with ``render.shading = "sky"`` lit with ``printer``'s bleed (None:
        the scene's printer, :meth:`printer`)."""
        return HeightfieldProblem(tuple(v.camera() for v in self.views), self.targets(), self.size_mm,
                                  self.grid.max_height_mm, self.render.canvas(self.grid.pitch_mm),
                                  lateral_samples=self.render.lateral_samples, loss_name=self.design.loss,
                                  view_weights=self.view_weights(), shading=self.sky_shading(printer),
                                  jitter=self.design.jitter)

    def sky_shading(self, printer: Printer | None = None) -> SkyShading | None:
        """How the analytic model lights the faces with ``render.shading = "sky"`` (None: each face
        shows its albedo), with the lateral bleed and the surface's gloss of ``printer`` (None: the
        scene's printer, :meth:`printer`)."""
        if self.render.shading == "none":
            return None
        printer = printer or load_printer(self.printer())
        return SkyShading(samples=self.render.shading_samples, bleed_mm=printer.lateral_bleed_mm,
                          roughness_alpha=printer.surface.roughness, ior=printer.surface.ior)

    def ridge_lines(self) -> RidgeLines | None:
        """The lines the ridge start follows (``design.ridge_along = "view"`` or ``"azimuth"``), else None."""
        if self.design.ridge_along == "azimuth":
            return ridge_direction(self.design.ridge_azimuth_deg)
        if self.design.ridge_along != "view":
            return None
        return ridge_lines(self.views[self.design.ridge_view].camera(), self.size_mm)

    def printer(self) -> str:
        """The printer profile (a shipped name or a .toml path) this scene prints on when a command
        names none: ``design.printer``, the palette gamut mode designs in, else the default."""
        return self.design.printer or DEFAULT_PRINTER

    def view_weights(self) -> tuple[float, ...]:
        """Each view's weight in the losses (``[[views]] weight``)."""
        return tuple(v.weight for v in self.views)


PACKAGED_SCENES = "data"  # the vdinv package's folder of the scenes it ships (the default scene)


def packaged_scene(name: str) -> Path | None:
    """This install's path of the scene file ``name`` that the vdinv package ships, None when it
    ships none of that name."""
    from importlib.resources import as_file, files

    with as_file(files("vdinv") / PACKAGED_SCENES / name) as path:
        return Path(path) if Path(path).is_file() else None


def is_packaged_scene(path: Path) -> bool:
    """Whether ``path`` is a scene file shipped inside the vdinv package (``vdinv/data/*.toml``),
    which every install has at a path of its own."""
    return path.parent.name == PACKAGED_SCENES and path.parent.parent.name == "vdinv" and path.suffix == ".toml"


def profile_path(printer: object, folder: Path) -> object:
    """A ``design.printer`` value as a scene file in ``folder`` means it: a relative profile path
    (``.toml``) taken from that folder; an absolute one, a shipped name or anything else as it is."""
    if isinstance(printer, str) and printer.endswith(".toml") and not Path(printer).is_absolute():
        return str(folder / printer)
    return printer


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; its relative paths (target images, ``design.printer``) are
    taken from the file's folder."""
    data = read_toml(path)
    folder = Path(path).resolve().parent
    design = data.get("design")
    if isinstance(design, dict) and "printer" in design:
        design["printer"] = profile_path(design["printer"], folder)
    try:  # the error names the file: check and finetune take a design file too
        given = [f.name for f in fields(Scene) if f.metadata.get(INTERNAL) and f.name in data]
        if given:
            raise InputError(given[0], "is set from the scene file and its folder; leave it out")
        scene = from_mapping(Scene, data)
    except InputError as err:
        raise err.within(f"{path}:") from None
    return replace(scene, base_dir=str(folder), source=str(path))
