"""Sweeps: many staged runs (:func:`vdinv.run_stage.run`) over a grid of scenes and settings, in
local worker processes or on a Dask cluster, resumable job by job.

A sweep file (TOML; its ``scenes`` and ``printers`` paths relative to it, paths among the
``[grid]`` values relative to each scene file, as if written there)::

    scenes = ["../scenes/figure1-rgb.toml", "../scenes/two-*.toml"]  # paths or globs (a glob takes
                                     # only the scene files it matches, those with [[views]])
    printers = ["polyjet-j850"]      # shipped names or profile .toml paths (default: each scene's
                                     # design.printer, else polyjet-j850)
    tiers = ["surface", "albedo"]    # check.tier
    seeds = [0, 1]                   # design.seed
    stages = ["design", "printability", "export", "check"]  # default: every stage of run_stage.STAGES

    [grid]                           # any dotted scene key (views by index), each with its values
    "design.optimizer.steps" = [200, 400]
    "design.config" = ["clamp", "subdivide+clamp+smooth"]
    "views.0.elevation_deg" = [30.0, 45.0]

The jobs are the product scenes x printers x every axis (``tiers`` and ``seeds`` are the axes
``check.tier`` and ``design.seed``); each is the staged run of its scene with the axes' values set
(:func:`override`, the keys of one table together; a table given as a value replaces the scene's
whole table, the keys it leaves out at their defaults, so ``"design.optimizer.steps"`` changes one
key and ``"views.0.target" = [{hex = "#ff0000"}]`` a whole target; an area-light scene that sets the light's keys
becomes an environment-lit one by ``"lighting" = [{kind = "environment"}]``, as those keys apply to area lights
alone). Every scene, key and value is checked when the sweep is resolved, before anything runs,
with the design stage's own checks of each job (:func:`vdinv.design_stage.prepare`: settings
against each other and the grid, the start, the target images): :class:`InputError` names the key.

Output ``DIR``:

- ``jobs/<id>/``: the job's run folder (its report ``index.html`` included); the id hashes the
  resolved scene (:meth:`vdinv.scenes.Scene.identity`: its target images' bytes included), the
  printer profile, the stages and vdinv's version and sources, as the run's own key does.
  ``job.json``, written atomically after everything else, holds the id (the configuration hash) and
  the job's record: a job whose ``job.json`` names its id and status ``done``, and whose stages are
  all still done (:func:`vdinv.run_stage.stage_done`), is complete and is skipped when the sweep is
  run again; any other job is (re)done, its finished stages reused through the run's own
  ``stage.json`` markers. ``error.txt`` holds a failed job's traceback (removed when it succeeds),
  ``started`` marks a job that a local worker is running.
- ``summary.json``, ``summary.md``, ``index.html`` and the heat maps (:mod:`vdinv.sweep_report`);
  the previous sweep's summary (all of these) is withdrawn before any job runs.

Record (one per job, in ``summary.json``)::

    {"id", "scene", "scene_file", "overrides": {key: value}, "printer", "tier", "seed", "stages",
     "status": "done" | "failed" | "skipped" (complete from an earlier run), "error": text | null,
     "printable", "pass", "seconds", "peak_rss_mb", "peak_rss_scope": "job" | "worker process",
     "worker": "host:pid", "metrics": {see job_metrics}}

``peak_rss_mb`` is the resident-set high-water mark of the worker process while it ran the job: on
Linux the mark is reset (``/proc/self/clear_refs``) when the job starts and read (``VmHWM``) when
it ends (scope ``job``); elsewhere it is ``resource.getrusage``'s maximum over the worker's whole
life (scope ``worker process``). A worker runs one job at a time (process pools, and the Dask
LocalCluster of ``local:N`` with one thread per worker); on an external Dask cluster whose workers
have several threads, concurrent jobs share the mark.

Where jobs run (:func:`backend`): local worker processes (``spawn``), a Dask scheduler
(``tcp://HOST:PORT``; its workers need vdinv installed and ``DIR`` on a shared file system) or a
Dask LocalCluster on loopback (``local:N``). Both speak :class:`concurrent.futures.Executor`, so
one loop (:func:`execute`) drives them. A worker that dies mid-job: Dask reschedules its job; a
local pool breaks, the jobs that had started (their ``started`` marker) each run again alone in
a fresh pool, so that the one that kills its worker is told from those beside it, and the jobs
that had not started go to a fresh pool together; a job that kills its worker alone
:data:`POOL_RESTARTS` + 1 times is recorded as failed.
"""

from __future__ import annotations

import glob
import itertools
import json
import multiprocessing
import os
import re
import resource
import socket
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import BrokenExecutor, Executor, Future, ProcessPoolExecutor, as_completed, wait
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from vdinv import __version__
from vdinv.colorimetry import overall
from vdinv.config import INTERNAL, digest, from_mapping, read_toml, source_digest, to_mapping
from vdinv.errors import InputError, check_choice, check_number
from vdinv.io import folder_lock, write_json, write_text
from vdinv.materials import TIERS
from vdinv.printers import Printer, load_printer, shipped_printers
from vdinv.run_stage import PRINTED_STAGES, STAGES, run, stage_done
from vdinv.scenes import Scene, load_scene, profile_path

SUITE_STAGES = ("design", "printability", "export", "check")
POOL_RESTARTS = 3
CONNECT_TIMEOUT_S = 30
MAX_WORKERS = 256  # local worker processes or LocalCluster workers: more is a typo on any one machine
SCHEDULER_FORMS = (f"tcp://HOST:PORT (a running Dask scheduler) or local:N (a Dask LocalCluster of N workers, "
                   f"1 to {MAX_WORKERS})")
AXIS_KEYS = {"tiers": "check.tier", "seeds": "design.seed"}


# ---- the sweep file -----------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A sweep: scene files (paths or globs relative to ``base_dir``), printers, the ``tiers`` and
    ``seeds`` axes, the ``grid`` of further axes (dotted scene key -> values) and the stages."""

    scenes: tuple[str, ...]
    grid: Mapping[str, tuple] = field(default_factory=dict)
    printers: tuple[str, ...] = ()  # none: each scene's own (design.printer, else the default profile)
    tiers: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()
    stages: tuple[str, ...] = STAGES
    base_dir: str = field(default=".", metadata={INTERNAL: True})  # the sweep file's folder

    def __post_init__(self) -> None:
        for name in ("scenes", "printers", "stages"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not (value or name == "printers") or \
                    not all(isinstance(v, str) and v for v in value):
                raise InputError(name, f"expected a non-empty array of non-empty strings, got {value!r}")
        for tier in self.tiers:
            check_choice("tiers", tier, TIERS)
        for seed in self.seeds:
            check_number("seeds", seed, 0, integer=True)
        for stage in self.stages:
            check_choice("stages", stage, STAGES)
        if "design" not in self.stages:
            raise InputError("stages", "must include design: every later stage reads the design")
        if not isinstance(self.grid, Mapping):
            raise InputError("grid", "expected a table of dotted scene keys, each with an array of values")
        for key, values in self.grid.items():
            if not isinstance(values, (list, tuple)) or not values:
                raise InputError(key, f"a [grid] key needs a non-empty array of values, got {values!r}")
        for name, key in AXIS_KEYS.items():
            if getattr(self, name) and key in self.grid:
                raise InputError(key, f"given twice: as {name} and in [grid]; keep one")
        object.__setattr__(self, "grid", MappingProxyType({k: tuple(v) for k, v in self.grid.items()}))
        object.__setattr__(self, "stages", tuple(s for s in STAGES if s in self.stages))

    @property
    def axes(self) -> tuple[tuple[str, tuple], ...]:
        """Every axis as (dotted scene key, values): the grid's, then tiers and seeds."""
        extra = tuple((key, getattr(self, name)) for name, key in AXIS_KEYS.items() if getattr(self, name))
        return tuple(self.grid.items()) + extra


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file (its scenes and values are checked by :func:`resolve`)."""
    data = read_toml(path)
    try:
        for name in ("printers", "tiers", "seeds"):  # an empty array given is a mistake, not "the default"
            if data.get(name) == []:
                raise InputError(name, "is an empty array: give at least one value, or leave the key out")
        spec = from_mapping(SweepSpec, data)
        if spec.base_dir != ".":
            raise InputError("base_dir", "is set from the sweep file's folder; leave it out")
    except InputError as err:
        raise err.within(f"{path}:") from None
    return replace(spec, base_dir=str(Path(path).resolve().parent))


def is_scene_file(path: Path) -> bool:
    """Whether a TOML file is a scene (it has ``[[views]]``), not another kind such as an ablation
    setup; a file that is not readable TOML at all, which could be a broken scene, is an error naming it."""
    return "views" in read_toml(path)


def suite_spec(folder: str | Path, *, printers: tuple[str, ...] = (),
               stages: tuple[str, ...] = SUITE_STAGES) -> SweepSpec:
    """The suite: every scene file in ``folder`` (``*.toml`` with ``[[views]]``), each with its
    own settings and check."""
    base = Path(folder).resolve()
    if not base.is_dir():
        raise InputError(str(folder), "a file, not a folder of scenes" if base.exists() else "no such folder")
    names = tuple(p.name for p in sorted(base.glob("*.toml")) if is_scene_file(p))
    if not names:
        raise InputError(str(folder), "holds no scene files (*.toml with [[views]])")
    return SweepSpec(scenes=names, printers=printers, stages=stages, base_dir=str(base))


# ---- overrides ----------------------------------------------------------------------------------

def _keys_of(obj: Any) -> list[str]:
    return [f.name for f in fields(obj) if f.init and not f.metadata.get(INTERNAL)]


def _is_table(value: Any) -> bool:
    """A dataclass, or an array of them (addressed by index)."""
    return is_dataclass(value) or isinstance(value, tuple) and bool(value) and is_dataclass(value[0])


def _index(tables: tuple, head: str, key: str, where: str) -> int:
    """The index ``head`` of the array of tables ``tables`` (at ``where``), or :class:`InputError`
    naming ``key``."""
    if not head.isdigit() or head != str(int(head)) or int(head) >= len(tables):
        raise InputError(key, f"{where[:-1]} holds {len(tables)} tables: give an index below {len(tables)}, "
                              "then a key of that table, or a table as the value")
    return int(head)


def _set(obj: Any, parts: list[str], leaves: dict[str, Any], key: str, where: str) -> Any:
    """``obj`` with the keys ``leaves`` of the table at the dotted path ``parts`` (below ``where``)
    set to their values: every level above that table by :func:`dataclasses.replace`; the table's
    dataclass rebuilt by :func:`from_mapping` from its mapping, so that the TOML values are
    converted (arrays to tuples, tables to dataclasses) and checked together, errors named by their
    full dotted key (``key``: the first one, for errors above the table)."""
    if isinstance(obj, tuple):
        if not parts:  # whole tables by index ("views.0" = {...}), each rebuilt from its value alone
            tables = list(obj)
            for head, value in leaves.items():
                i = _index(obj, head, where + head, where)
                tables[i] = from_mapping(type(obj[i]), value, f"{where}{i}.")
            return tuple(tables)
        i = _index(obj, parts[0], key, where)
        return obj[:i] + (_set(obj[i], parts[1:], leaves, key, f"{where}{i}."),) + obj[i + 1:]
    for head in parts[:1] or leaves:
        if head not in _keys_of(obj):
            raise InputError(key if parts else where + head,
                             f"unknown key {where + head!r}; valid keys under {where[:-1] or 'the scene'}: "
                             f"{', '.join(_keys_of(obj))}")
    if not parts:
        return from_mapping(type(obj), {**to_mapping(obj), **leaves}, where)
    child = getattr(obj, parts[0])
    if not _is_table(child):
        raise InputError(key, f"{where + parts[0]!r} is a value, not a table")
    return replace(obj, **{parts[0]: _set(child, parts[1:], leaves, key, f"{where}{parts[0]}.")})


def override(scene: Scene, settings: Sequence[tuple[str, Any]]) -> Scene:
    """``scene`` with each dotted key of ``settings`` (``(key, value)`` pairs: ``design.optimizer.steps``,
    ``views.0.elevation_deg``) set to its value. The keys of one table are set together, so that
    values checked against each other (``design.ridge_period`` and ``design.ridge_width``) can
    change in one job. :class:`InputError` names the key and the scene when it is no scene key or
    the value is invalid there."""
    tables: dict[tuple[str, ...], dict[str, Any]] = {}
    for key, value in settings:
        *parent, leaf = key.split(".")
        tables.setdefault(tuple(parent), {})[leaf] = _from_scene_file(scene, key, value)
    for parent, leaves in tables.items():
        keys = {".".join((*parent, leaf)): value for leaf, value in leaves.items()}
        first = next(iter(keys))
        try:
            scene = _set(scene, list(parent), leaves, first, "")
        except InputError as err:
            key = err.field if err.field in keys else first
            detail = err.message if err.field in keys else f"{keys[first]!r} is not valid: {err}"
            raise InputError(key, f"{detail} (scene {scene.name!r})") from None
    return scene


def _from_scene_file(scene: Scene, key: str, value: Any) -> Any:
    """``value`` of ``key`` with a relative profile path for ``design.printer`` (given as the key or
    in a whole ``design`` table) taken from the scene file's folder, as :func:`load_scene` takes it
    (:func:`vdinv.scenes.profile_path`)."""
    if key == "design.printer":
        return profile_path(value, Path(scene.base_dir))
    if key == "design" and isinstance(value, dict) and "printer" in value:
        return {**value, "printer": profile_path(value["printer"], Path(scene.base_dir))}
    return value


# ---- jobs ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """One run of a sweep: a resolved scene, the printer (``printer``: what :func:`load_printer`
    takes, a shipped name or a profile's absolute path) and the stages."""

    id: str
    scene_file: str
    scene: Scene
    overrides: tuple[tuple[str, Any], ...]
    printer: str
    printer_name: str
    stages: tuple[str, ...]

    def describe(self) -> dict:
        """The configuration part of the job's record."""
        return {"id": self.id, "scene": self.scene.name, "scene_file": self.scene_file,
                "overrides": dict(self.overrides), "printer": self.printer_name, "tier": self.scene.check.tier,
                "seed": self.scene.design.seed, "stages": list(self.stages)}


def job_id(scene: Scene, printer: Printer, stages: tuple[str, ...]) -> str:
    """The hash of a job's resolved configuration: the scene (:meth:`Scene.identity`), the printer
    profile, the stages and vdinv's version and sources."""
    return digest(scene.identity(), printer, list(stages), __version__, source_digest())


def scene_files(spec: SweepSpec) -> list[Path]:
    """The scene files the sweep names, in its order (each glob's matches sorted), each once."""
    files: list[Path] = []
    for pattern in spec.scenes:
        matches = sorted(glob.glob(os.path.join(spec.base_dir, pattern), recursive=True))
        if glob.has_magic(pattern):  # a glob takes the scene files among what it matches
            matches = [m for m in matches if Path(m).suffix == ".toml" and is_scene_file(Path(m))]
        if not matches:
            raise InputError("scenes", f"{pattern!r} matches no {'scene ' * glob.has_magic(pattern)}file "
                                       f"(relative to {spec.base_dir})")
        files += [p for p in (Path(m).resolve() for m in matches) if p not in files]
    return files


def _printers(spec: SweepSpec) -> dict[str, Printer]:
    """Each printer as (what load_printer takes) -> its profile; paths relative to the sweep file."""
    shipped = shipped_printers()
    loaded = {}
    for name in spec.printers:
        is_path = name not in shipped and (name.endswith(".toml") or "/" in name)
        ref = str((Path(spec.base_dir) / name).resolve()) if is_path else name
        try:
            loaded[ref] = load_printer(ref)
        except InputError as err:  # an unknown name, or what is wrong in the profile it names
            raise (InputError("printers", err.message) if err.field == "--printer" else err.within("printers:")) \
                from None
        _one_profile_per_name(loaded, ref)
    return loaded


def _one_profile_per_name(loaded: dict[str, Printer], ref: str) -> None:
    """Refuse the profile ``ref`` when another of ``loaded`` has its name but other contents: the
    summary tells printers by name (the same profile under two references is one printer)."""
    same = [other for other, printer in loaded.items()
            if printer.name == loaded[ref].name and other != ref and printer != loaded[ref]]
    if same:
        raise InputError("printers", f"{same[0]} and {ref} are both named {loaded[ref].name!r} but differ; the "
                                     "summary tells printers by name: give one of them another name")


def _own_printer(scene: Scene, loaded: dict[str, Printer]) -> dict[str, Printer]:
    """A sweep without ``printers``: the scene's own profile (:meth:`Scene.printer`), as ``vdinv
    run`` takes it; ``loaded`` caches the profiles."""
    ref = scene.printer()
    if ref not in loaded:
        loaded[ref] = load_printer(ref)
        _one_profile_per_name(loaded, ref)
    return {ref: loaded[ref]}


def resolve(spec: SweepSpec) -> list[Job]:
    """Every job of the sweep, in order (scenes, then the axes' product, then printers), each
    distinct configuration once; every scene, key and value checked, each job's scene as its
    design stage will check it (:func:`vdinv.design_stage.prepare`)."""
    from vdinv.design_stage import prepare

    printers, own = _printers(spec), {}
    framed: set[str] = set()  # the grids and views already seen to frame each other
    keys = [key for key, _ in spec.axes]
    jobs: dict[str, Job] = {}
    names: dict[str, Path] = {}
    for path in scene_files(spec):
        base = load_scene(path)
        for values in itertools.product(*(values for _, values in spec.axes)):
            scene = override(base, tuple(zip(keys, values)))
            try:
                framing = digest(scene.grid, scene.views, scene.render)
                prepare(replace(scene, source=""), framing=framing not in framed)  # named below, with the settings
                framed.add(framing)
            except InputError as err:
                settings = ", ".join(f"{k} = {v!r}" for k, v in zip(keys, values))
                raise err.within(f"{path}{f' ({settings})' if settings else ''}:") from None
            if names.setdefault(scene.name, path) != path:
                raise InputError("scenes", f"{names[scene.name]} and {path} both hold scene {scene.name!r}; "
                                           "the summary tells scenes by name")
            for ref, printer in (printers or _own_printer(scene, own)).items():
                job = Job(job_id(scene, printer, spec.stages), str(path), scene, tuple(zip(keys, values)), ref,
                          printer.name, spec.stages)
                jobs.setdefault(job.id, job)
    return list(jobs.values())


# ---- where jobs run -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Backend:
    """Where jobs run: ``new_executor()`` gives a fresh :class:`Executor` on each call (a new local
    process pool, or an executor of the one Dask client); ``dashboard``: Dask's, else None."""

    new_executor: Callable[[], Executor]
    description: str
    dashboard: str | None = None


def parse_scheduler(text: str) -> tuple[str, str | int]:
    """``("tcp", address)`` for ``tcp://HOST:PORT``, ``("local", n)`` for ``local:N``."""
    if text.startswith("tcp://"):
        host, _, port = text[len("tcp://"):].rpartition(":")
        if host and re.fullmatch("[0-9]{1,5}", port) and 0 < int(port) < 65536:
            return "tcp", text
    elif re.fullmatch("local:[0-9]{1,4}", text) and 1 <= int(text[len("local:"):]) <= MAX_WORKERS:
        return "local", int(text[len("local:"):])
    raise InputError("--scheduler", f"expected {SCHEDULER_FORMS}, got {text!r}")


PARENT_POLL_S = 1.0  # how often a local worker looks for its driver


def stop_workers(pool: Executor) -> None:
    """Ends a local pool's worker processes now: a sweep or ablation stopped by Ctrl-C or SIGTERM
    reruns their jobs when it is rerun. Left alone, they finish their jobs and start the ones
    already queued to them, while the interpreter, exiting, waits for them (minutes; forever where
    the workers ignore SIGINT, as under a shell's ``&``). A Dask executor's tasks are left to the
    cluster, which :func:`backend` closes (``local:N``) or does not own (``tcp://``)."""
    if not isinstance(pool, ProcessPoolExecutor):  # (Dask's executor takes no cancel_futures)
        pool.shutdown(wait=False)
        return
    workers = list((pool._processes or {}).values())  # shutdown drops them; 3.11 has no public way to them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        process.terminate()


def start_worker(parent: int) -> None:
    """A local pool worker's initializer.

    - A daemon thread ends the worker once its driver process ``parent`` has gone (killed with
      SIGKILL, which no handler sees), instead of leaving it to finish its jobs orphaned and then
      wait forever, writing beside a rerun.
    - tqdm's bars in the worker take a thread lock: tqdm's default, a multiprocessing lock, is a
      named semaphore that a worker ended by :func:`stop_workers` never removes, and the
      interpreter then warns of each one when the stopped sweep exits."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())


@contextmanager
def backend(workers: int, scheduler: str | None = None) -> Iterator[Backend]:
    """The executor factory of the command line's ``--workers N`` and ``--scheduler ADDRESS``:
    without a scheduler, pools of ``workers`` local processes (``spawn``: no state forked from the
    driver); ``tcp://HOST:PORT``, a client of that Dask scheduler; ``local:N``, a Dask LocalCluster
    of N one-thread worker processes on loopback, closed on exit."""
    if scheduler is None:
        n = int(check_number("--workers", workers, 1, MAX_WORKERS, integer=True))
        context = multiprocessing.get_context("spawn")
        yield Backend(lambda: ProcessPoolExecutor(n, mp_context=context, initializer=start_worker,
                                                  initargs=(os.getpid(),)),
                      f"{n} local worker process{'es' if n > 1 else ''}")
        return
    kind, arg = parse_scheduler(scheduler)
    from distributed import Client, LocalCluster

    with ExitStack() as stack:
        if kind == "local":
            cluster = stack.enter_context(LocalCluster(n_workers=arg, threads_per_worker=1, processes=True,
                                                       host="127.0.0.1", dashboard_address="127.0.0.1:0"))
            client = stack.enter_context(Client(cluster))
            where = f"a Dask LocalCluster of {arg} worker{'s' if arg > 1 else ''} ({cluster.scheduler_address})"
        else:
            try:
                client = stack.enter_context(Client(arg, timeout=CONNECT_TIMEOUT_S))
            except OSError as err:
                raise InputError("--scheduler", f"cannot reach the Dask scheduler at {arg}: {err}") from None
            where = f"the Dask scheduler at {arg}"
        yield Backend(lambda: client.get_executor(pure=False), f"{where}, dashboard {client.dashboard_link}",
                      client.dashboard_link)


# ---- one job, in a worker -----------------------------------------------------------------------

RENDER_CHECKS = ("finetune/after/check.json", "check/check.json")
STARTED = "started"  # in a job's folder while a worker runs it


def job_folder(out: Path, job: Job) -> Path:
    return Path(out) / "jobs" / job.id


def _started(job: Job, out: Path) -> bool:
    return (job_folder(out, job) / STARTED).is_file()


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def job_metrics(folder: Path) -> dict:
    """CIEDE2000 (means over each view's object pixels) of a run folder: target vs analytic, the
    mean and worst view of ``design/metrics.json``; target vs Mitsuba render, the mean and worst
    view of the last check (``finetune/after/check.json``, else ``check/check.json``; its path in
    ``render_source``). None where the run lacks them, or its files are damaged (a failed job's)."""
    def readable(path: Path, take: Callable[[dict], Any]) -> Any:
        try:
            return take(_read(path))
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):  # absent or damaged
            return None

    design = readable(folder / "design" / "metrics.json", lambda m: dict(m["overall"])) or {}
    source = next((name for name in RENDER_CHECKS if (folder / name).is_file()), None)
    render = None if source is None else readable(folder / source, lambda c: [float(v["target_vs_render"]["mean"])
                                                                            for v in c["views"]] or None)
    source = None if render is None else source
    summary = {} if render is None else overall(render)
    return {"analytic_mean_delta_e": design.get("mean_delta_e_2000"),
            "analytic_worst_view_delta_e": design.get("worst_view_mean_delta_e_2000"),
            "render_mean_delta_e": summary.get("mean_delta_e_2000"),
            "render_worst_view_delta_e": summary.get("worst_view_mean_delta_e_2000"),
            "render_source": source}


def finished(job: Job, out: Path) -> dict | None:
    """A complete job's record, status ``skipped`` and its configuration as this sweep names it:
    its ``job.json`` names its configuration hash and status ``done``, and each of its stages
    that ran is still done in its folder (:func:`vdinv.run_stage.stage_done`); else None, also
    for a ``job.json`` or ``config.json`` that is damaged."""
    folder = job_folder(out, job)
    try:
        saved, config = _read(folder / "job.json"), _read(folder / "config.json")
        record, key = saved["record"], config["key"]
        if saved["config_hash"] != job.id or record["status"] != "done":
            return None
        ran = [s for s in job.stages if s != "report" and not (s in PRINTED_STAGES and record["printable"] is False)]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not all(stage_done(folder / s, key, s, len(job.scene.views)) for s in ran):
        return None
    return {**record, **job.describe(), "status": "skipped"}


def _record(job: Job, out: Path, status: str, error: str | None = None,
            measured: Mapping = MappingProxyType({})) -> dict:
    """A job's record: its configuration, status and error, what ``measured`` holds (else None) and
    the metrics its run folder has."""
    return {**job.describe(), "status": status, "error": error, "printable": None, "pass": None, "seconds": None,
            "peak_rss_mb": None, "peak_rss_scope": None, "worker": None, **measured,
            "metrics": job_metrics(job_folder(out, job))}


def reset_peak_rss() -> bool:
    """Reset this process's resident-set high-water mark (Linux); whether it could."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_rss_mb(reset: bool) -> float:
    """The high-water mark since the reset (``VmHWM``), else over the process's life (getrusage)."""
    if reset:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024 if sys.platform == "darwin" else 1024)


def run_job(job: Job, out: Path, command: str) -> dict:
    """Run one job in this process and return its record: a complete job is skipped; any other
    runs (or resumes) its stages in ``DIR/jobs/<id>/`` and writes ``job.json`` last. A run that
    raises gives a failed record (the traceback in ``error.txt``), not an exception."""
    done = finished(job, out)
    if done is not None:
        return done
    folder = job_folder(out, job)
    write_text(folder / STARTED, f"{socket.gethostname()}:{os.getpid()}\n")
    reset = reset_peak_rss()
    started = time.perf_counter()
    try:
        result = run(job.scene, load_printer(job.printer), folder, command=command, stages=job.stages, progress=False)
        status, error = "done", None
    except Exception as err:  # noqa: BLE001 (the job's failure, recorded; the sweep goes on)
        result = {"printable": None, "pass": None}
        status, error = "failed", f"{type(err).__name__}: {err}"
        write_text(folder / "error.txt", traceback.format_exc())
    record = _record(job, out, status, error, {
        "printable": result["printable"], "pass": result["pass"], "seconds": time.perf_counter() - started,
        "peak_rss_mb": peak_rss_mb(reset), "peak_rss_scope": "job" if reset else "worker process",
        "worker": f"{socket.gethostname()}:{os.getpid()}"})
    if status == "done":
        (folder / "error.txt").unlink(missing_ok=True)  # an earlier failure's
    write_json(folder / "job.json", {"config_hash": job.id, "record": record})
    (folder / STARTED).unlink(missing_ok=True)
    return record


# ---- the driver ---------------------------------------------------------------------------------

JobFunction = Callable[[Job, Path, str], dict]


def _outcome(future: Future, job: Job, out: Path) -> dict:
    """A finished future's record; an exception raised outside the job (Dask giving up on a job
    that killed its workers, a job that cannot be sent) gives a failed record."""
    if future.cancelled():
        return _record(job, out, "failed", "cancelled by the scheduler")
    error = future.exception()
    return future.result() if error is None else _record(job, out, "failed", f"{type(error).__name__}: {error}")


def _broke(future: Future) -> bool:
    """Whether ``future`` failed because its pool broke (a local worker process died)."""
    return not future.cancelled() and isinstance(future.exception(), BrokenExecutor)


def _round(pool: Executor, jobs: list[Job], out: Path, command: str, job_function: JobFunction,
           keep: Callable[[dict], None]) -> list[Job]:
    """Run ``jobs`` on ``pool``, ``keep`` each record as it comes; returns the jobs left unfinished
    when the pool broke (a local worker process died), else none. The pool is shut down on return,
    its pending jobs cancelled on any exception (an interrupted sweep)."""
    futures = {pool.submit(job_function, job, out, command): job for job in jobs}
    pending = dict(futures)
    try:
        for future in as_completed(futures):
            if _broke(future):
                break
            keep(_outcome(future, pending.pop(future), out))
        wait(pending)  # a broken pool fails every pending future at once
        for future in [f for f in pending if not _broke(f)]:
            keep(_outcome(future, pending.pop(future), out))
    except KeyboardInterrupt:
        stop_workers(pool)
        raise
    finally:
        for future in pending:
            future.cancel()
        pool.shutdown(wait=False)
    return list(pending.values())


def execute(jobs: list[Job], out: Path, where: Backend, *, command: str, job_function: JobFunction = run_job,
            restarts: int = POOL_RESTARTS, progress: bool = True) -> list[dict]:
    """Run every job that is not complete in ``out`` on ``where`` (``job_function`` in the
    workers: :func:`run_job`); returns the records in job order. When a pool breaks, the jobs that
    had started (all the unfinished ones, when none had) run again one at a time, each alone in a
    fresh pool, and a job whose pool breaks with it alone more than ``restarts`` times is recorded
    as failed; the jobs that had not started go to a fresh pool together."""
    from tqdm import tqdm

    out = Path(out)
    records = {job.id: done for job in jobs if (done := finished(job, out)) is not None}
    todo = [job for job in jobs if job.id not in records]
    with tqdm(total=len(jobs), initial=len(records), desc="sweep", unit="job", file=sys.stderr,
              disable=not progress) as bar:
        def keep(record: dict) -> None:
            records[record["id"]] = record
            bar.update(1)

        for job in todo:  # an interrupted sweep's
            (job_folder(out, job) / STARTED).unlink(missing_ok=True)
        deaths: Counter = Counter()
        while todo:
            left = _round(where.new_executor(), todo, out, command, job_function, keep)
            if not left:
                break
            running = [job for job in left if _started(job, out)] or left
            bar.write(f"sweep: a worker process died; {len(running)} job(s) that were running run again one at a "
                      f"time, {len(left) - len(running)} go to a fresh pool", file=sys.stderr)
            for job in running:  # alone, so that the job that kills its worker is told from those beside it
                while _round(where.new_executor(), [job], out, command, job_function, keep):
                    deaths[job.id] += 1
                    if deaths[job.id] > restarts:
                        keep(_record(job, out, "failed", f"its worker process died {deaths[job.id]} times alone"))
                        break
                (job_folder(out, job) / STARTED).unlink(missing_ok=True)
            rerun = {job.id for job in running}
            todo = [job for job in left if job.id not in rerun]
    return [records[job.id] for job in jobs]


def main(spec: SweepSpec, out: Path, *, workers: int, scheduler: str | None, command: str) -> int:
    """The ``vdinv sweep`` and ``vdinv suite`` commands: resolve the jobs, run them, write the
    summary; exit code 1 when a job failed, else 0."""
    from vdinv.sweep_report import STATUSES, withdraw_summary, write_summary

    out = Path(out).resolve()  # the workers, on a cluster, write there too: not relative to their own folder
    jobs = resolve(spec)
    started = time.perf_counter()
    # --workers and --scheduler checked before the summary goes; two sweeps into one folder would
    # remove each other's summaries and take each other's jobs for runs in use
    with backend(workers, scheduler) as where, folder_lock(out, "vdinv sweep"):
        withdraw_summary(out)
        print(f"sweep: {len(jobs)} job{'s' if len(jobs) != 1 else ''} on {where.description}", file=sys.stderr)
        records = execute(jobs, out, where, command=command)
    write_summary(out, records, command=command, seconds=time.perf_counter() - started, backend=where.description)
    counts = Counter(r["status"] for r in records)
    print(", ".join(f"{counts[s]} {s}" for s in STATUSES)
          + f"; wrote {out / 'index.html'}, {out / 'summary.md'} and {out / 'summary.json'}")
    return 1 if counts["failed"] else 0
