"""The seed's 2D ablation (its Figure 5): 5 target pairs x 2 initial configurations x 7 configurations.

The seed leaves the setup open; vdinv's choice is :class:`AblationSetup` (shipped as
``scenes/ablation-2d.toml``):

- 128 strips of 0.125 mm (a 16 mm row), heights in [0, 4] mm, one linear-RGB colour per strip (the
  seed's model, with RGB for its scalar colour), black base plate and background.
- Two orthographic cameras, left and right, both at 45 degrees elevation, 512 rays each, covering
  the whole row (:meth:`vdinv.strips.Camera2D.covering`): rays that pass over the design see the
  background and count in the loss like any other.
- Targets per camera (linear RGB): ``black`` (0, 0, 0), ``green`` (0, 1, 0), ``red`` (1, 0, 0);
  ``random``: 8 bands of equal ray count, each an independent uniform random RGB colour (seeded per
  row and camera); ``stripes``: 8 bands alternating white (1, 1, 1) and black.
- Adam, 4000 steps (lr 0.1 mm and 0.02 per step, cosine decay), training with the exact pixel-average (``box``) step, or the annealed logistic
  step under ``smooth``; initial configurations ``uniform`` (all heights 2 mm, grey 0.5) and
  ``random`` (uniform heights and colours). ``subdivide`` starts from 8 strips (4 splits).
- Reported ``loss``: the MSE over both cameras' rays of the final design projected onto the bounds
  (the printable design) with the hard step at ray centres (the seed's "ray colours").
"""

from __future__ import annotations

import json
import time
import zipfile
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import BrokenExecutor, Executor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vdinv import __version__
from vdinv.config import digest, from_mapping, read_toml, source_digest, to_mapping
from vdinv.design2d import StripProblem
from vdinv.designs import MAX_HEIGHT_MM, MAX_PITCH_MM
from vdinv.errors import InputError, check_array, check_number
from vdinv.io import read_npz, write_npz
from vdinv.optimize import INITS, OptimizerSettings, coarse_shape, initial_design, optimize, parse_config, project
from vdinv.steps import Step
from vdinv.strips import Camera2D, StripScene
from vdinv.sweep import stop_workers

TARGETS = ("black", "green", "red", "random", "stripes")
ROWS = (("black", "green"), ("black", "random"), ("red", "random"), ("red", "stripes"), ("random", "stripes"))
CONFIGS = ("plain", "barrier", "clamp", "subdivide+barrier", "subdivide+clamp", "subdivide+barrier+perturb",
           "subdivide+barrier+perturb+smooth")
SOLID = {"black": (0.0, 0.0, 0.0), "green": (0.0, 1.0, 0.0), "red": (1.0, 0.0, 0.0)}
MAX_STRIPS = 4096  # as many as a 3D grid's bars along one axis
MAX_RAYS = 65_536  # rays per camera
MAX_RAY_STRIPS = 2**24  # rays times strips: the strip model's arrays of every ray's breakpoints (3 GiB at the cap)

# The seed's Figure 5 as read in shared/design/seed-ablation.md: per row, 7 uniform-init then
# 7 random-init values in CONFIGS order; None where the source lost the cell.
SEED_TABLE = {
    ("black", "green"): (0, 0.1784, 0.245, 0.0171, 0.0007, 0.04187, 0.0001,
                         0.0002, 0.2289, 0.2638, 0.0052, 0.0039, 0.0112, 0),
    ("black", "random"): (0.1456, 0.1498, None, None, None, 0.08215, 0.1633,
                          0.1642, 0.1485, 0.164, None, 0.1541, 0.0925, 0.1644),
    ("red", "random"): (0.08468, 0.1153, 0.1185, 0.04419, 0.06842, 0.05405, 0.05558,
                        0.08823, 0.1154, 0.1382, 0.0503, 0.0554, 0.05122, 0.05416),
    ("red", "stripes"): (0.1923, 0.135, 0.3355, 0.01196, 0.1733, 0.02923, 0.1774,
                         0.171, 0.135, 0.3355, 0.0892, 0.1722, 0.03695, 0.1228),
    ("random", "stripes"): (0.1588, 0.1697, 0.2776, 0.05448, 0.2387, 0.08739, 0.2269,
                            0.1938, 0.1696, 0.251, 0.06604, 0.1942, 0.05681, 0.225),
}


def seed_loss(row: tuple[str, str], init: str, config: str) -> float | None:
    """The seed's number for one cell (None where the source lost it)."""
    return SEED_TABLE[row][INITS.index(init) * len(CONFIGS) + CONFIGS.index(config)]


@dataclass(frozen=True, kw_only=True)
class AblationSetup:
    """What the seed leaves open. Lengths in mm, angles in degrees, colours linear RGB."""

    strips: int = 128
    total_width_mm: float = 16.0
    max_height_mm: float = 4.0
    elevation_left_deg: float = 45.0
    elevation_right_deg: float = 45.0
    rays: int = 512
    bands: int = 8
    stripe_colors: tuple[tuple[float, float, float], ...] = ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    target_seed: int = 2022
    seed: int = 0
    optimizer: OptimizerSettings = field(default_factory=lambda: OptimizerSettings(
        steps=4000, lr_height_mm=0.1, subdivide_levels=4))

    def __post_init__(self) -> None:
        check_number("strips", self.strips, 1, MAX_STRIPS, integer=True)
        check_number("total_width_mm", self.total_width_mm, 0.0, self.strips * MAX_PITCH_MM, lo_open=True)
        check_number("max_height_mm", self.max_height_mm, 0.0, MAX_HEIGHT_MM, lo_open=True)
        check_number("elevation_left_deg", self.elevation_left_deg, 0.0, 90.0, lo_open=True, hi_open=True)
        check_number("elevation_right_deg", self.elevation_right_deg, 0.0, 90.0, lo_open=True, hi_open=True)
        check_number("rays", self.rays, 1, MAX_RAYS, integer=True)
        if self.rays * self.strips > MAX_RAY_STRIPS:
            raise InputError("rays", f"{self.rays} rays over {self.strips} strips cross {self.rays * self.strips} "
                                     f"strips in all; at most {MAX_RAY_STRIPS} (fewer rays or strips)")
        check_number("bands", self.bands, 1, self.rays, integer=True)
        check_array("stripe_colors", self.stripe_colors, ndim=2, lo=0.0, hi=1.0, shape={1: 3})
        check_number("target_seed", self.target_seed, 0, integer=True)
        check_number("seed", self.seed, 0, integer=True)
        if self.optimizer.techniques:
            raise InputError("optimizer.techniques", "set by the grid's configurations; leave it out")
        try:  # the subdivide configurations must be able to halve the strips subdivide_levels times
            coarse_shape((self.strips,), replace(self.optimizer, techniques=("subdivide",)))
        except InputError as err:
            raise err.within("optimizer") from None

    def quick(self) -> "AblationSetup":
        """A small version for tests: 16 strips, 64 rays, 60 steps, 2 levels of subdivision."""
        return replace(self, strips=16, rays=64,
                       optimizer=replace(self.optimizer, steps=60, subdivide_levels=2, perturb_every=10))

    def scene(self) -> StripScene:
        cams = tuple(Camera2D.covering(side, el, self.rays, total_width_mm=self.total_width_mm,
                                       max_height_mm=self.max_height_mm)
                     for side, el in (("left", self.elevation_left_deg), ("right", self.elevation_right_deg)))
        return StripScene(cameras=cams, total_width_mm=self.total_width_mm, max_height_mm=self.max_height_mm)


def target_rays(name: str, setup: AblationSetup, rng: np.random.Generator) -> np.ndarray:
    """Desired colours (rays, 3), linear RGB, of one camera, rays by ascending label."""
    bands = np.arange(setup.rays) * setup.bands // setup.rays
    if name in SOLID:
        return np.tile(SOLID[name], (setup.rays, 1))
    if name == "random":
        return rng.uniform(0.0, 1.0, (setup.bands, 3))[bands]
    if name == "stripes":
        palette = np.asarray(setup.stripe_colors, dtype=np.float64)
        return palette[bands % palette.shape[0]]
    raise InputError("target", f"unknown target {name!r}; valid: {', '.join(TARGETS)}")


def row_problem(row: tuple[str, str], setup: AblationSetup) -> StripProblem:
    """The optimisation problem of one row (target pair)."""
    rng = np.random.default_rng([setup.target_seed, ROWS.index(row)])
    return StripProblem(setup.scene(), tuple(target_rays(name, setup, rng) for name in row))


def top_conflict_bound(row: tuple[str, str], setup: AblationSetup) -> float | None:
    """A lower bound on the hard-step loss when both targets are solid colours.

    Every strip of maximal height has its top seen by both cameras over a ray-label interval of
    length ``s w`` at least (``s = tan(elevation)``, ``w`` the strip width), so by at least
    ``a = floor(s w / dy)`` rays of each camera (ray spacing ``dy``). With one colour per strip,
    ``a_L |c - t_L|^2 + a_R |c - t_R|^2 >= a_L a_R / (a_L + a_R) |t_L - t_R|^2`` whatever ``c``.
    """
    if row[0] not in SOLID or row[1] not in SOLID:
        return None
    scene = setup.scene()
    w = setup.total_width_mm / setup.strips
    counts = [np.floor(cam.slope * w / (cam.rays.edges[1] - cam.rays.edges[0]) + 1e-9) for cam in scene.cameras]
    a, b = counts
    if a + b == 0:
        return 0.0
    gap = np.subtract(SOLID[row[0]], SOLID[row[1]])
    total = sum(cam.rays.count for cam in scene.cameras) * 3
    return float(a * b / (a + b) * np.dot(gap, gap) / total)


@dataclass(frozen=True)
class Cell:
    """One job of the grid."""

    row: tuple[str, str]
    init: str
    config: str


@dataclass(frozen=True)
class CellResult:
    """A finished cell: its JSON record and the final (projected) design."""

    record: dict
    heights: np.ndarray
    colors: np.ndarray


def cells() -> Iterator[Cell]:
    for row in ROWS:
        for init in INITS:
            for config in CONFIGS:
                yield Cell(row, init, config)


def run_cell(cell: Cell, setup: AblationSetup) -> CellResult:
    """Optimise one cell; deterministic given the setup's seeds."""
    problem = row_problem(cell.row, setup)
    settings = replace(setup.optimizer, techniques=parse_config(cell.config))
    r, i, c = ROWS.index(cell.row), INITS.index(cell.init), CONFIGS.index(cell.config)
    start_rng = np.random.default_rng([setup.seed, r, i])
    h0, c0 = initial_design(cell.init, coarse_shape((setup.strips,), settings), (3,), setup.max_height_mm, start_rng)
    began = time.perf_counter()
    result = optimize(problem, h0, c0, settings, rng=np.random.default_rng([setup.seed, r, i, c]))
    seconds = time.perf_counter() - began
    heights, colors = project(result.heights, result.colors, setup.max_height_mm)
    record = {
        "left": cell.row[0], "right": cell.row[1], "init": cell.init, "config": cell.config,
        "loss": problem.loss(heights, colors, Step(name="hard")),
        "steps": settings.steps,
        "seconds": seconds,
        "loss_box": problem.loss(heights, colors, Step(name="box")),
        "loss_unprojected": problem.loss(result.heights, result.colors, Step(name="hard")),
        "train_loss": float(result.loss_history[-1]),
        "height_range_mm": [float(result.heights.min()), float(result.heights.max())],
        "accepted_perturbations": result.accepted_perturbations,
        "seed_loss": seed_loss(cell.row, cell.init, cell.config),
    }
    return CellResult(record, heights, colors)


def cell_key(cell: Cell, setup: AblationSetup) -> str:
    """A hash of everything that determines a cell's result."""
    return digest(setup, cell.row, cell.init, cell.config, __version__, source_digest())


def run_cell_cached(cell: Cell, setup: AblationSetup, cache: Path | None) -> CellResult:
    """:func:`run_cell`, reusing a finished result in ``cache`` whose key matches."""
    if cache is None:
        return run_cell(cell, setup)
    path = cache / f"{cell.row[0]}-{cell.row[1]}_{cell.init}_{cell.config}_{cell_key(cell, setup)}.npz"
    if path.is_file():
        try:
            data = read_npz(path)
            return CellResult(json.loads(str(data["record"])), data["heights"], data["colors"])
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # a damaged cache entry (the file is replaced atomically): run the cell again
    result = run_cell(cell, setup)
    write_npz(path, record=json.dumps(result.record), heights=result.heights, colors=result.colors)
    return result


def _run(args: tuple[Cell, AblationSetup, Path | None]) -> CellResult:
    return run_cell_cached(*args)


def load_setup(path: str | Path) -> AblationSetup:
    """A setup file: its keys over the built-in setup, its ``[optimizer]`` table over the built-in
    optimiser (4000 steps, ...), not over :class:`OptimizerSettings`' own defaults; errors name the file."""
    data = read_toml(path)
    if isinstance(data.get("optimizer"), dict):
        data["optimizer"] = {**to_mapping(AblationSetup().optimizer), **data["optimizer"]}
    try:
        return from_mapping(AblationSetup, data)
    except InputError as err:
        raise err.within(f"{path}:") from None


def run_grid(setup: AblationSetup, *, cache: Path | None = None,
             new_executor: Callable[[], Executor] | None = None, restarts: int = 0,
             progress: Callable[[Iterable], Iterable] = lambda it: it) -> list[CellResult]:
    """Every cell of the grid, in :func:`cells` order; executors from ``new_executor`` run them
    (default: serially here).

    With ``cache``, each finished cell is saved there atomically and reused on the next run, so an
    interrupted grid resumes where it stopped; a pool that breaks (a worker process died) is
    replaced by a fresh one, which takes up the cells not yet cached, at most ``restarts`` times
    (then :class:`concurrent.futures.BrokenExecutor` is raised).
    """
    jobs = [(cell, setup, cache) for cell in cells()]
    if new_executor is None:
        return list(progress(map(_run, jobs)))
    for attempt in range(restarts + 1):
        try:
            with new_executor() as pool:
                try:
                    return list(progress(pool.map(_run, jobs)))
                except KeyboardInterrupt:  # not the pool's own exit, which waits for every cell queued
                    stop_workers(pool)
                    raise
        except BrokenExecutor:
            if cache is None or attempt == restarts:
                raise
