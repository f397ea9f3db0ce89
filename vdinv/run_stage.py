"""The end-to-end run: design -> printability -> export -> check -> finetune (-> its check) ->
gallery -> report, each stage saved and reloadable, so an interrupted or failed run resumes from
the last finished stage. Printability comes before the export because the export refuses an
unprintable design; such a run skips the export and the renders and still writes its report.

A run folder holds:

- ``config.json``: the resolved scene, the scene file it was read from (``null`` when none holds
  it as it is, as for a sweep's job), the printer, the versions (vdinv, mitsuba, drjit, variant,
  LLVM), the seeds, the stages asked for (a sweep's or suite's job may run some only) and the
  run's key; ``run.log``: one line per stage event;
- one folder per stage, complete when its ``stage.json`` (written last, atomically) names the
  run's key: ``design/`` (:mod:`vdinv.design_stage`), ``printability/printability.json``,
  ``export/`` (3MF and GLB), ``check/`` (:mod:`vdinv.check_stage` of the analytic design),
  ``finetune/`` (:mod:`vdinv.finetune_stage`; its ``after/`` is the check of the refined design),
  ``gallery/`` (oblique Mitsuba renders of the refined design);
- ``index.html``, ``report.md`` and ``metrics.json``: the report (:mod:`vdinv.report`).

The key hashes the scene, the printer and vdinv's sources: a stage whose ``stage.json`` holds
another key is redone, as is every stage after it, and their ``stage.json`` files and the report
are removed before the first of them starts, so a run stopped half-way shows none of them as done. A folder
whose ``config.json`` holds another key (the scene edited, another printer, another vdinv) loses
its stage folders first, checkpoints included, and its report (:data:`REPORT_FILES`), so that
nothing of the earlier run is resumed or reported; a folder that holds the run of another scene
(by name) is refused.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vdinv import __version__
from vdinv.config import digest, source_digest, to_mapping
from vdinv.designs import load
from vdinv.errors import InputError, check_choice
from vdinv.io import folder_lock, read_json, write_json
from vdinv.materials import DIFFERENTIABLE_TIER
from vdinv.printers import Printer
from vdinv.scenes import Scene

STAGES = ("design", "printability", "export", "check", "finetune", "gallery", "report")
GALLERY_AZIMUTHS = (-60.0, -20.0, 20.0, 60.0, 120.0, 200.0)
GALLERY_ELEVATION = 35.0
GALLERY_PIXELS = 320
GALLERY_MARGIN = 1.25  # the image is this many times as wide as the grid's diagonal at the grid's centre
PRINTED_STAGES = ("export", "check", "finetune", "gallery")  # need a printable design: skipped without one
REPORT_FILES = ("metrics.json", "report.md", "index.html", "figures")  # the report's, in a run folder
REMOVED = "removed the stages of an earlier run with another key"  # run.log's line when _claim removes them


def versions() -> dict:
    """vdinv, Mitsuba, Dr.Jit, the variant and the libLLVM in use."""
    from vdinv.mitsuba_env import find_libllvm, mitsuba

    mi = mitsuba()
    import drjit as dr

    llvm = find_libllvm()
    return {"vdinv": __version__, "mitsuba": mi.__version__, "drjit": dr.__version__, "variant": mi.variant(),
            "llvm": {"path": llvm.path, "version": llvm.version, "source": llvm.source}}


def run_key(scene: Scene, printer: Printer) -> str:
    """The identity of a run: scene (its target images' bytes included), printer and vdinv's sources."""
    return digest(scene.identity(), printer, __version__, source_digest())


class _Log:
    def __init__(self, path: Path):
        self.path = path

    def __call__(self, message: str) -> None:
        line = f"{time.strftime('%Y-%m-%d %H:%M:%S')}  {message}\n"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line)


def _previous(out: Path) -> tuple[str, str] | None:
    """The scene name and key of the run whose ``config.json`` is in ``out``; ``None`` when there is
    none, or it is unreadable (the stages' own markers then decide)."""
    try:
        previous = json.loads((out / "config.json").read_text(encoding="utf-8"))
        return previous["scene"]["name"], previous["key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _refuse_another_scene(out: Path, scene: Scene, previous: tuple[str, str] | None) -> None:
    """An :class:`InputError` when ``out`` is the run folder (its :func:`_previous` run) of another scene."""
    if previous is not None and previous[0] != scene.name:
        raise InputError("--out", f"{out} holds the run of scene {previous[0]!r} ({out / 'config.json'}), not of "
                                  f"{scene.name!r}; give another folder, or remove that one")


def _claim(out: Path, scene: Scene, key: str, log: _Log) -> None:
    """Makes ``out`` this run's folder: refuses the run folder of another scene, and removes the
    stage folders of an earlier run of this scene with another key."""
    previous = _previous(out)
    _refuse_another_scene(out, scene, previous)
    if previous is not None and previous[1] != key:
        _withdraw_report(out)  # first: a report of nothing rather than of it
        stale = [s for s in STAGES[:-1] if (out / s).is_dir()]
        for stage in stale:
            shutil.rmtree(out / stage)
        if stale:
            log(f"{REMOVED} ({previous[1][:8]}): {', '.join(stale)}")


def _withdraw_report(out: Path) -> None:
    """Remove a run folder's report (:data:`REPORT_FILES`), its summary first; the report stage
    writes it again from the stages that are done."""
    for name in REPORT_FILES:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)


def stage_outputs(stage: str, views: int) -> tuple[str, ...]:
    """The files, relative to its folder, that a finished ``stage`` of a scene of ``views`` views
    holds; the JSON ones among them are read back by the run and the report."""
    from vdinv.check_stage import check_files

    return {"design": ("design.npz", "metrics.json"), "export": ("design.3mf", "design-texture.3mf", "design.glb"),
            "printability": ("printability.json",), "check": check_files(views),
            "finetune": ("finetune.json", "design.npz", "history.json", *(f"after/{f}" for f in check_files(views))),
            "gallery": tuple(f"oblique_{k}.png" for k in range(len(GALLERY_AZIMUTHS)))}[stage]


def _printable(folder: Path) -> bool | None:
    """The verdict of a printability stage's ``printability.json``; None when it is missing or damaged."""
    try:
        record = read_json(folder / "printability.json")
    except InputError:
        return None
    return record["printable"] if record is not None and isinstance(record.get("printable"), bool) else None


def _check_verdict(path: Path) -> bool | None:
    """The verdict of a check's ``check.json``; None when it is missing or damaged."""
    from vdinv.check_stage import read_check

    try:
        return read_check(path)["pass"] if path.is_file() else None
    except InputError:
        return None


def _readable(path: Path) -> bool:
    """Whether a JSON summary that the run or the report reads back, or a design that later stages
    load, is there and complete."""
    if path.name == "design.npz":
        try:
            load(path)
        except InputError:
            return False
        return True
    if path.name == "check.json":
        return _check_verdict(path) is not None
    if path.name == "printability.json":
        return _printable(path.parent) is not None
    try:
        return read_json(path) is not None
    except InputError:
        return False


def stage_done(folder: Path, key: str, stage: str, views: int) -> bool:
    """Whether ``stage`` in ``folder`` finished for this run and its outputs are still there (its
    JSON summaries and its design readable and complete); an unreadable marker means it did not."""
    marker = folder / "stage.json"
    try:
        record = json.loads(marker.read_text(encoding="utf-8")) if marker.is_file() else None
    except (json.JSONDecodeError, UnicodeDecodeError):
        return False
    if not (isinstance(record, dict) and record.get("key") == key):
        return False
    paths = [folder / name for name in stage_outputs(stage, views)]
    return all(p.is_file() for p in paths) and all(_readable(p) for p in paths if p.suffix in (".json", ".npz"))


def gallery(scene: Scene, design, printer: Printer, out: Path, *, spp: int) -> list[Path]:
    """Oblique renders (surface tier) of the printed design around it: ``out/oblique_{k}.exr`` and
    ``.png``, linear RGB, white-normalised, over the scene's background."""
    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_render import normalised, render_view, white_level
    from vdinv.mitsuba_scene import object_dict, printed_object, reach, white_reference_dict
    from vdinv.imaging import write_view
    from vdinv.scenes import ViewSpec
    from vdinv.targets import TargetSpec

    w, d = scene.size_mm
    distance = GALLERY_MARGIN * float(np.hypot(w, d)) / (2 * np.tan(np.radians(15.0)))  # fov 30 degrees
    views = tuple(ViewSpec(azimuth_deg=a, elevation_deg=GALLERY_ELEVATION, projection="perspective",
                           distance_mm=distance, fov_deg=30.0, resolution=(GALLERY_PIXELS, GALLERY_PIXELS),
                           target=TargetSpec(color=(0.0, 0.0, 0.0))) for a in GALLERY_AZIMUTHS)
    oblique = replace(scene, views=views)
    mi = mitsuba()
    obj = printed_object(design, printer, "surface")
    mi_scene = mi.load_dict(object_dict(obj, oblique, printer, spp=spp))
    white_scene = mi.load_dict(white_reference_dict(oblique, "surface", reach(oblique, float(obj.heights.max()),
                                                                              printer.base_thickness_mm), spp=spp))
    paths = []
    for i in range(len(views)):
        name = f"gallery view {i}"
        white = white_level(render_view(white_scene, i, spp, 0), np.zeros((GALLERY_PIXELS, GALLERY_PIXELS), bool), name)
        image = normalised(render_view(mi_scene, i, spp, 0), white, np.asarray(scene.render.background), name)
        write_view(out / f"oblique_{i}", image, {"scene": scene.name, "azimuth_deg": GALLERY_AZIMUTHS[i], "spp": spp})
        paths.append(out / f"oblique_{i}.png")
    return paths


def run(scene: Scene, printer: Printer, out: Path, *, command: str, stages: tuple[str, ...] = STAGES,
        progress: bool = True, scene_file: Path | None = None) -> dict:
    """Run (or resume) the ``stages`` (in :data:`STAGES` order; the report always runs) of
    ``scene``, read from ``scene_file`` (``None`` when no file holds it as it is); returns
    ``{"stages": {name: "done" | "reused" | "skipped"}, "pass": bool | None, "printable": bool}``,
    ``pass`` from the last fidelity check that ran."""
    for s in stages:
        check_choice("stages", s, STAGES)
    from vdinv.design_stage import prepare

    prepare(scene, printer=printer)  # the design run's settings, targets and framing, checked before any folder
    key = run_key(scene, printer)
    _refuse_another_scene(out, scene, _previous(out))  # before the lock file goes into that folder
    with folder_lock(out, "vdinv run"):  # two runs at once would interleave their stages
        return _run_stages(scene, printer, out, key, command=command, stages=stages, progress=progress,
                           scene_file=scene_file)


def _run_stages(scene: Scene, printer: Printer, out: Path, key: str, *, command: str, stages: tuple[str, ...],
                progress: bool, scene_file: Path | None) -> dict:
    """:func:`run` in its folder ``out`` (made, and locked), its key ``key`` computed."""
    from vdinv.check_stage import settings_for
    from vdinv.design_stage import CHECKPOINT as DESIGN_CHECKPOINT
    from vdinv.finetune_stage import CHECKPOINT as FINETUNE_CHECKPOINT

    log = _Log(out / "run.log")
    _claim(out, scene, key, log)
    write_json(out / "config.json", {"key": key, "command": command, "scene": to_mapping(scene),
                                     "scene_file": None if scene_file is None else str(scene_file),
                                     "printer": to_mapping(printer), "versions": versions(),
                                     "seeds": {"design": scene.design.seed, "check": scene.check.seed,
                                               "finetune": scene.finetune.seed},
                                     "stages": [s for s in STAGES if s in stages or s == "report"]})
    status, redo = {}, False
    summary = {"printable": True, "pass": None}
    settings = settings_for(scene)
    for stage in STAGES:
        folder = out / stage if stage != "report" else out
        if stage != "report" and stage not in stages:
            status[stage] = "skipped"
            continue
        if stage in PRINTED_STAGES and not summary["printable"]:
            status[stage] = "skipped"
            log(f"{stage}: skipped (the design is unprintable on {printer.name})")
            continue
        if not redo and stage != "report" and stage_done(folder, key, stage, len(scene.views)):
            status[stage] = "reused"
            log(f"{stage}: reused")
            if stage == "printability":
                summary["printable"] = _printable(folder)
            continue
        if not redo:  # from here on every stage runs again: none of them is done, or reported, until it has
            _withdraw_report(out)
            for later in STAGES[STAGES.index(stage):-1]:
                marker = out / later / "stage.json"
                if marker.is_file():
                    marker.unlink()
                    if later != stage:
                        log(f"{later}: to be redone (after {stage})")
        resume, redo = not redo, True  # a checkpoint is this stage's own only while every stage before it was reused
        checkpoint = {"design": DESIGN_CHECKPOINT, "finetune": FINETUNE_CHECKPOINT}.get(stage)
        resumes = resume and checkpoint is not None and (folder / checkpoint).is_file()
        log(f"{stage}: started" + (" (resumes from its checkpoint)" if resumes else ""))
        try:
            finished = {s for s, state in status.items() if state in ("done", "reused")}
            seconds = _run_stage(stage, scene, printer, out, folder, settings, summary, resumes, progress, finished)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the rerun resumes here
            log(f"{stage}: interrupted")
            raise
        except Exception as err:
            log(f"{stage}: failed ({type(err).__name__}: {err})")
            raise
        if stage != "report":
            write_json(folder / "stage.json", {"stage": stage, "key": key, "seconds": seconds})
        status[stage] = "done"
        log(f"{stage}: done in {seconds:.1f} s")
    final = read_json(out / "metrics.json")  # the report's verdict: from the last check of this run
    summary["pass"] = {"pass": True, "fail": False}.get(final["verdict"]) if final else None
    return {"stages": status, **summary}


def _run_stage(stage: str, scene: Scene, printer: Printer, out: Path, folder: Path, settings, summary: dict,
               resumes: bool, progress: bool, finished: set[str]) -> float:
    """Run one stage of :func:`_run_stages` into ``folder`` (``summary["printable"]`` set by the
    printability stage); ``resumes``: from its checkpoint, which is this run's; ``finished``: the
    stages this run has done or reused (fine-tuning in the check's tier starts from the check
    stage's when it is done, else checks its start itself; the gallery renders the fine-tuned
    design when fine-tuning is done, else the analytic one). Returns its seconds."""
    from vdinv.check_stage import check
    from vdinv.design_stage import design as design_stage
    from vdinv.exports import export
    from vdinv.finetune_stage import finetune
    from vdinv.printability import check as printability
    from vdinv.report import write_report

    t0 = time.perf_counter()
    if stage == "design":
        design_stage(scene, folder, resume=resumes, progress=progress, printer=printer)  # a lit model's bleed
    elif stage == "export":
        for fmt in ("3mf", "glb"):
            export(load(out / "design" / "design.npz"), printer, fmt, folder)
    elif stage == "printability":
        findings = printability(load(out / "design" / "design.npz"), printer)
        summary["printable"] = not any(f.fatal for f in findings)
        write_json(folder / "printability.json", {"printer": printer.name, "printable": summary["printable"],
                                                  "findings": [vars(f) for f in findings]})
    elif stage == "check":
        check(scene, load(out / "design" / "design.npz"), printer, settings, folder, progress=progress)
    elif stage == "finetune":
        reuse = out / "check" if "check" in finished and settings.tier == DIFFERENTIABLE_TIER else None
        finetune(scene, load(out / "design" / "design.npz"), printer, folder, before=reuse, resume=resumes,
                 progress=progress)
    elif stage == "gallery":
        final = "finetune" if "finetune" in finished else "design"
        gallery(scene, load(out / final / "design.npz"), printer, folder, spp=settings.spp)
    else:
        write_report(out)
    return time.perf_counter() - t0
