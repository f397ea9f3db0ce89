"""Stage: design a heightfield for a scene with the analytic model, resumable from checkpoints.

Writes ``DIR/design.npz`` and, through :mod:`vdinv.predict_stage`, the predicted views and
``DIR/metrics.json``. While running it keeps ``DIR/checkpoint.npz`` (written atomically every
``design.checkpoint_every`` steps); ``resume=True`` continues from it and ends exactly where an
uninterrupted run would.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv import __version__
from vdinv.config import digest, source_digest, to_mapping
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.io import atomic_write, write_json
from vdinv.optimize import (Checkpoint, OptimizerSettings, coarse_shape, initial_design, optimize, project,
                            split_axes)
from vdinv.predict_stage import predict
from vdinv.scenes import Scene


def run_key(scene: Scene, settings: OptimizerSettings) -> str:
    """A hash of everything that determines the design run."""
    return digest(replace(scene, base_dir="."), settings, __version__, source_digest())


def _save_checkpoint(path: Path, ckpt: Checkpoint, key: str) -> None:
    meta = json.dumps({"key": key, "step": ckpt.step, "accepted": ckpt.accepted, "rng": ckpt.rng_state})
    atomic_write(path, lambda p: np.savez(p, meta=meta, history=ckpt.history, **ckpt.arrays))


def _load_checkpoint(path: Path, key: str) -> Checkpoint | None:
    if not path.is_file():
        return None
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        if meta["key"] != key:
            raise InputError("--resume", f"{path} belongs to another scene or settings; remove it or drop --resume")
        arrays = {k: data[k] for k in data.files if k not in ("meta", "history")}
        return Checkpoint(meta["step"], arrays, data["history"], meta["accepted"], meta["rng"])


def design(scene: Scene, out: Path, *, resume: bool = False, steps: int | None = None,
           progress: bool = True) -> tuple[Design, dict]:
    """Optimise the scene's design, save it, predict and score it; returns the design and metrics."""
    from tqdm import tqdm

    settings = scene.design.settings()
    if steps is not None:
        settings = replace(settings, steps=steps)
    problem = scene.problem()
    shape = (scene.grid.ny, scene.grid.nx)
    refine = split_axes(shape)
    h0, c0 = initial_design(scene.design.init, coarse_shape(shape, settings, refine), scene.color_tail,
                            scene.grid.max_height_mm, np.random.default_rng([scene.design.seed, 0]))
    key = run_key(scene, settings)
    ckpt_path = out / "checkpoint.npz"
    start = _load_checkpoint(ckpt_path, key) if resume else None
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "scene.json", to_mapping(scene))
    bar = tqdm(total=settings.steps, initial=start.step if start else 0, desc=f"design {scene.name}", unit="step",
               disable=not progress)
    result = optimize(problem, h0, c0, settings, rng=np.random.default_rng([scene.design.seed, 1]),
                      progress=lambda t, loss: (bar.update(1), bar.set_postfix(loss=f"{loss:.4g}", refresh=False)),
                      resume=start, checkpoint_every=scene.design.checkpoint_every,
                      on_checkpoint=lambda ckpt: _save_checkpoint(ckpt_path, ckpt, key), refine=refine)
    bar.close()
    heights, colors = project(result.heights, result.colors, scene.grid.max_height_mm)
    faces = colors if colors.ndim == 4 else None
    result_design = Design(heights, colors[:, :, 0] if faces is not None else colors, scene.grid.pitch_mm, faces)
    save(result_design, out / "design.npz")
    write_json(out / "history.json", {"loss": result.loss_history.tolist(),
                                      "accepted_perturbations": result.accepted_perturbations})
    metrics = predict(scene, result_design, out, problem=problem)
    ckpt_path.unlink(missing_ok=True)
    return result_design, metrics
