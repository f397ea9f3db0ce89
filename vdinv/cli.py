"""The ``vdinv`` command. Bad input: one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import shlex
import signal
import sys
import threading
import tempfile
from pathlib import Path

from vdinv import __version__
from vdinv.errors import InputError, check_number
from vdinv.materials import DIFFERENTIABLE_TIER, TIERS
from vdinv.mitsuba_env import MitsubaUnavailable
from vdinv.printers import DEFAULT_PRINTER

DESCRIPTION = ("Designs 3D-printable surfaces whose colour changes with the viewing direction, checks them in "
               "Mitsuba and fine-tunes them. Bad input: one line on stderr and exit code 2, never a traceback.")
DEFAULT_SCENE = "figure1-rgb.toml"
MAX_BORDER_MM = 1e4  # a frame 10 m wide fits no printer; wider ones are typos (and print as 300-digit sizes)
RESUMED_BY_RERUN = ("run", "sweep", "suite", "ablation")  # they keep what they finished and skip it when rerun
SCHEDULER_HELP = ("run on Dask instead of local processes: tcp://HOST:PORT, a running scheduler (its workers need "
                  "vdinv and DIR on a shared file system); local:N, a LocalCluster of N workers on loopback; "
                  "the dashboard's address is printed")


def _ablation(args: argparse.Namespace) -> int:
    from concurrent.futures import BrokenExecutor

    from tqdm import tqdm

    from vdinv.ablation import AblationSetup, cells, load_setup, run_grid
    from vdinv.ablation_report import withdraw_report, write_report
    from vdinv.sweep import POOL_RESTARTS, backend

    setup = load_setup(args.setup) if args.setup else AblationSetup()
    if args.quick:
        setup = setup.quick()
    out = Path(args.out).resolve()  # the workers, on a cluster, write the cells there too
    bar = lambda it: tqdm(it, total=sum(1 for _ in cells()), desc="ablation", unit="cell", file=sys.stderr)  # noqa: E731
    try:
        with backend(args.workers, args.scheduler) as where:
            serial = args.workers == 1 and args.scheduler is None
            if not serial:
                print(f"ablation: on {where.description}", file=sys.stderr)
            withdraw_report(out)  # the cells may be another setup's: no report until this one's is written
            results = run_grid(setup, cache=out / "cells", new_executor=None if serial else where.new_executor,
                               restarts=POOL_RESTARTS, progress=bar)
    except BrokenExecutor:
        print(f"vdinv ablation: a worker process died {POOL_RESTARTS + 1} times; the finished cells are kept in "
              f"{out / 'cells'}: rerun the same command to go on from them", file=sys.stderr)
        return 1
    write_report(out, setup, results, "vdinv " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    figures = len({(r.record["left"], r.record["right"]) for r in results})
    print(f"wrote {out / 'ablation.md'}, {out / 'ablation.json'} and {figures} figures")
    return 0


def _run_sweep(spec, args: argparse.Namespace) -> int:
    from vdinv.sweep import main as sweep

    return sweep(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                 command="vdinv " + " ".join(shlex.quote(a) for a in sys.argv[1:]))


def _sweep(args: argparse.Namespace) -> int:
    from vdinv.sweep import load_sweep

    return _run_sweep(load_sweep(args.sweep), args)


def _suite(args: argparse.Namespace) -> int:
    from vdinv.sweep import suite_spec

    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    # a profile path is the command line's, relative to where it runs, as every --printer is
    printers = () if args.printer is None else (
        str(Path(args.printer).resolve()) if args.printer.endswith(".toml") else args.printer,)
    if args.out is None:
        args.out = str(Path("runs") / "suite" / (Path(args.folder).resolve().name or "root"))
        check_out_dir(args.out)
    try:
        return _run_sweep(suite_spec(args.folder, printers=printers, stages=stages), args)
    except InputError as err:  # the suite's flags stand for a sweep file's keys (``printers: FILE: key`` too)
        for key, flag in (("stages", "--stages"), ("printers", "--printer")):
            if err.field == key or err.field.startswith(key + ":"):
                raise InputError(flag + err.field[len(key):], err.message) from None
        raise


def _scene_file(path: str | None) -> Path:
    """The scene file a SCENE argument names: ``path``, or the packaged default scene."""
    from vdinv.scenes import packaged_scene

    return Path(path) if path is not None else packaged_scene(DEFAULT_SCENE)


def _scene(path: str | None):
    from vdinv.scenes import load_scene

    return load_scene(_scene_file(path))


def _print_metrics(metrics: dict, out: Path) -> None:
    print("view  mean dE00  p95 dE00  max dE00  >3")
    for v in metrics["views"]:
        d = v["delta_e_2000"]
        print(f"{v['index']:>4}  {d['mean']:9.2f}  {d['p95']:8.2f}  {d['max']:8.2f}  {100 * d['frac_over_3']:3.0f}%")
    o = metrics["overall"]
    print(f"mean {o['mean_delta_e_2000']:.2f}, worst view {o['worst_view_mean_delta_e_2000']:.2f}; wrote {out}")


def _no_checkpoint(args: argparse.Namespace, name: str) -> None:
    """Say so when ``--resume`` finds no checkpoint ``name`` in ``--out``: the run starts afresh.
    Records ``name`` for :func:`_after_interrupt`."""
    args.checkpoint = Path(args.out) / name
    args.checkpoint_stamp = _stamp(args.checkpoint)
    if args.resume and not args.checkpoint.is_file():
        print(f"--resume: no {name} in {args.out}; starting from the beginning")


def _stamp(path: Path) -> tuple[int, int, int] | None:
    """Which file ``path`` is now (inode, modification time, size), None where there is none: a
    checkpoint that a run saved (atomically, so as a new file) has another stamp."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns, st.st_size


def _design(args: argparse.Namespace) -> int:
    from vdinv.design_stage import CHECKPOINT, design
    from vdinv.optimize import MAX_STEPS

    scene = _scene(args.scene)
    steps = None if args.steps is None else int(check_number("--steps", args.steps, 1, MAX_STEPS, integer=True))
    out = Path(args.out)
    _no_checkpoint(args, CHECKPOINT)
    _, metrics = design(scene, out, resume=args.resume, steps=steps)
    _print_metrics(metrics, out)
    return 0


def _predict(args: argparse.Namespace) -> int:
    from vdinv.predict_stage import predict
    from vdinv.steps import Step

    scene = _scene(args.scene)
    step = Step(name=args.step, tau_mm=scene.render.tau_mm) if args.step else None
    out = Path(args.out)
    _print_metrics(predict(scene, _design_for(args.design, scene), out, step), out)
    return 0


def _stamped_out(args: argparse.Namespace, folder: Path, key: str) -> Path:
    """``--out``, or when not given ``folder/<timestamp>-<key's first 8 characters>``, checked as
    ``--out`` is."""
    import time

    if args.out:
        return Path(args.out)
    out = folder / f"{time.strftime('%Y%m%d-%H%M%S')}-{key[:8]}"
    check_out_dir(str(out))
    return out


def _run(args: argparse.Namespace) -> int:
    from vdinv.run_stage import run, run_key

    scene = _scene(args.scene)
    printer = _printer_of(args, scene)
    out = _stamped_out(args, Path("runs") / scene.name, run_key(scene, printer))
    if not args.out:  # a rerun without --out would start a new folder: the interrupt says which to give
        args.chosen_out = out
    result = run(scene, printer, out, command="vdinv " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
                 scene_file=_scene_file(args.scene).resolve())
    for stage, state in result["stages"].items():
        print(f"{stage:<13} {state}")
    verdict = ("unprintable on " + printer.name if not result["printable"] else
               "fidelity check " + ("PASS" if result["pass"] else "FAIL"))
    print(f"{verdict}; report: {out / 'index.html'}")
    return 0 if result["printable"] and (result["pass"] or not args.fail_on_check) else 1


def _design_path(path: str) -> Path:
    """A design file, or the design of a folder: ``DIR/design.npz`` (``vdinv design``), else the
    analytic design of a ``vdinv run`` folder, ``DIR/design/design.npz``."""
    p = Path(path)
    if not p.is_dir():
        return p
    run_design = p / "design" / "design.npz"
    return run_design if not (p / "design.npz").exists() and run_design.exists() else p / "design.npz"


def _design_for(path: str, scene):
    """The design of DESIGN_OR_RUN_DIR ``path`` (:func:`_design_path`), checked against ``scene``'s
    grid; a mismatch names the file."""
    from vdinv.designs import load
    from vdinv.predict_stage import check_fits

    file = _design_path(path)
    design = load(file)
    check_fits(design, scene, str(file))
    return design


def _noise_goal(max_noise: float) -> str:
    """What the check's summary line says of ``check.max_noise``."""
    return f", each view rendered with more samples until it is at most {max_noise:g}" if max_noise else ""


def _check(args: argparse.Namespace) -> int:
    from vdinv.check_stage import check, noise_note, samples_text, settings_for
    from vdinv.scenes import MAX_CHECK_SPP

    scene = _scene(args.scene)
    spp = None if args.spp is None else int(check_number("--spp", args.spp, 1, MAX_CHECK_SPP, integer=True))
    max_noise = None if args.max_noise is None else float(check_number("--max-noise", args.max_noise, 0.0))
    settings = settings_for(scene, tier=args.tier, spp=spp, max_noise=max_noise)
    out = Path(args.out)
    result = check(scene, _design_for(args.design, scene), _printer_of(args, scene), settings, out)
    print(f"{'view':>4}  {'target-render':>13}  {'p95':>6}  {'target-analytic':>15}  {'analytic-render':>15}  "
          f"{'noise':>5}  {'spp':>5}  verdict")
    for v in result["views"]:
        noise = "-" if v["render_noise"] is None else f"{v['render_noise']['mean']:.2f}"
        print(f"{v['index']:>4}  {v['target_vs_render']['mean']:13.2f}  {v['target_vs_render']['p95']:6.2f}  "
              f"{v['target_vs_analytic']['mean']:15.2f}  {v['analytic_vs_render']['mean']:15.2f}  {noise:>5}  "
              f"{v['spp']:>5}  {'pass' if v['pass'] else 'FAIL'}")
    print(f"{'PASS' if result['pass'] else 'FAIL'} (mean CIEDE2000 <= {settings.max_mean_delta_e:g} and p95 <= "
          f"{settings.max_p95_delta_e:g} per view; {settings.tier} tier, {samples_text(result)}, "
          f"{result['seconds']:.1f} s; noise: CIEDE2000 "
          f"between the renders of alternate passes{_noise_goal(settings.max_noise)}); wrote {out / 'check.json'}")
    note = noise_note(result, "--spp", "--max-noise")
    if note:
        print(f"note: {note}")
    return 0 if result["pass"] else 1


def _finetune(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from vdinv.finetune_stage import CHECKPOINT, finetune
    from vdinv.scenes import MAX_CHECK_SPP

    scene = _scene(args.scene)
    if args.iterations is not None:
        iterations = int(check_number("--iterations", args.iterations, 1, 100_000, integer=True))
        scene = replace(scene, finetune=replace(scene.finetune, iterations=iterations,
                                                color_iterations=min(scene.finetune.color_iterations, iterations)))
    spp = None if args.check_spp is None else int(check_number("--check-spp", args.check_spp, 1, MAX_CHECK_SPP,
                                                               integer=True))
    out = Path(args.out)
    design = _design_for(args.design, scene)
    if out.resolve() == _design_path(args.design).resolve().parent:
        raise InputError("--out", f"{out} holds the design being fine-tuned, and fine-tuning writes its refined "
                                  "design.npz there: give another folder")
    _no_checkpoint(args, CHECKPOINT)
    try:
        result = finetune(scene, design, _printer_of(args, scene), out, check_spp=spp, resume=args.resume)
    except InputError as err:  # what is wrong with the design names its file
        raise err.renamed("design", str(_design_path(args.design))) from None
    print("view  before mean dE00  after mean dE00  change")
    for v in result["views"]:
        b, a = v["before"]["mean"], v["after"]["mean"]
        print(f"{v['index']:>4}  {b:16.2f}  {a:15.2f}  {_change(b, a):>6}")
    mb = np.mean([v["before"]["mean"] for v in result["views"]])
    ma = np.mean([v["after"]["mean"] for v in result["views"]])
    print(f"mean {mb:.2f} -> {ma:.2f} ({_change(mb, ma)}) in {result['seconds']:.0f} s; "
          f"fidelity check after fine-tuning {'PASS' if result['pass'] else 'FAIL'}; wrote {out}")
    return 0 if result["pass"] or not args.fail_on_check else 1


def _change(before: float, after: float) -> str:
    """The relative change of a score, in percent (none from a perfect score of 0)."""
    return f"{100 * (after - before) / before:+.0f}%" if before > 0 else "n/a"


def _report(args: argparse.Namespace) -> int:
    from vdinv.io import folder_lock
    from vdinv.report import write_report

    out = Path(args.run_dir)
    # a run writing there holds the lock (and redraws the report when it ends); a missing folder is write_report's error
    with folder_lock(out, "vdinv run or vdinv report") if out.is_dir() else contextlib.nullcontext():
        write_report(out)
    print(f"wrote {out / 'index.html'}, {out / 'report.md'} and {out / 'metrics.json'}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from vdinv.compare import compare
    from vdinv.config import digest

    pair = digest(*(str(Path(r).resolve()) for r in (args.run_a, args.run_b)))
    out = _stamped_out(args, Path("runs") / "compare", pair)
    result = compare(Path(args.run_a), Path(args.run_b), out)
    print("view  A mean dE00  B mean dE00   B - A")
    for v in result["views"]:
        print(f"{v['index']:>4}  {v['a_mean_delta_e']:11.2f}  {v['b_mean_delta_e']:11.2f}  {v['difference']:+6.2f}")
    o = result["overall"]
    print(f"mean  {o['a_mean_delta_e']:11.2f}  {o['b_mean_delta_e']:11.2f}  {o['difference']:+6.2f}; "
          f"wrote {out / 'compare.png'}, {out / 'compare.md'} and {out / 'compare.json'}")
    return 0


def _doctor(args: argparse.Namespace) -> int:
    from vdinv.mitsuba_env import doctor

    ok, lines = doctor()
    print("\n".join(lines))
    return 0 if ok else 1


def _printers(args: argparse.Namespace) -> int:
    from vdinv.printers import load_printer, shipped_printers

    if not args.details:
        print("\n".join(shipped_printers()))
        return 0
    print("| name | technology | xy mm | layer mm | min feature mm | max height mm | base mm | bleed mm | "
          "roughness | ior | palette |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for p in map(load_printer, shipped_printers()):  # loading checks each profile
        print(f"| {p.name} | {p.technology} | {p.xy_addressability_mm:g} | {p.layer_height_mm:g} | "
              f"{p.min_feature_mm:g} | {p.max_height_mm:g} | {p.base_thickness_mm:g} | {p.lateral_bleed_mm:g} | "
              f"{p.surface.roughness:g} | {p.surface.ior:g} | {', '.join(p.palette)} |")
    return 0


def _printability(args: argparse.Namespace) -> int:
    from vdinv.designs import load
    from vdinv.printability import check
    from vdinv.printers import load_printer

    printer = load_printer(args.printer)
    try:
        findings = check(load(_design_path(args.design)), printer,
                         border_mm=check_number("--border-mm", args.border_mm, 0.0, MAX_BORDER_MM))
    except InputError as err:
        raise err.renamed("border_mm", "--border-mm") from None
    for f in findings:
        print(f"{f.label:>7}  {f.check:<15} {f.message}")
    unprintable = any(f.fatal for f in findings)
    print(f"{'unprintable' if unprintable else 'printable'} on {printer.name}")
    return 1 if unprintable else 0


def _export(args: argparse.Namespace) -> int:
    from vdinv.designs import load
    from vdinv.exports import export
    from vdinv.printers import load_printer

    try:
        paths = export(load(_design_path(args.design)), load_printer(args.printer), args.format, Path(args.out),
                       border_mm=check_number("--border-mm", args.border_mm, 0.0, MAX_BORDER_MM))
    except InputError as err:  # a frame too narrow or too wide for the printer: the flag gave it
        raise err.renamed("border_mm", "--border-mm") from None
    for path in paths:
        print(f"wrote {path}")
    return 0


def _bounds(args: argparse.Namespace) -> int:
    from vdinv.bounds_stage import scene_bounds
    from vdinv.io import write_json
    from vdinv.predict_stage import check_framing

    scene = _scene(args.scene)
    check_framing(scene)  # a view that sees nothing of the grid bounds nothing, as the design stage refuses it
    heights = None
    if args.design:
        heights = _design_for(args.design, scene).heights
        if heights.max() > scene.grid.max_height_mm:  # every bound takes heights within the grid's
            raise InputError(str(args.design), f"bars up to {heights.max():.4g} mm, and the bounds hold for bars "
                                               f"within the scene's grid.max_height_mm ({scene.grid.max_height_mm:g} "
                                               "mm): give a design of this scene's heights")
    result = scene_bounds(scene, heights, progress=True)
    print("view  least top share")
    for v in result["views"]:
        print(f"{v['index']:>4}  {'-' if v['top_fraction'] is None else format(v['top_fraction'], '.4f')}")
    print("pair                  views  shared top share  bound on the worse view"
          + ("  design's shares" if heights is not None else ""))
    for p in result["pairs"]:
        shares = " / ".join(f"{s:.4f}" for s in p.get("design_shared_top_shares", []))
        share = "-" if p["top_fraction"] is None else f"{p['top_fraction']:.4f}"
        print(f"{p['kind']:<20}  {p['views'][0]}, {p['views'][1]}  {share:>16}  {p['bound']:23.2f}  {shares}")
    if not result["pairs"]:
        print("no pair of views is covered (orthographic views at multiples of 90 degrees, or perspective views at "
              "azimuths 0 and 180 with their eyes at one height, with solid targets)")
    if args.out:
        write_json(Path(args.out) / "bounds.json", result)
        print(f"wrote {Path(args.out) / 'bounds.json'}")
    return 0


def _printer_option(p: argparse.ArgumentParser) -> None:
    """``--printer`` of the commands with scenes, which default to each scene's ``design.printer``
    (gamut mode)."""
    p.add_argument("--printer", default=None, metavar="NAME",
                   help=f"shipped profile name or a profile .toml (default: the scene's design.printer, else "
                        f"{DEFAULT_PRINTER})")


def _printer_of(args: argparse.Namespace, scene):
    """The profile of a command with a scene: ``--printer``, else the scene's own (:meth:`Scene.printer`)."""
    from vdinv.printers import load_printer

    return load_printer(args.printer or scene.printer())


def _workers_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="local worker processes (default: the number of cores)")


def _sweep_options(p: argparse.ArgumentParser, default_out: str | None = None) -> None:
    """--out (required unless ``default_out`` names the default's help), --workers and --scheduler."""
    default = f"; default: {default_out}" if default_out else ""
    p.add_argument("--out", required=default_out is None, metavar="DIR",
                   help=f"output folder (rerun with the same DIR to resume{default})")
    _workers_option(p)
    p.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)


DESIGN_HELP = "design.npz, or a folder holding one (a vdinv run folder: its design/design.npz)"


def _design_and_scene(p: argparse.ArgumentParser) -> None:
    p.add_argument("design", metavar="DESIGN_OR_RUN_DIR", help=DESIGN_HELP)
    p.add_argument("scene", metavar="SCENE", help="scene file (TOML)")


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (the usage block stays with ``--help``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _after_interrupt(args: argparse.Namespace) -> str:
    """What to do after Ctrl-C: how this command continues where it stopped, if it can."""
    if getattr(args, "chosen_out", None) is not None:
        return f"rerun it with --out {shlex.quote(str(args.chosen_out))} to resume"
    if hasattr(args, "resume"):
        checkpoint = getattr(args, "checkpoint", None)
        now = None if checkpoint is None else _stamp(checkpoint)
        # a checkpoint this run saved, or the one it resumed from; not another run's left in --out
        if now is not None and (args.resume or now != args.checkpoint_stamp):
            return "rerun it with --resume to continue from its last checkpoint"
        return "it stopped before its first checkpoint: rerun the same command to start again"
    if args.command in RESUMED_BY_RERUN:
        return "rerun the same command to resume"
    return "rerun the same command"


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vdinv", description=DESCRIPTION)
    p.add_argument("--version", action="version", version=f"vdinv {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    a = sub.add_parser("ablation", help="reproduce the seed's 2D ablation grid (5 target pairs x 2 inits x 7 configs)",
                       description="Reproduce the seed's 2D ablation: writes DIR/ablation.json, DIR/ablation.md and one "
                                   "figure per row. Finished cells are kept in DIR/cells and reused when rerun.")
    a.add_argument("--out", required=True, metavar="DIR", help="output folder")
    a.add_argument("--quick", action="store_true", help="small, fast version of the grid (for tests)")
    a.add_argument("--setup", metavar="FILE", help="TOML file of the setup (default: the built-in one, "
                                                   "as in scenes/ablation-2d.toml)")
    _workers_option(a)
    a.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    a.set_defaults(run=_ablation)

    w = sub.add_parser("sweep", help="run a sweep file: staged runs over scenes x settings x printers x tiers x seeds",
                       description="Run every job of SWEEP, a TOML file naming scenes (paths or globs relative to it), "
                                   "printers, tiers (check.tier), seeds (design.seed), the stages and a [grid] of "
                                   "dotted scene keys with their values (see vdinv.sweep); each job is a staged run "
                                   "in DIR/jobs/<id>/. Writes DIR/summary.json, DIR/summary.md and DIR/index.html "
                                   "(a table and heat maps, linking each job's report). Complete jobs are skipped "
                                   "when rerun, so a killed sweep resumes. Exit code 0 when every job ran, 1 when "
                                   "one failed, 2 on bad input.")
    w.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML)")
    _sweep_options(w)
    w.set_defaults(run=_sweep)

    t = sub.add_parser("suite", help="run every scene of a folder with its check (a sweep over the scenes)",
                       description="Run every scene file of FOLDER (*.toml with [[views]]) with its own settings "
                                   "through design, printability, export and the Mitsuba check (by default): a sweep "
                                   "over the scenes, with the outputs, resumption and exit codes of `vdinv sweep`.")
    t.add_argument("folder", metavar="FOLDER", nargs="?", default="scenes",
                   help="folder of scene files (default: scenes)")
    _printer_option(t)
    t.add_argument("--stages", default="design,printability,export,check", metavar="LIST",
                   help="comma-separated stages (default: design,printability,export,check; the report always runs)")
    _sweep_options(t, default_out="runs/suite/<FOLDER's name>")
    t.set_defaults(run=_suite)

    d = sub.add_parser("design", help="design a heightfield for a scene with the analytic model",
                       description="Optimise a design for SCENE; writes DIR/design.npz, DIR/views/view_{i}_target.exr "
                                   "and view_{i}_predicted.exr (with PNG previews) and DIR/metrics.json.")
    d.add_argument("scene", metavar="SCENE", help="scene file (TOML)")
    d.add_argument("--out", required=True, metavar="DIR", help="output folder")
    d.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.npz")
    d.add_argument("--steps", type=int, metavar="N", help="optimisation steps (default: the scene's)")
    d.set_defaults(run=_design)

    n = sub.add_parser("bounds", help="what the bar geometry lets any design of a scene reach: lower bounds per view pair",
                       description="Lower bounds on the views' mean CIEDE2000 (resolved pixels, per-face colours) "
                                   "that the geometry of square bars imposes on every design of SCENE: the least top "
                                   "share per view, and for pairs of orthographic views (an oblique view and one "
                                   "straight down; two views from opposite sides) and of perspective views (at "
                                   "azimuths 0 and 180, eyes at one height) the least score of the worse view. "
                                   "With --design, also the share its tops seen by both opposite views take. "
                                   "Writes DIR/bounds.json with --out.")
    n.add_argument("scene", metavar="SCENE", nargs="?", help="scene file (TOML; default: the built-in Figure 1 scene)")
    n.add_argument("--design", metavar="DESIGN_OR_RUN_DIR", help="a design of the scene (design.npz or its folder)")
    n.add_argument("--out", metavar="DIR", help="write DIR/bounds.json")
    n.set_defaults(run=_bounds)

    r = sub.add_parser("predict", help="render a design with the analytic model and score it",
                       description="Render the design for SCENE's views; writes the same views/ files and metrics.json.")
    _design_and_scene(r)
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    r.add_argument("--step", choices=["hard", "logistic", "box"], help="step function (default: the scene's)")
    r.set_defaults(run=_predict)

    u = sub.add_parser("run", help="run a scene end to end: design, printability, export, check, finetune, report",
                       description="Run SCENE (default: the built-in Figure 1 scene) end to end: design with the "
                                   "analytic model, printability, export, the Mitsuba fidelity check, fine-tuning "
                                   "(with its check), oblique renders and the report (DIR/index.html, report.md, "
                                   "metrics.json). Rerun with the same --out to resume from the last finished stage. "
                                   "Exit code 0 when every stage ran (the fidelity verdict is in the report; with "
                                   "--fail-on-check, 1 when it is FAIL), 1 when the design is unprintable on the "
                                   "printer, 2 on bad input.")
    u.add_argument("scene", metavar="SCENE", nargs="?", help="scene file (default: the Figure 1 demo scene)")
    _printer_option(u)
    u.add_argument("--out", metavar="DIR", help="output folder (default: runs/<scene>/<timestamp>-<hash>/)")
    u.add_argument("--fail-on-check", action="store_true",
                   help="exit with code 1 when the fidelity check fails, as `vdinv check` does (for scripts)")
    u.set_defaults(run=_run)

    c = sub.add_parser("check", help="pre-print fidelity check: render in Mitsuba with the printer material model and score",
                       description="Render the printable DESIGN in Mitsuba for SCENE's views and score it in CIEDE2000 "
                                   "against the targets and the analytic model. Writes DIR/views/view_{i}_render.exr, "
                                   "view_{i}_delta_e.exr, view_{i}_mask.png (the object's pixels; and previews, the "
                                   "analytic and gamut-mapped images) and DIR/check.json. Exit code 0 when every view "
                                   "passes, 1 when one fails, 2 on bad input.")
    _design_and_scene(c)
    _printer_option(c)
    c.add_argument("--tier", choices=TIERS, help="material model (default: the scene's, surface); volume renders "
                                                 "subsurface scattering, about 8 to 90 times slower than surface")
    c.add_argument("--spp", type=int, metavar="N", help="samples per pixel (default: the scene's, 64)")
    c.add_argument("--max-noise", type=float, metavar="X",
                   help="render each view again with more samples until its noise (the mean CIEDE2000 between "
                        "the renders of alternate passes) is at most X (default: the scene's check.max_noise; "
                        "0: off)")
    c.add_argument("--out", required=True, metavar="DIR", help="output folder")
    c.set_defaults(run=_check)

    f = sub.add_parser("finetune", help="fine-tune a design by differentiable rendering in Mitsuba",
                       description="Optimise DESIGN against SCENE's targets under the printer material model "
                                   "(surface tier): colours with prb, then heights too (through the analytic visibility "
                                   "Jacobian, or direct_projective with finetune.height_gradient), kept "
                                   "printable. Writes DIR/design.npz, DIR/mesh/, DIR/before/ and DIR/after/ (fidelity "
                                   "checks), DIR/finetune.json, DIR/history.json and DIR/convergence.png. Exit code 0 when it "
                                   "finished (with --fail-on-check, 1 when the check after it fails), 2 on bad input.")
    _design_and_scene(f)
    _printer_option(f)
    f.add_argument("--tier", choices=[DIFFERENTIABLE_TIER], default=DIFFERENTIABLE_TIER,
                   help=f"material model (only {DIFFERENTIABLE_TIER} so far: the tier fine-tuning differentiates)")
    f.add_argument("--iterations", type=int, metavar="N", help="Adam iterations (default: the scene's [finetune])")
    f.add_argument("--check-spp", type=int, metavar="N", help="samples per pixel of the before/after checks "
                                                              "(default: the scene's [check] spp)")
    f.add_argument("--resume", action="store_true",
                   help="continue from DIR/finetune_checkpoint.npz; with a larger --iterations, extend a finished run")
    f.add_argument("--fail-on-check", action="store_true",
                   help="exit with code 1 when the fidelity check after fine-tuning fails, as `vdinv check` does")
    f.add_argument("--out", required=True, metavar="DIR", help="output folder")
    f.set_defaults(run=_finetune)

    g = sub.add_parser("report", help="redraw the report of a run folder from its saved results",
                       description="Redraw RUN_DIR/index.html, report.md, metrics.json and figures/ from the run's "
                                   "saved results (nothing is designed or rendered again); stages the run lacks are "
                                   "named in the report. Exit code 2 when RUN_DIR is not a run folder.")
    g.add_argument("run_dir", metavar="RUN_DIR", help="a run folder made by `vdinv run`")
    g.set_defaults(run=_report)

    m = sub.add_parser("compare", help="compare two runs side by side: renders, CIEDE2000 maps and a table",
                       description="Compare the fidelity checks of RUN_A and RUN_B view by view: DIR/compare.png "
                                   "(each one's Mitsuba render and CIEDE2000 map against the target), DIR/compare.md "
                                   "and DIR/compare.json (mean CIEDE2000 of A and B per view and B - A). A run folder "
                                   "gives its verdict check (finetune/after, else check); a check folder (holding "
                                   "check.json, e.g. RUN/check) gives itself. Exit code 2 when the two have different "
                                   "numbers of views or one has no check.")
    m.add_argument("run_a", metavar="RUN_A", help="run folder, or a check folder")
    m.add_argument("run_b", metavar="RUN_B", help="run folder, or a check folder")
    m.add_argument("--out", metavar="DIR", help="output folder (default: runs/compare/<timestamp>-<hash of the two "
                                                "folders>/)")
    m.set_defaults(run=_compare)

    o = sub.add_parser("doctor", help="check that Mitsuba and Dr.Jit can run here, and say what to install",
                       description="Report the libLLVM found for Dr.Jit, the Mitsuba variant, and a test render; "
                                   "exit code 1 when Mitsuba cannot run.")
    o.set_defaults(run=_doctor)

    q = sub.add_parser("printers", help="list the shipped printer profiles, one per line",
                       description="List the printer profiles shipped with vdinv by name, one per line; with "
                                   "--details, a table of each profile's limits and material (lengths in mm).")
    q.add_argument("--details", action="store_true",
                   help="a table: technology, addressability, layer, smallest feature, tallest bar, base plate, "
                        "lateral bleed, surface GGX roughness (alpha) and ior, palette")
    q.set_defaults(run=_printers)

    b = sub.add_parser("printability", help="check a design against a printer profile",
                       description="List each printability finding (height, build volume, feature size, "
                                   "addressability, layers, gamut); exit code 1 when the design is unprintable.")
    b.add_argument("design", metavar="DESIGN_OR_RUN_DIR", help=DESIGN_HELP)
    b.add_argument("--printer", required=True, metavar="NAME", help="shipped profile name or a profile .toml")
    b.add_argument("--border-mm", type=float, default=0.0, metavar="MM",
                   help="width of the frame that export --border-mm would add around the grid (default: 0, none)")
    b.set_defaults(run=_printability)

    e = sub.add_parser("export", help="write the printable mesh of a design",
                       description="Write DIR/design.FORMAT: the closed coloured mesh with heights snapped to the "
                                   "printer's layers on its base plate. An unprintable design is refused (exit 2) "
                                   "and nothing is written. Formats: 3mf (design.3mf: sRGB colour group; design-texture.3mf: "
                                   "sRGB PNG texture), obj (design.obj + design.mtl + design.png: sRGB texture atlas; "
                                   "design-palette.obj + design-palette.mtl: one material per printer palette colour, "
                                   "nearest by CIEDE2000, Kd sRGB-encoded), wrl (design.wrl: VRML 2.0, one sRGB colour "
                                   "per face, for PolyJet software), ply (sRGB face colours), glb (a matte material "
                                   "textured by the sRGB atlas; metres, +y up, as glTF defines). Coordinates "
                                   "in mm, z up, in the others.")
    e.add_argument("design", metavar="DESIGN_OR_RUN_DIR", help=DESIGN_HELP)
    e.add_argument("--printer", required=True, metavar="NAME", help="shipped profile name or a profile .toml")
    e.add_argument("--format", required=True, metavar="FORMAT", help="3mf, obj, wrl, ply or glb")
    e.add_argument("--border-mm", type=float, default=0.0, metavar="MM",
                   help="width of a raised frame around the grid, in the base colour, as tall as the tallest bar "
                        "(default: 0, none)")
    e.add_argument("--out", required=True, metavar="DIR", help="output folder")
    e.set_defaults(run=_export)
    return p


EXIT_INTERNAL = 3  # an error in vdinv itself, not in the input (1 stays a failed check)


def check_out_dir(path: str | None) -> None:
    """Refuse an ``--out`` that cannot become a folder before any work starts: an existing file, a
    path under a file, or one under a folder where no file can be made (permissions, a read-only or
    virtual file system such as /proc): an anonymous file is made and dropped in the nearest folder
    that exists, and nothing is left behind."""
    if path is None:
        return
    if not str(path).strip():
        raise InputError("--out", "empty; give a folder")
    p = Path(path).absolute()
    existing = next(q for q in (p, *p.parents) if q.exists())
    if not existing.is_dir():
        raise InputError("--out", f"{existing} is an existing file; give a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as err:
        raise InputError("--out", f"cannot write into {existing}: making a file there failed "
                                  f"({err.strerror or type(err).__name__})") from None


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, ``docker stop``, a batch scheduler): the command stops as on Ctrl-C."""


_COMMAND_PID: list[int] = []  # the process whose SIGTERM stops the command (forked workers just end)


def _terminate(signum, frame) -> None:
    if os.getpid() in _COMMAND_PID:
        raise Terminated()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _interrupt_in(err: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM inside ``err``: Dr.Jit reraises one that lands in a render as a
    ``RuntimeError`` whose cause or context holds it."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return err
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return None


def _stopped(args: argparse.Namespace, interrupt: KeyboardInterrupt) -> int:
    """The one line and the exit code of a command stopped by Ctrl-C (130) or SIGTERM (143)."""
    how = "terminated" if isinstance(interrupt, Terminated) else "interrupted"
    sys.unraisablehook = lambda unraisable: None  # the interrupt's echoes from callbacks as the process ends
    print(f"\nvdinv {args.command}: {how}; {_after_interrupt(args)}", file=sys.stderr)
    return 143 if isinstance(interrupt, Terminated) else 130


REDELIVER_S = 0.05  # how long after an interrupt was lost in a callback it is sent again (once the callback returned)


def _redeliver(previous, unraisable) -> None:
    """``sys.unraisablehook`` while a command runs: an interrupt raised where Python cannot
    propagate it (in a callback from C, such as llvmlite's while numba compiles a kernel) would be
    printed and lost, and the command would run on. Its signal is sent again instead, from a timer
    (sent from here, it would land in this hook and be lost again), so that it stops the command
    where Python code runs next; anything else goes to ``previous``."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and os.getpid() in _COMMAND_PID:
        number = signal.SIGTERM if isinstance(unraisable.exc_value, Terminated) else signal.SIGINT
        timer = threading.Timer(REDELIVER_S, _send_again, (os.getpid(), number))
        timer.daemon = True
        timer.start()
        return
    previous(unraisable)


def _send_again(pid: int, number: int) -> None:
    """Signal ``number`` to this process ``pid`` if its command is still running (one that has
    returned in the meantime, as ``main`` called from a script or a test, is left alone)."""
    if pid in _COMMAND_PID:
        os.kill(pid, number)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    on_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if on_main_thread else None
    previous_hook = sys.unraisablehook
    hook = functools.partial(_redeliver, previous_hook)
    if on_main_thread:  # (a signal sent again lands in the main thread)
        sys.unraisablehook = hook
    _COMMAND_PID.append(os.getpid())
    try:
        return _main(args)
    finally:
        _COMMAND_PID.pop()
        if on_main_thread:
            signal.signal(signal.SIGTERM, previous)
        if sys.unraisablehook is hook:  # (a stopped command keeps the silent hook of _stopped)
            sys.unraisablehook = previous_hook


def _main(args: argparse.Namespace) -> int:
    import numpy as np

    try:
        check_out_dir(getattr(args, "out", None))
        # numpy's overflow and division warnings would break the one-line contract; what they warn of
        # is refused by the checks on the results (VDINV_DEBUG=1 shows them)
        with np.errstate(all="warn" if os.environ.get("VDINV_DEBUG") else "ignore"):
            return args.run(args)
    except InputError as err:
        print(f"vdinv {args.command}: error: {err}", file=sys.stderr)
        return 2
    except MitsubaUnavailable as err:
        print(f"vdinv {args.command}: error: Mitsuba cannot run here: {err} (see `vdinv doctor`)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        return _stopped(args, err)
    except OSError as err:  # the machine refused a read or a write (disk full, permissions)
        out = getattr(args, "out", None)
        under_out = out is not None and str(err.filename or "").startswith(str(Path(out)))
        print(f"vdinv {args.command}: error: {'--out: ' if under_out else ''}{err.filename or 'a file'}: "
              f"{err.strerror or err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 - one line instead of a traceback; VDINV_DEBUG=1 shows it
        interrupt = _interrupt_in(err)
        if interrupt is not None:
            return _stopped(args, interrupt)
        if os.environ.get("VDINV_DEBUG"):
            raise
        print(f"vdinv {args.command}: internal error: {type(err).__name__}: {err} (please report it with the command; "
              f"VDINV_DEBUG=1 shows the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
