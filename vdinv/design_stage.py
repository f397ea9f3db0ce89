"""Stage: design a heightfield for a scene with the analytic model, resumable from checkpoints.

Writes ``DIR/design.npz`` and, through :mod:`vdinv.predict_stage`, the predicted views and
``DIR/metrics.json``. While running it keeps ``DIR/checkpoint.npz`` (written atomically every
``design.checkpoint_every`` steps); ``resume=True`` continues from it and ends exactly where an
uninterrupted run would.

With ``design.printer`` set it optimises in gamut mode (:class:`vdinv.colour_params.PaletteMix`):
the colours of ``design.npz`` (linear RGB) are convex mixes of that printer's palette, and
``DIR/palette_weights.npz`` holds the mixes: ``weights`` (ny, nx, k), or (ny, nx, 5, k) per face,
summing to one over the last axis; ``palette``, the k primaries' names; ``primaries`` (k, 3), their
linear RGB, so that ``weights @ primaries`` are the design's colours.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv import __version__
from vdinv.colour_params import RGB, PaletteMix, mix_weights
from vdinv.checkpoints import check_arrays, damaged, load_checkpoint, save_checkpoint
from vdinv.config import digest, source_digest, to_mapping
from vdinv.design3d import HeightfieldProblem
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.io import folder_lock, withdraw, write_json, write_npz
from vdinv.optimize import (Checkpoint, OptimizerSettings, coarse_shape, initial_design, make_schedule, optimize,
                            project, split_axes, split_cells)
from vdinv.predict_stage import check_framing, predict
from vdinv.printers import Printer
from vdinv.scenes import Scene
from vdinv.shading import SkyShading

CHECKPOINT = "checkpoint.npz"  # in the output folder


def run_key(scene: Scene, settings: OptimizerSettings, shading: SkyShading | None = None) -> str:
    """A hash of everything that determines the design run, the gamut mode's palette included (the
    profile's contents, not only its name) and the light of a lit model (its printer's bleed)."""
    printer = scene.design.printer_profile()
    palette = None if printer is None else dict(printer.palette)
    return digest(scene.identity(), settings, __version__, source_digest(), palette, shading)


def _save_weights(path: Path, weights: np.ndarray, printer: Printer) -> None:
    write_npz(path, weights=weights, palette=np.array(list(printer.palette)), primaries=printer.primaries)


def _save_checkpoint(path: Path, ckpt: Checkpoint, key: str) -> None:
    save_checkpoint(path, key, {"step": ckpt.step, "accepted": ckpt.accepted, "rng": ckpt.rng_state},
                    {"history": ckpt.history, **ckpt.arrays})


def _load_checkpoint(path: Path, key: str, begin: Start) -> Checkpoint | None:
    """The checkpoint at ``path``, checked against the run ``begin``: a step within its
    ``settings.steps``, a loss history of that many steps, and parameters and Adam moments of the
    shapes that its start (heights, colour variables) has after the schedule's subdivisions before
    that step; with ``clamp``, parameters that its projection leaves as they are (heights in
    ``[0, max_height_mm]``, colours in [0, 1])."""
    settings, refine = begin.settings, begin.refine
    loaded = load_checkpoint(path, key, meta_types={"step": int, "accepted": int, "rng": dict})
    if loaded is None:
        return None
    meta, arrays = loaded
    step = meta["step"]
    if not 0 < step < settings.steps:
        raise damaged(path, f"step: {step}, outside [1, {settings.steps - 1}]")
    splits = sum(1 for t in make_schedule(settings).splits if t < step)
    h, c = begin.heights, begin.colors
    for _ in range(splits):
        h, c = split_cells(h, refine), split_cells(c, refine)
    expected = {"h": h.shape, "mh": h.shape, "vh": h.shape, "c": c.shape, "mc": c.shape, "vc": c.shape,
                "history": (step,)}
    check_arrays(path, arrays, expected, {"h": (0.0, begin.problem.max_height_mm)} if settings.uses("clamp") else None)
    if settings.uses("clamp") and not np.array_equal(begin.color_model.project(arrays["c"]), arrays["c"]):
        raise damaged(path, "c: colours outside [0, 1], which a clamped run never leaves")
    generator = np.random.default_rng().bit_generator
    try:  # the generator's state as numpy wrote it: numpy takes it, and gives the same back
        generator.state = meta["rng"]
    except (TypeError, ValueError, KeyError, OverflowError) as err:
        raise damaged(path, f"rng: not a generator state ({err})") from None
    if generator.state != meta["rng"]:
        raise damaged(path, "rng: not a generator state (numpy changes it when it takes it)")
    state = {k: arrays[k] for k in expected if k != "history"}  # the optimiser's state, nothing else
    return Checkpoint(step, state, arrays["history"], meta["accepted"], meta["rng"])


@dataclass(frozen=True)
class Start:
    """What a design run of a scene starts from, every setting checked against the others: the
    optimiser's settings, the problem (cameras and linear-RGB targets), the gamut mode's printer
    (``None`` without one) and colour model, the axes coarse to fine halves, and the starting
    heights (mm) and colours (the colour model's parameters) on the coarsest grid."""

    settings: OptimizerSettings
    problem: HeightfieldProblem
    printer: Printer | None
    color_model: object
    refine: tuple[int, ...]
    heights: np.ndarray
    colors: np.ndarray


def prepare(scene: Scene, steps: int | None = None, *, framing: bool = True,
            printer: Printer | None = None) -> Start:
    """The :class:`Start` of ``scene`` (with ``steps`` instead of its own when given), or the
    :class:`InputError` its settings give, before anything is written: sweeps check every job with
    it. ``framing=False`` leaves out the check that every view sees the grid (it renders each view;
    a sweep does it once per grid and views). ``printer``: the one a lit model (``render.shading
    = "sky"``) takes its bleed from (None: the scene's, :meth:`vdinv.scenes.Scene.printer`). Errors
    about the scene's keys name its file; those about ``--steps`` name the flag."""
    try:
        return _start(scene, steps, framing, printer)
    except InputError as err:
        raise (err if err.field.startswith("--") else scene.named(err)) from None


def _start(scene: Scene, steps: int | None, framing: bool, printer: Printer | None) -> Start:
    """:func:`prepare`'s checks and start, its errors named by key."""
    if framing:
        check_framing(scene)
    try:
        settings = scene.design.settings(steps)
    except InputError as err:  # the command line's --steps stands for the scene's steps
        raise (err if steps is None else err.renamed("design.optimizer.steps", "--steps")) from None
    problem = scene.problem(printer)
    printer = scene.design.printer_profile()
    color_model = RGB if printer is None else PaletteMix(printer.primaries)
    shape = (scene.grid.ny, scene.grid.nx)
    refine = split_axes(shape)
    if settings.uses("subdivide") and len(refine) < len(shape):
        raise InputError("design.config", f"coarse to fine (subdivide, in {scene.design.config!r}) halves the square "
                                          f"bars along both axes, and a grid of {shape[1]} x {shape[0]} has a single "
                                          "row or column: leave subdivide out")
    start_shape = coarse_shape(shape, settings, refine, names=("grid.ny", "grid.nx"))  # halved subdivide_levels times
    try:  # the start's own checks (a ridge period wider than the grid) name the [design] key
        h0, c0 = initial_design(scene.design.init, start_shape, scene.color_tail,
                                scene.grid.max_height_mm, np.random.default_rng([scene.design.seed, 0]), color_model,
                                ridge_period=scene.design.ridge_period, ridge_along=scene.design.ridge_along,
                                ridge_width=scene.design.ridge_width, ridge_lines=scene.ridge_lines(),
                                pitch_mm=scene.grid.pitch_mm)
    except InputError as err:
        raise err.within("design") from None
    return Start(settings, problem, printer, color_model, refine, h0, c0)


def design(scene: Scene, out: Path, *, resume: bool = False, steps: int | None = None,
           progress: bool = True, printer: Printer | None = None) -> tuple[Design, dict]:
    """Optimise the scene's design, save it, predict and score it; returns the design and metrics.
    ``printer``: as in :func:`prepare`."""
    from tqdm import tqdm

    begin = prepare(scene, steps, printer=printer)
    settings, problem, printer, refine = begin.settings, begin.problem, begin.printer, begin.refine
    h0, c0 = begin.heights, begin.colors
    key = run_key(scene, settings, problem.shading)
    ckpt_path = out / CHECKPOINT
    start = _load_checkpoint(ckpt_path, key, begin) if resume else None
    with folder_lock(out, "vdinv design"):  # (it makes the folder) two designs at once would mix their files
        withdraw(out / "metrics.json", "design.npz", "history.json", "palette_weights.npz")  # an earlier run's design
        write_json(out / "scene.json", to_mapping(scene))
        with tqdm(total=settings.steps, initial=start.step if start else 0, desc=f"design {scene.name}",
                  unit="step", disable=not progress) as bar:
            result = optimize(problem, h0, c0, settings, rng=np.random.default_rng([scene.design.seed, 1]),
                              progress=lambda t, loss: (bar.update(1),
                                                        bar.set_postfix(loss=f"{loss:.4g}", refresh=False)),
                              resume=start, checkpoint_every=scene.design.checkpoint_every,
                              on_checkpoint=lambda ckpt: _save_checkpoint(ckpt_path, ckpt, key), refine=refine,
                              color_model=begin.color_model)
        heights, colors = project(result.heights, result.colors, scene.grid.max_height_mm)
        faces = colors if colors.ndim == 4 else None
        result_design = Design(heights, colors[:, :, 0] if faces is not None else colors, scene.grid.pitch_mm, faces)
        save(result_design, out / "design.npz")
        if printer is not None:  # (a former gamut-mode run's weights went with its design, above)
            _save_weights(out / "palette_weights.npz", mix_weights(result.color_vars), printer)
        write_json(out / "history.json", {"loss": result.loss_history.tolist(), "loss_name": scene.design.loss,
                                          "accepted_perturbations": result.accepted_perturbations})
        metrics = predict(scene, result_design, out, problem=problem)
        ckpt_path.unlink(missing_ok=True)
        return result_design, metrics
