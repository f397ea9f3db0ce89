"""Stage: fine-tune a design in the physically based model, resumable, with before/after checks.

``finetune(scene, design, printer, out)`` starts from the (analytic) design, keeps it printable
(heights within the scene's and the printer's limits and snapped to layers at the end, colours as
convex mixes of the palette: :class:`vdinv.colour_params.PaletteMix`) and runs Adam on the
gradients of :class:`vdinv.finetune.DifferentiableScene`: colours alone first, then heights and
colours (``[finetune]`` of the scene). It writes into ``DIR``:

- ``design.npz``: the refined design; ``mesh/design.3mf`` (and ``design-texture.3mf``) through
  the export stage;
- ``before/`` and ``after/``: the fidelity check (:mod:`vdinv.check_stage`) of the starting and the
  refined design, renders and CIEDE2000 maps included;
- ``finetune.json``: ``{"views": [{"index": i, "before": S, "after": S}], "overall": {"before": O,
  "after": O}, "seconds": t, ...}`` with ``S`` the target-vs-render statistics of ``check.json``,
  ``O`` their ``overall`` (the mean and worst of the views' means) and ``pass`` the verdict of ``after/``;
- ``history.json`` and ``convergence.png``: loss and mean CIEDE2000 (of the iteration's own
  low-spp renders, over the object's pixels) against iteration and against seconds.

``DIR/finetune_checkpoint.npz`` (atomic, every ``checkpoint_every`` iterations and after the last)
lets ``resume`` continue where an interrupted run stopped. It stays when the run completes, so that
``resume`` with more ``iterations`` extends a finished run: the iteration count is not part of the
run's key, only the schedule that the iterations already done followed (``color_iterations``).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv import __version__
from vdinv.checkpoints import damaged, load_checkpoint, save_checkpoint
from vdinv.colour_params import PaletteMix
from vdinv.colorimetry import delta_e_2000, overall
from vdinv.config import digest, source_digest
from vdinv.designs import Design, save
from vdinv.errors import InputError, check_array
from vdinv.gamut import gamut_map, nearest_weights
from vdinv.heightfield import face_colors
from vdinv.io import folder_lock, withdraw, write_json
from vdinv.materials import DIFFERENTIABLE_TIER
from vdinv.optimize import adam_direction
from vdinv.printability import printed_heights
from vdinv.printers import Printer
from vdinv.scenes import SEED_MAX, FinetuneSpec, Scene

CHECKPOINT = "finetune_checkpoint.npz"  # in the output folder
WEIGHT_FLOOR = 1e-3  # convex weights start at least this large, so no logit starts saturated


def initial_logits(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """Palette-mix logits (..., k) whose colours are close to ``colors`` (..., 3) mapped into the
    gamut: :func:`vdinv.gamut.nearest_weights`, floored at :data:`WEIGHT_FLOOR` and renormalised."""
    weights = np.maximum(nearest_weights(gamut_map(colors, primaries), primaries), WEIGHT_FLOOR)
    return np.log(weights / weights.sum(axis=-1, keepdims=True))


def laplacian_solver(shape: tuple[int, int], weight: float):
    """``g -> (I + weight L)^-1 g`` for heights ``shape`` (ny, nx), ``L`` the grid graph Laplacian
    (4-neighbour), factorised once; the identity for ``weight = 0``."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    if weight == 0:
        return lambda g: g
    ny, nx = shape

    def path(n):
        d = sp.diags([np.ones(n - 1)], [1], shape=(n, n))
        adj = d + d.T
        return sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj

    lap = sp.kron(sp.identity(ny), path(nx)) + sp.kron(path(ny), sp.identity(nx))
    lu = splu((sp.identity(ny * nx) + weight * lap).tocsc())
    return lambda g: lu.solve(g.ravel()).reshape(shape)


def analytic_height_grad(scene: Scene, printer: Printer, heights: np.ndarray, colors: np.ndarray,
                         image_grads: list[np.ndarray]) -> np.ndarray:
    """Height gradient (ny, nx) of a loss whose gradients w.r.t. the rendered images are
    ``image_grads``, through the analytic ``box`` model of the printed object (exact visibility,
    no Monte Carlo noise; with ``render.shading = "sky"`` the faces lit by the sky and glossy as
    the design stage shows them, the bleed over the faces' centres and the light held at
    ``heights``; other shading differences between the two models are ignored)."""
    from vdinv.check_stage import printed_canvas
    from vdinv.gloss import glossy_faces
    from vdinv.heightfield import render_views_grad
    from vdinv.shading import lit_faces
    from vdinv.steps import Step

    shading, pitch, canvas = scene.sky_shading(printer), scene.grid.pitch_mm, printed_canvas(scene, printer)
    faces = face_colors(colors) if shading is None else lit_faces(heights, pitch, shading, colors)
    grad = np.zeros(heights.shape)
    for v, image_grad in zip([v.camera() for v in scene.views], image_grads, strict=True):  # each view its own gloss
        shown = faces if shading is None else glossy_faces(heights, pitch, faces, v, shading)
        grad += render_views_grad(heights, shown, (v,), canvas, Step(name="box"), (image_grad,),
                                  lateral_samples=scene.render.lateral_samples)[0]
    return grad


def _key(scene: Scene, design: Design, printer: Printer, check_spp: int) -> str:
    """A hash of everything that determines each iteration: scene (but for how many iterations it
    runs, and when heights join, which :func:`_load` checks against the iterations done), printer,
    starting design, the checks' samples per pixel (their white levels normalise the fine-tuning's
    renders), code."""
    schedule_free = replace(scene.finetune, iterations=1, color_iterations=0)
    return digest(replace(scene, finetune=schedule_free).identity(), printer, design.digest(), check_spp, __version__,
                  source_digest())


def _plot(history: dict, path: Path) -> None:
    """``convergence.png``: the loss (top) and each view's mean CIEDE2000 (bottom) against iteration
    (left) and seconds (right); the loss's axis as :func:`vdinv.plots.loss_axis` draws it."""
    from vdinv.plots import loss_axis, new_figure, save_figure

    fig = new_figure(9.0, 6.0)
    axes = fig.subplots(2, 2)
    logged = np.asarray(history["logged"], dtype=int)
    de = np.asarray(history["delta_e"])
    for col, (x, label) in enumerate(((np.arange(len(history["loss"])), "iteration"),
                                      (np.asarray(history["seconds"]), "seconds"))):
        axes[0, col].plot(x, history["loss"])
        loss_axis(axes[0, col], history["loss"], history["loss_name"], xlabel=label)
        for v in range(de.shape[1] if de.ndim == 2 else 0):
            axes[1, col].plot(x[logged], de[:, v], label=f"view {v}")
        axes[1, col].set(xlabel=label, ylabel="mean CIEDE2000, object pixels\n(the iteration's render)")
        if de.ndim == 2:
            axes[1, col].legend()
    save_figure(fig, path)


def finetune(scene: Scene, design: Design, printer: Printer, out: Path, *, check_spp: int | None = None,
             before: Path | None = None, resume: bool = False, progress: bool = True) -> dict:
    """Run the stage (see the module docstring); returns ``finetune.json``. ``before``: a finished
    check of ``design`` with the same settings (surface tier) to reuse instead of ``out/before``;
    its white levels normalise the fine-tuning renders too."""
    from tqdm import tqdm

    from vdinv.check_stage import check, check_key, settings_for
    from vdinv.exports import export
    from vdinv.finetune import DifferentiableScene
    from vdinv.predict_stage import check_fits, object_masks

    check_fits(design, scene)
    if design.heights.max() > scene.grid.max_height_mm:
        raise InputError("design", f"bars up to {design.heights.max():.4g} mm, and fine-tuning keeps heights within "
                                   f"the scene's grid.max_height_mm ({scene.grid.max_height_mm:g} mm): design it for "
                                   "this scene")
    spec = scene.finetune
    started = time.perf_counter()
    settings = settings_for(scene, tier=DIFFERENTIABLE_TIER, spp=check_spp)
    key = _key(scene, design, printer, settings.spp)
    ckpt_path = out / CHECKPOINT
    logits = initial_logits(design.render_colors, printer.primaries)
    top = min(scene.grid.max_height_mm, printer.max_height_mm)  # heights stay within [0, top] (mm)
    state = _load(ckpt_path, key, design.heights.shape, logits.shape, spec, top, len(scene.views)) if resume else None
    before_dir = before or out / "before"
    before_key = check_key(scene, design, printer, settings)
    before_result = None if before is None and state is None else _own_check(before_dir / "check.json", before_key)
    if before is not None and before_result is None:
        raise InputError(str(before_dir / "check.json"), f"missing, or not a check of this design, scene and printer "
                                                          f"in the {DIFFERENTIABLE_TIER} tier at {settings.spp} "
                                                          "samples per pixel, which fine-tuning starts from")
    with folder_lock(out, "vdinv finetune"):  # two fine-tunings at once would mix their files
        # every input checked: an earlier run's outputs go (its refined design and check, its mesh and curves)
        withdraw(out / "finetune.json", "after/check.json", "design.npz", "history.json", "convergence.png",
                 "mesh/design*.3mf")
        if before_result is None:  # a fresh run, or a resumed one whose before check is another run's or was cut short
            before_result = check(scene, design, printer, settings, before_dir, progress=progress)
        masks = object_masks(scene, printed_heights(design.heights, printer), printer.base_thickness_mm)
        white = [np.asarray(v["white_level"]) for v in before_result["views"]]
        model = PaletteMix(printer.primaries)
        per_face = design.face_colors is not None
        if state is None:
            state = {"it": 0, "heights": np.clip(design.heights, 0.0, top), "logits": logits,
                     "history": _new_history(spec.loss),
                     "elapsed": 0.0}
            for name in ("mh", "vh"):
                state[name] = np.zeros_like(state["heights"])
            for name in ("mc", "vc"):
                state[name] = np.zeros_like(state["logits"])
        diff = DifferentiableScene(scene, printer, spp=spec.spp, white=white, loss=spec.loss)
        precondition = laplacian_solver(design.heights.shape, spec.laplacian)
        with tqdm(total=spec.iterations, initial=state["it"], desc=f"finetune {scene.name}", unit="it",
                  disable=not progress) as bar:
            t0 = time.perf_counter() - state["elapsed"]
            hist = state["history"]
            for it in range(state["it"], spec.iterations):
                with_heights = it >= spec.color_iterations and spec.lr_height_mm > 0
                colors = model.colors(state["logits"])
                step = diff.step(state["heights"], colors, (spec.seed * 1_000_003 + it) % (SEED_MAX + 1),
                                 with_heights=with_heights and spec.height_gradient == "projective")
                grad_heights = (analytic_height_grad(scene, printer, state["heights"], colors, step.image_grads)
                                if with_heights and spec.height_gradient == "analytic" else step.grad_heights)
                grad_colors = step.grad_faces if per_face else step.grad_faces.sum(axis=2)
                dc, state["mc"], state["vc"] = adam_direction(model.grad(state["logits"], grad_colors), state["mc"],
                                                              state["vc"], it + 1)
                state["logits"] = state["logits"] - spec.lr_color * dc
                if with_heights:
                    dh, state["mh"], state["vh"] = adam_direction(precondition(grad_heights), state["mh"], state["vh"],
                                                                  it + 1 - spec.color_iterations)
                    state["heights"] = np.clip(state["heights"] - spec.lr_height_mm * dh, 0.0, top)
                hist["loss"].append(step.loss)
                hist["seconds"].append(time.perf_counter() - t0)
                if it % spec.log_every == 0 or it == spec.iterations - 1:
                    hist["logged"].append(it)
                    hist["delta_e"].append([float(delta_e_2000(t, img)[m].mean()) for t, img, m in
                                            zip(diff.targets, step.images, masks)])
                bar.update(1)
                bar.set_postfix(loss=f"{step.loss:.4g}", refresh=False)
                state["it"] = it + 1
                state["elapsed"] = time.perf_counter() - t0
                if state["it"] % spec.checkpoint_every == 0 or state["it"] == spec.iterations:
                    # the last too: export and the after check can be interrupted
                    _save(ckpt_path, state, key, spec.color_iterations)
        colors = np.clip(model.colors(state["logits"]), 0.0, 1.0)  # convex mixes: in [0, 1] but for rounding
        heights = printed_heights(state["heights"], printer, max_mm=top)
        refined = Design(heights, colors[:, :, 0] if per_face else colors, design.pitch_mm,
                         colors if per_face else None)
        save(refined, out / "design.npz")
        export(refined, printer, "3mf", out / "mesh")
        write_json(out / "history.json", hist)
        _plot(hist, out / "convergence.png")
        after = check(scene, refined, printer, settings, out / "after", progress=progress)
        result = {"views": [{"index": b["index"], "before": b["target_vs_render"], "after": a["target_vs_render"]}
                            for b, a in zip(before_result["views"], after["views"])],
                  "overall": {when: overall([v["target_vs_render"]["mean"] for v in r["views"]])
                              for when, r in (("before", before_result), ("after", after))},
                  "pass": after["pass"], "seconds": state["elapsed"], "seconds_total": time.perf_counter() - started,
                  "iterations": spec.iterations, "color_iterations": spec.color_iterations,
                  # heights move after the colour-only iterations, by this gradient (none if those are all)
                  "height_gradient": spec.height_gradient if spec.color_iterations < spec.iterations else None,
                  "printer": printer.name, "tier": DIFFERENTIABLE_TIER, "spp": spec.spp,
                  "check_spp": settings.spp, "loss": spec.loss, "before_check": str(before_dir.resolve()),
                  "after_check": str((out / "after").resolve())}
        write_json(out / "finetune.json", result)
        return result


def _own_check(path: Path, key: str) -> dict | None:
    """The finished check ``path`` (with its white levels) if it is the check of ``key``
    (:func:`vdinv.check_stage.check_key`), else None: missing, damaged, or another run's."""
    from vdinv.check_stage import read_check

    try:
        result = read_check(path, white_levels=True)
    except InputError:
        return None
    return result if result is not None and result.get("key") == key else None


def _new_history(loss_name: str) -> dict:
    """The convergence record of a fresh run: per iteration loss and seconds, and the views' mean
    CIEDE2000 at the logged iterations."""
    return {"loss": [], "seconds": [], "logged": [], "delta_e": [], "loss_name": loss_name}


def _save(path: Path, state: dict, key: str, color_iterations: int) -> None:
    save_checkpoint(path, key, {"it": state["it"], "elapsed": state["elapsed"], "history": state["history"],
                                "color_iterations": color_iterations},
                    {k: state[k] for k in ("heights", "logits", "mh", "vh", "mc", "vc")})


def _load(path: Path, key: str, heights: tuple[int, ...], logits: tuple[int, ...],
          spec: FinetuneSpec, top: float, views: int) -> dict | None:
    """The saved state, checked against the run: heights (mm, within ``[0, top]``) and their
    moments of shape ``heights``, colour logits and theirs of shape ``logits``; no more iterations
    done than ``spec.iterations``, and those done on the schedule of ``spec.color_iterations``
    (colours alone before it); the seconds and the convergence record of those iterations
    (:func:`_check_history`, over ``views`` views)."""
    loaded = load_checkpoint(path, key, {"heights": heights, "mh": heights, "vh": heights, "logits": logits,
                                         "mc": logits, "vc": logits},
                             {"it": int, "elapsed": (int, float), "history": dict, "color_iterations": int},
                             {"heights": (0.0, top)})
    if loaded is None:
        return None
    meta, arrays = loaded
    done, before = meta["it"], meta["color_iterations"]
    if done < 0:
        raise damaged(path, f"it: {done} iterations done")
    if done > spec.iterations:
        raise InputError(str(path), f"{done} iterations are done, more than the {spec.iterations} asked for: "
                                    f"ask for at least {done} (--iterations), or remove it to start afresh")
    if min(done, before) != min(done, spec.color_iterations):
        raise InputError(str(path), f"its {done} iterations moved colours alone for the first {before}, and this "
                                    f"run does for the first {spec.color_iterations}: resume it with the same "
                                    "finetune.color_iterations, or remove it to start afresh")
    if not math.isfinite(meta["elapsed"]) or meta["elapsed"] < 0:
        raise damaged(path, f"elapsed: {meta['elapsed']} seconds")
    _check_history(path, meta["history"], done, views)
    return {**arrays, **meta}


def _check_history(path: Path, history: dict, done: int, views: int) -> None:
    """The :func:`damaged` error of ``path`` unless ``history`` is the record of :func:`_new_history`
    after ``done`` iterations: a loss and the seconds so far (finite, not falling) per iteration,
    the logged iterations (increasing, below ``done``) and each one's ``views`` mean CIEDE2000
    (finite, at least 0)."""
    if set(history) != set(_new_history("")) or not isinstance(history["loss_name"], str):
        raise damaged(path, "history: not the fine-tuning's")

    def numbers(name: str, values, count: int, lo: float = -math.inf) -> np.ndarray:
        try:
            return check_array(f"history.{name}", values, ndim=1, shape={0: count}, lo=lo)
        except InputError as err:
            raise damaged(path, str(err)) from None

    numbers("loss", history["loss"], done)
    if np.any(np.diff(numbers("seconds", history["seconds"], done), prepend=0.0) < 0):
        raise damaged(path, "history.seconds: falls, or starts below 0")
    logged = history["logged"]
    if not isinstance(logged, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in logged) \
            or any(b <= a for a, b in zip(logged, logged[1:])) or any(not 0 <= i < done for i in logged):
        raise damaged(path, f"history.logged: expected increasing iterations in [0, {done})")
    if not isinstance(history["delta_e"], list) or len(history["delta_e"]) != len(logged):
        raise damaged(path, f"history.delta_e: expected one entry per logged iteration ({len(logged)})")
    for row in history["delta_e"]:
        numbers("delta_e", row, views, lo=0.0)
