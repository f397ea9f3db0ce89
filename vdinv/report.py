"""Stage ``report``: the report of a run folder (:mod:`vdinv.run_stage`): ``DIR/index.html``, ``DIR/report.md`` and
``DIR/metrics.json``, with its figures in ``DIR/figures/``.

Everything is drawn from the saved results only: nothing is designed or rendered again, so
``vdinv report DIR`` redraws the report of a finished, failed or interrupted run at any time; what a
run lacks (a stage skipped, failed or not reached, a file absent) is named in the report.

Colour encodings: the images shown are the stages' PNG previews, sRGB-encoded 8-bit, linked in
place by relative paths (the page opens offline, without external resources); the heat maps are
drawn (matplotlib, Agg) from the CIEDE2000 maps ``view_{i}_delta_e*.exr`` (one linear float32
channel, CIEDE2000 units) on one scale for the whole report, the smallest of
:data:`vdinv.plots.DELTA_E_SCALES` that holds the 95th percentiles of every map shown (the largest
when none does), so that figures compare across views, and across runs on the same scale.

``metrics.json``::

    {"scene": name, "printer": name, "key": run key,
     "views": [{"index": i, "analytic_mean_delta_e": x, "before_mean_delta_e": x,
                "after_mean_delta_e": x, "pass": bool}],
     "overall": {"analytic_mean_delta_e": x, "before_mean_delta_e": x, "after_mean_delta_e": x},
     "printable": bool, "verdict": "pass" | "fail" | "unprintable" | "not checked",
     "verdict_source": "finetune/after/check.json" | "check/check.json" | null,
     "thresholds": {"max_mean_delta_e": x, "max_p95_delta_e": x} | null,
     "seconds": {stage: t}, "stages": {stage: state}, "missing": [stage, ...]}

with ``x`` the mean CIEDE2000 over the object's pixels of target vs the analytic prediction
(``design/metrics.json``), vs the Mitsuba render of the analytic design (``check/check.json``) and of
the fine-tuned one (``finetune/after/check.json``); ``null`` where the run lacks it. ``seconds``
come from each stage's ``stage.json``.
"""

from __future__ import annotations

import json
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv.check_stage import PAIRS, noise_mean, noise_note, read_check, samples_text
from vdinv.documents import Code, Heading, Picture, Pictures, Table, Text, format_number, to_html, to_markdown
from vdinv.errors import InputError
from vdinv.io import file_set, read_json, withdraw
from vdinv.plots import (colour_bar, delta_e_scale, loss_axis, new_figure, read_delta_e, read_mask, save_figure,
                         show_delta_e)
from vdinv.run_stage import GALLERY_AZIMUTHS, GALLERY_ELEVATION, REMOVED, STAGES
from vdinv.scenes import is_packaged_scene, packaged_scene

RUN_STAGES = tuple(s for s in STAGES if s != "report")
VIEW_IMAGES = (("design/views/view_{i}_target.png", "target"),
               ("design/views/view_{i}_predicted.png", "analytic prediction"),
               ("check/views/view_{i}_render.png", "Mitsuba before fine-tuning"),
               ("finetune/after/views/view_{i}_render.png", "Mitsuba after fine-tuning"))
DELTA_E_MAPS = (("check", "delta_e", "target_vs_render", "target vs Mitsuba, before"),
                ("finetune/after", "delta_e", "target_vs_render", "target vs Mitsuba, after"),
                ("check", "delta_e_analytic", "analytic_vs_render", "snapped analytic vs Mitsuba, before"),
                ("finetune/after", "delta_e_analytic", "analytic_vs_render", "snapped analytic vs Mitsuba, after"))


# ---- the run folder, read once ----------------------------------------------------------------

@dataclass(frozen=True)
class Run:
    """A run folder's saved results; ``None`` where a file is absent or its stage is not done (its
    ``stage.json`` is missing or holds another run's key), so nothing of a stage being redone, or of
    an earlier run, is reported."""

    dir: Path
    config: dict
    stages: dict[str, dict | None]  # each stage's stage.json
    log: dict[str, str]  # each stage's last run.log message since the folder last changed runs
    design_metrics: dict | None
    design_history: dict | None
    printability: dict | None
    before: dict | None  # check/check.json: Mitsuba check of the analytic design
    after: dict | None  # finetune/after/check.json: Mitsuba check of the fine-tuned design
    finetune: dict | None

    @property
    def view_count(self) -> int:
        return len(self.config["scene"]["views"])


def last_log_messages(log: Path) -> dict[str, str]:
    """Each stage's last message in ``run.log`` (lines ``TIMESTAMP  stage: message``; bytes that
    are not UTF-8 are replaced) since the folder's stages were last removed for a run with another key."""
    messages = {}
    for line in log.read_text(encoding="utf-8", errors="replace").splitlines() if log.is_file() else ():
        text = line.split("  ", 1)[-1]
        if text.startswith(REMOVED):
            messages = {}
        stage, _, message = text.partition(": ")
        messages[stage] = message
    return messages


def damaged(run_dir: Path, err: Exception) -> InputError:
    """The error for a run folder whose saved results lack what a finished stage writes."""
    return InputError(str(run_dir), f"holds damaged or incomplete results ({type(err).__name__}: {err}); "
                                    "remove the damaged stage's folder and rerun `vdinv run` with this --out")


CONFIG_KEYS = ("key", "command", "scene", "printer", "versions", "seeds")  # what every run's config.json holds


def _of_this_run(marker: dict | None, config: dict) -> bool:
    """Whether a stage's ``stage.json`` (``None`` when absent) holds the run's key (``config.json``'s)."""
    return marker is not None and marker.get("key") == config.get("key")


def _read_history(path: Path) -> dict | None:
    """The design stage's ``history.json`` (None when absent); :class:`InputError` naming it when
    it lacks the loss per step."""
    data = read_json(path)
    if data is not None and not (isinstance(data.get("loss"), list)
                                 and all(isinstance(v, (int, float)) for v in data["loss"])):
        raise InputError(str(path), "lacks 'loss', the design's loss per step (a list of numbers): not the "
                                    "history.json of a design stage; remove the design folder and rerun `vdinv run` "
                                    "with this --out")
    return data


def load_run(run_dir: Path) -> Run:
    """Read a run folder; :class:`InputError` naming the path when it is not one."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(str(run_dir), "a file, not a run folder" if run_dir.exists() else "no such run folder")
    config = read_json(run_dir / "config.json")
    if config is None:
        raise InputError(str(run_dir), "not a run folder: it has no config.json (made by `vdinv run`)")
    missing = [k for k in CONFIG_KEYS if k not in config]
    if missing:
        raise InputError(str(run_dir / "config.json"), f"lacks {', '.join(missing)}: not the config.json of a "
                                                         "`vdinv run` (rerun it with this --out)")
    stages = {s: read_json(run_dir / s / "stage.json") for s in RUN_STAGES}

    def of(stage: str, relative: str, read=read_json):
        return read(run_dir / stage / relative) if _of_this_run(stages[stage], config) else None

    return Run(dir=run_dir, config=config, stages=stages, log=last_log_messages(run_dir / "run.log"),
               design_metrics=of("design", "metrics.json"), design_history=of("design", "history.json", _read_history),
               printability=of("printability", "printability.json"), before=of("check", "check.json", read_check),
               after=of("finetune", "after/check.json", read_check), finetune=of("finetune", "finetune.json"))


def verdict_check(run: Run) -> tuple[str | None, dict | None]:
    """The check that gives the verdict, as (its folder relative to the run folder, its check.json):
    the fine-tuned design's (``finetune/after``), else the analytic design's (``check``), else
    ``(None, None)``."""
    for folder, result in (("finetune/after", run.after), ("check", run.before)):
        if result is not None:
            return folder, result
    return None, None


def stage_state(run: Run, stage: str) -> str:
    """``done``, ``stale`` (its stage.json holds another run's key), or why it is missing: the
    stage's last run.log message (``started`` for one stopped half-way; a stage logged as done
    whose stage.json has gone since is ``removed``), else ``not run``."""
    marker = run.stages[stage]
    if marker is not None:
        return "done" if _of_this_run(marker, run.config) else "stale (another run's key)"
    message = run.log.get(stage, "not run")
    return "removed (its stage.json is gone)" if message.startswith(("done", "reused")) else message


# ---- figures (:mod:`vdinv.plots`) --------------------------------------------------------------

def heat_map_scale(run: Run) -> float:
    """The top of the report's heat-map scale (:func:`vdinv.plots.delta_e_scale`) for the 95th
    percentiles of every map of :data:`DELTA_E_MAPS` the run's checks hold."""
    checks = {"check": run.before, "finetune/after": run.after}
    return delta_e_scale([v[pair]["p95"] for folder, _, pair, _ in DELTA_E_MAPS if checks[folder] is not None
                          for v in checks[folder]["views"]])


def delta_e_figure(run: Run, i: int, path: Path, top: float) -> bool:
    """View ``i``'s CIEDE2000 heat maps (those of :data:`DELTA_E_MAPS` of the checks that are done)
    side by side on the scale ``[0, top]`` with a colour bar, titled with their means over the
    object's pixels, which the check's mask keeps in colour; ``False`` (nothing drawn) when no check
    is done or a map's EXR is missing."""
    checks = {"check": run.before, "finetune/after": run.after}
    panels = [(checks[folder]["views"][i][pair]["mean"], run.dir / folder / "views", name, label)
              for folder, name, pair, label in DELTA_E_MAPS if checks[folder] is not None]
    if not panels or not all((views / f"view_{i}_{name}.exr").is_file() for _, views, name, _ in panels):
        return False
    fig = new_figure(2.4 * len(panels) + 1.0, 2.8)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (mean, views, name, label) in zip(axes, panels):
        image = show_delta_e(ax, read_delta_e(views / f"view_{i}_{name}.exr"),
                             f"{label}\nmean {mean:.2f} over the object", read_mask(views, i), top)
    colour_bar(fig, image, axes)
    save_figure(fig, path)
    return True


def loss_figure(loss: list[float], name: str | None, path: Path) -> None:
    """The design stage's loss ``name`` (analytic model; ``None`` in runs made before its history
    named it) against optimisation step (:func:`vdinv.plots.loss_axis`)."""
    fig = new_figure(5.5, 3.0)
    ax = fig.subplots()
    ax.plot(np.arange(len(loss)), loss)
    loss_axis(ax, loss, name, xlabel="step", title="design (analytic model)")
    save_figure(fig, path)


def draw_figures(run: Run) -> None:
    """Every figure the run's results allow, into ``DIR/figures/``. An earlier report's figure whose
    stage is no longer done is removed, so a figure exists only while it shows this run; one whose
    stage is done but whose sources have gone (a run folder copied without its EXRs) is kept."""
    drawn, kept, top = set(), set(), heat_map_scale(run)
    for i in range(run.view_count):
        name = f"view_{i}_delta_e.png"
        if delta_e_figure(run, i, run.dir / "figures" / name, top):
            drawn.add(name)
        elif run.before is not None:
            kept.add(name)
    if run.design_history is not None and run.design_history["loss"]:
        loss_figure(run.design_history["loss"], run.design_history.get("loss_name"), run.dir / "figures" / "design_loss.png")
        drawn.add("design_loss.png")
    for old in (run.dir / "figures").glob("*.png"):
        if old.name not in drawn | kept:
            old.unlink()


# ---- metrics.json -------------------------------------------------------------------------------

def render_mean(check: dict | None, i: int) -> float | None:
    """View ``i``'s mean CIEDE2000, target vs Mitsuba render over the object's pixels, of a
    ``check.json`` (``None`` for no check)."""
    return None if check is None else check["views"][i]["target_vs_render"]["mean"]


def _mean(values: list[float | None]) -> float | None:
    return None if not values or any(v is None for v in values) else float(np.mean(values))


def verdict(run: Run) -> str:
    """``unprintable`` (printability found a fatal problem), ``pass`` or ``fail`` (the verdict
    check), or ``not checked``."""
    if run.printability is not None and not run.printability["printable"]:
        return "unprintable"
    _, final = verdict_check(run)
    return "not checked" if final is None else ("pass" if final["pass"] else "fail")


def summarise(run: Run) -> dict:
    """The contents of ``metrics.json`` (see the module docstring)."""
    source, final = verdict_check(run)
    views = [{"index": i,
              "analytic_mean_delta_e": (None if run.design_metrics is None
                                        else run.design_metrics["views"][i]["delta_e_2000"]["mean"]),
              "before_mean_delta_e": render_mean(run.before, i), "after_mean_delta_e": render_mean(run.after, i),
              "pass": None if final is None else final["views"][i]["pass"]} for i in range(run.view_count)]
    states = {s: stage_state(run, s) for s in RUN_STAGES}
    return {"scene": run.config["scene"]["name"], "printer": run.config["printer"]["name"], "key": run.config["key"],
            "views": views,
            "overall": {k: _mean([v[k] for v in views]) for k in
                        ("analytic_mean_delta_e", "before_mean_delta_e", "after_mean_delta_e")},
            "printable": None if run.printability is None else run.printability["printable"],
            "verdict": verdict(run), "verdict_source": None if source is None else f"{source}/check.json",
            "thresholds": None if final is None else final["thresholds"],
            "seconds": {s: m["seconds"] for s, m in run.stages.items() if m is not None},
            "stages": states, "missing": [s for s, state in states.items() if state != "done"]}


# ---- the document (:mod:`vdinv.documents`) ----------------------------------------------------

def _passed(x: bool | None) -> str:
    return "–" if x is None else ("pass" if x else "FAIL")


def picture(run: Run, src: str, caption: str) -> Picture:
    """The image ``src`` (relative to the run folder), shown where the file is there and, for a
    stage's file, that stage is done in this run (an earlier run's, or one being redone, is not)."""
    stage = src.split("/", 1)[0]
    done = stage not in RUN_STAGES or _of_this_run(run.stages[stage], run.config)
    return Picture(src, caption, done and (run.dir / src).is_file())


def _view_title(i: int, view: dict) -> str:
    return (f"View {i}: azimuth {view['azimuth_deg']:g}°, elevation {view['elevation_deg']:g}°, "
            f"{view['projection']}")


def view_blocks(run: Run) -> list:
    """Per view: target | analytic prediction | Mitsuba before | after, then the heat maps."""
    blocks = [Heading("Views"), Text("Previews (sRGB). Heat maps: CIEDE2000 per pixel over the object's pixels (grey: "
                                     "not the object), on one scale for the whole report (its colour bar); means "
                                     "over the object's pixels.")]
    for i, view in enumerate(run.config["scene"]["views"]):
        blocks += [Heading(_view_title(i, view), 3),
                   Pictures(tuple(picture(run, src.format(i=i), f"view {i}: {caption}")
                                  for src, caption in VIEW_IMAGES)),
                   Pictures((picture(run, f"figures/view_{i}_delta_e.png", f"view {i}: CIEDE2000 heat maps"),), "wide")]
    return blocks


def gallery_blocks(run: Run) -> list:
    """The strip of oblique renders of the fine-tuned object, with their azimuths
    (:data:`vdinv.run_stage.GALLERY_AZIMUTHS`)."""
    state = stage_state(run, "gallery")
    if state != "done":
        return [Heading("Oblique renders"), Text(f"None: the gallery stage is {state}.", "note")]
    items = tuple(picture(run, f"gallery/oblique_{k}.png",
                          f"oblique {k}, azimuth {a:g}°, elevation {GALLERY_ELEVATION:g}°")
                  for k, a in enumerate(GALLERY_AZIMUTHS))
    what = "fine-tuned object" if run.finetune is not None else "analytic design"  # (what the gallery stage renders)
    return [Heading("Oblique renders"), Text(f"Mitsuba renders of the {what} from around it (sRGB)."),
            Pictures(items, "gallery")]


def convergence_blocks(run: Run) -> list:
    """The design loss, and fine-tuning's loss and CIEDE2000 against iteration and seconds."""
    blocks = [Heading("Convergence"),
              Pictures((picture(run, "figures/design_loss.png", "design loss against step"),
                        picture(run, "finetune/convergence.png",
                                "fine-tuning: loss and mean CIEDE2000 against iteration and seconds")), "wide")]
    if run.finetune is not None:
        f = run.finetune
        blocks.append(Text(f"Fine-tuning: {f['iterations']} iterations of Adam on the {f['loss']} loss, {f['spp']} spp "
                           f"per render, {f['seconds']:.1f} s of optimisation (the stage's total, with its "
                           "checks, is under Stages)."))
    return blocks


def printability_blocks(run: Run) -> list:
    """The printability findings, the gamut finding among them."""
    from vdinv.printability import Finding

    if run.printability is None:
        return [Heading("Printability and gamut"),
                Text(f"No printability.json: the printability stage is {stage_state(run, 'printability')}.", "note")]
    p = run.printability
    return [Heading("Printability and gamut"),
            Text(f"{'Printable' if p['printable'] else 'Unprintable'} on {p['printer']}.",
                 "pass" if p["printable"] else "fail"),
            Table(("check", "result", "finding"),
                  tuple((f["check"], Finding(**f).label, f["message"]) for f in p["findings"]))]


def verdict_text(run: Run) -> Text:
    """The fidelity verdict in a sentence, with where it comes from and its thresholds."""
    state = verdict(run)
    if state == "unprintable":
        return Text(f"Fidelity check: not run, the design is unprintable on {run.printability['printer']}.", "fail")
    source, final = verdict_check(run)
    if final is None:
        return Text("Fidelity check: not run (neither finetune/after/check.json nor check/check.json exists).", "note")
    t = final["thresholds"]
    return Text(f"Fidelity check: {state.upper()} ({source}/check.json): every view needs a target-vs-render mean "
                f"CIEDE2000 ≤ {t['max_mean_delta_e']:g} and 95th percentile ≤ {t['max_p95_delta_e']:g} over the "
                f"object's pixels; {final['tier']} tier, {samples_text(final)}.", state)


def stats_table(check: dict) -> Table:
    """Per view, the mean and 95th percentile CIEDE2000 of each pair of :data:`PAIRS`, and the mean
    of the render's noise (``render_noise``, a dash where the check has none)."""
    names = [p.replace("_vs_", " vs ").replace("_", " ") for p in PAIRS]
    header = ("view", *(f"{n} {s}" for n in names for s in ("mean", "p95")), "render noise mean", "verdict")
    rows = tuple((str(v["index"]), *(format_number(v[p][s]) for p in PAIRS for s in ("mean", "p95")),
                  format_number(noise_mean(v)), _passed(v["pass"]))
                 for v in check["views"])
    return Table(header, rows)


def fidelity_blocks(run: Run, summary: dict) -> list:
    """The verdict, target-vs-image means per view before and after fine-tuning, and each check's
    statistics."""
    cols = ("analytic_mean_delta_e", "before_mean_delta_e", "after_mean_delta_e")
    rows = [(str(v["index"]), *(format_number(v[c]) for c in cols), _passed(v["pass"])) for v in summary["views"]]
    overall = {"pass": "pass", "fail": "FAIL"}.get(summary["verdict"], summary["verdict"])
    rows.append(("mean", *(format_number(summary["overall"][c]) for c in cols), overall))
    blocks = [Heading("Fidelity check"), verdict_text(run),
              Table(("view", "analytic prediction", "Mitsuba before fine-tuning", "Mitsuba after fine-tuning",
                     "verdict"), tuple(rows)),
              Text("Mean CIEDE2000 against the target over the object's pixels: for the analytic prediction, the "
                   "pixels where the design stage's model sees a bar (design/metrics.json); for the Mitsuba renders, "
                   "those where the check sees the printed object, its plate included (check.json, where the "
                   "snapped analytic design is also scored over the same pixels). Render noise: the CIEDE2000 "
                   "between the renders of the check's alternate passes, each of half its samples; the "
                   "render's own noise is about half of it.")]
    for title, check in (("After fine-tuning (finetune/after/check.json)", run.after),
                         ("Before fine-tuning (check/check.json)", run.before)):
        if check is not None:
            blocks += [Heading(title, 3), stats_table(check)]
            note = noise_note(check, "the scene's [check] spp", "its [check] max_noise")
            if note:
                blocks.append(Text(note, "note"))
    return blocks


def stage_blocks(summary: dict) -> list:
    """Each stage's state and seconds."""
    return [Heading("Stages"),
            Table(("stage", "state", "seconds"),
                  tuple((s, state, format_number(summary["seconds"].get(s)))
                        for s, state in summary["stages"].items()))]


def commands(run: Run) -> tuple[tuple[str, ...], list[str]]:
    """The shell commands that reproduce the run and redraw its report, and notes on any part of them
    the run folder cannot name exactly."""
    from vdinv.printers import shipped_printers

    scene = run.config["scene"]
    scene_file = run.config.get("scene_file")
    printer = run.config["printer"]["name"]
    notes = []
    if scene_file is not None and is_packaged_scene(Path(scene_file)):
        scene_file = str(packaged_scene(Path(scene_file).name) or scene_file)  # this install's copy of it
    if scene_file is None or not Path(scene_file).is_file():
        where = ("config.json names none: a sweep's job, or a run from before vdinv recorded it" if scene_file is None
                 else f"{scene_file} is gone")
        notes.append(f"SCENE: the scene file of scene {scene['name']!r} ({where}).")
        scene_file = "SCENE"
    if printer not in shipped_printers():
        notes.append(f"PRINTER: the profile .toml of printer {printer!r} (not a shipped profile).")
        printer = "PRINTER"
    out = shlex.quote(_shown(run.dir))
    scene_arg = scene_file if scene_file == "SCENE" else shlex.quote(_shown(Path(scene_file)))
    spelled = ("# the same run, spelled out (rerun with the same --out to resume):",
               f"vdinv run {scene_arg} --printer {shlex.quote(printer)} --out {out}")
    some = [s for s in run.config.get("stages", STAGES) if s != "report"]
    if some != list(RUN_STAGES):  # `vdinv run` runs them all: the recorded command is the reproduction
        notes.append(f"This run ran the stages {', '.join(some)} only (a sweep's or suite's job): vdinv run would "
                     "run every stage, so the recorded command is the one that reproduces it.")
        spelled = ()
    return (("# as recorded, from the folder it ran in:", run.config["command"], *spelled,
             "# redraw this report:", f"vdinv report {out}"), notes)


def _shown(path: Path) -> str:
    """``path`` as a command line shows it: relative to the working folder when under it (a report
    redrawn in a clone of the repository names its own files), else absolute."""
    path = path.resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def reproduce_blocks(run: Run) -> list:
    """The commands of :func:`commands` and their notes."""
    lines, notes = commands(run)
    return [Heading("Reproduce"), Code(lines), *(Text(n, "note") for n in notes)]


def version_blocks(run: Run) -> list:
    """vdinv, Mitsuba, Dr.Jit, the variant, libLLVM and the seeds, from config.json."""
    rows = [(name, ", ".join(f"{k} {v}" for k, v in value.items()) if isinstance(value, dict) else str(value))
            for name, value in run.config["versions"].items()]
    rows += [(f"seed ({name})", str(seed)) for name, seed in run.config["seeds"].items()]
    return [Heading("Versions"), Table(("component", "version"), tuple(rows))]


def document(run: Run, summary: dict) -> list:
    """The whole report, in order."""
    scene = run.config["scene"]
    head = [Text(f"Scene {scene['name']}" + (f" ({scene['description']})" if scene["description"] else "")
                 + f", printer {summary['printer']}, run key {summary['key'][:12]}."),
            verdict_text(run)]
    if summary["missing"]:
        head.append(Text("Missing: " + "; ".join(f"{s} ({summary['stages'][s]})" for s in summary["missing"]) + ".",
                         "note"))
    return [*head, *view_blocks(run), *gallery_blocks(run), *convergence_blocks(run), *printability_blocks(run),
            *fidelity_blocks(run, summary), *stage_blocks(summary), *reproduce_blocks(run), *version_blocks(run)]


def write_report(run_dir: Path) -> None:
    """Write ``index.html``, ``report.md``, ``metrics.json`` and ``figures/`` into the run folder
    ``run_dir``, from its saved results; :class:`InputError` naming the path when it is not a run
    folder."""
    run = load_run(run_dir)
    try:
        summary = summarise(run)  # the saved results read and checked before anything of the report goes
        withdraw(run.dir / "metrics.json", "index.html", "report.md")  # the summary and pages go last, together
        draw_figures(run)
        blocks = document(run, summary)
    except (KeyError, TypeError, IndexError, ValueError) as err:
        raise damaged(run_dir, err) from None
    title = f"vdinv run: {summary['scene']} on {summary['printer']}"
    with file_set() as stage:
        stage(run.dir / "report.md", lambda tmp: tmp.write_text(to_markdown(title, blocks), encoding="utf-8"))
        stage(run.dir / "index.html", lambda tmp: tmp.write_text(to_html(title, blocks), encoding="utf-8"))
        stage(run.dir / "metrics.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8"))
