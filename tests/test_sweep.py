"""Sweeps: the file and its jobs, local pools and a Dask LocalCluster, killed workers, an
interrupted driver, failures, and results identical to a serial run."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vdinv.sweep as sweep_module
from vdinv.design_stage import run_key
from vdinv.errors import InputError
from vdinv.imaging import read_exr
from vdinv.printers import load_printer
from vdinv.run_stage import run
from vdinv.scenes import ViewSpec, load_scene
from vdinv.targets import TargetSpec
from vdinv.sweep import (SUITE_STAGES, SweepSpec, backend, execute, finished, job_folder, load_sweep, main, override,
                         parse_scheduler, resolve, run_job, suite_spec)
from vdinv.sweep_report import write_summary

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("design", "printability", "export", "check")  # run_stage.STAGES order

SCENE = """name = "{name}"
[grid]
nx = 4
ny = 4
pitch_mm = 1.0
max_height_mm = 2.0
[render]
lateral_samples = 1
[design]
checkpoint_every = 5
[design.optimizer]
steps = 20
subdivide_levels = 1
[check]
spp = 4
[[views]]
azimuth_deg = 0.0
elevation_deg = 45.0
projection = "orthographic"
extent_mm = 8.0
resolution = [16, 16]
target = {{ {left} }}
[[views]]
azimuth_deg = 180.0
elevation_deg = 45.0
projection = "orthographic"
extent_mm = 8.0
resolution = [16, 16]
target = {{ color = [0.0, 1.0, 0.0] }}
"""

SWEEP = """scenes = ["scenes/*.toml"]
stages = {stages}
[grid]
"design.config" = ["clamp", "subdivide+clamp"]
"""


def write_scene(folder: Path, name: str, left: str = "color = [1.0, 0.0, 0.0]") -> Path:
    path = folder / f"{name}.toml"
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(SCENE.format(name=name, left=left))
    return path


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    """Two tiny scenes x two configurations: 4 jobs, design to check (4 spp)."""
    root = tmp_path_factory.mktemp("sweep")
    write_scene(root / "scenes", "red-green")
    write_scene(root / "scenes", "stripes-green", 'pattern = "stripes", period_px = 4')
    (root / "sweep.toml").write_text(SWEEP.format(stages=json.dumps(STAGES)))
    return root / "sweep.toml"


@pytest.fixture(scope="module")
def serial(sweep_file, tmp_path_factory) -> Path:
    """The reference: every job run here, one after the other, by run_stage.run (this also warms
    numba's cache for the workers)."""
    out = tmp_path_factory.mktemp("serial")
    for job in resolve(load_sweep(sweep_file)):
        run(job.scene, load_printer(job.printer), job_folder(out, job), command="serial", stages=job.stages,
            progress=False)
    return out


def kill_worker_once(job, out, command):
    """The job, but the first time it runs for the clamp configuration of red-green its worker
    process dies half a second in (mid-design)."""
    marker = Path(out) / f"killed-{job.id}"
    if job.scene.name == "red-green" and job.scene.design.config == "clamp" and not marker.exists():
        marker.touch()
        threading.Timer(0.5, os._exit, (1,)).start()
    return run_job(job, out, command)


def assert_same_as_serial(out: Path, serial: Path, ids: list[str]) -> None:
    for job_id in ids:
        a, b = out / "jobs" / job_id, serial / "jobs" / job_id
        with np.load(a / "design" / "design.npz") as x, np.load(b / "design" / "design.npz") as y:
            assert sorted(x.files) == sorted(y.files)
            for name in x.files:
                np.testing.assert_array_equal(x[name], y[name], err_msg=name)
        assert (a / "design" / "metrics.json").read_text() == (b / "design" / "metrics.json").read_text()
        ca, cb = (json.loads((d / "check" / "check.json").read_text()) for d in (a, b))
        for va, vb in zip(ca["views"], cb["views"]):
            for pair in ("target_vs_render", "analytic_vs_render"):
                for stat in ("mean", "p95", "max"):
                    assert va[pair][stat] == pytest.approx(vb[pair][stat], abs=1e-5)
            for i in range(2):
                np.testing.assert_allclose(read_exr(a / "check" / "views" / f"view_{i}_render.exr"),
                                           read_exr(b / "check" / "views" / f"view_{i}_render.exr"), atol=1e-5)


def statuses(records: list[dict]) -> list[str]:
    return [r["status"] for r in records]


# ---- the sweep file -----------------------------------------------------------------------------

def test_jobs_are_the_product_with_overrides_applied(sweep_file):
    spec = load_sweep(sweep_file)
    jobs = resolve(spec)
    assert len(jobs) == 4 and len({j.id for j in jobs}) == 4
    assert [(j.scene.name, j.scene.design.config) for j in jobs] == [
        ("red-green", "clamp"), ("red-green", "subdivide+clamp"),
        ("stripes-green", "clamp"), ("stripes-green", "subdivide+clamp")]
    assert all(j.stages == STAGES and j.printer == "polyjet-j850" for j in jobs)
    assert jobs[0].describe()["overrides"] == {"design.config": "clamp"}
    assert resolve(spec)[0].id == jobs[0].id  # ids are stable
    moved = SweepSpec(scenes=(str(sweep_file.parent / "scenes" / "*.toml"),), grid=spec.grid, stages=STAGES,
                      base_dir="/")
    assert [j.id for j in resolve(moved)] == [j.id for j in jobs]  # base_dir does not enter the id


def test_override_converts_and_checks_values(sweep_file):
    scene = load_scene(sweep_file.parent / "scenes" / "red-green.toml")
    assert override(scene, [("design.optimizer.steps", 7)]).design.optimizer.steps == 7
    assert override(scene, [("render.background", [0.5, 0.5, 0.5])]).render.background == (0.5, 0.5, 0.5)
    changed = override(scene, [("views.1.elevation_deg", 30.0)])
    assert changed.views[1].elevation_deg == 30.0 and changed.views[0] == scene.views[0]
    assert override(scene, [("views.0.target", {"hex": "#ff0000"})]).views[0].target.hex == "#ff0000"
    assert override(scene, [("check.tier", "albedo")]).check.tier == "albedo"
    whole = override(scene, [("views.1", {"elevation_deg": 30.0, "extent_mm": 9.0, "target": {"hex": "#0000ff"}})])
    assert whole.views[1] == ViewSpec(elevation_deg=30.0, extent_mm=9.0, target=TargetSpec(hex="#0000ff"))
    assert whole.views[0] == scene.views[0]  # a whole view replaced, its keys left out at their defaults
    with pytest.raises(InputError, match="^views.2: views holds 2 tables: give an index below 2"):
        override(scene, [("views.2", {"elevation_deg": 30.0})])


def test_a_printer_profile_path_in_the_grid_is_the_scene_files(sweep_file, tmp_path, monkeypatch):
    """``"design.printer" = ["profiles/mine.toml"]`` in a sweep's grid names a profile beside the
    scene file, as in the scene itself, from whatever folder the sweep runs (it was taken from the
    current folder)."""
    from vdinv.printers import shipped_printers

    folder = sweep_file.parent / "scenes"
    (folder / "profiles").mkdir()
    shipped = Path(__import__("vdinv").__file__).parent / "printers" / "polyjet-j850.toml"
    assert "polyjet-j850" in shipped_printers()
    (folder / "profiles" / "mine.toml").write_text(shipped.read_text().replace('name = "polyjet-j850"',
                                                                               'name = "mine"'))
    monkeypatch.chdir(tmp_path)
    scene = override(load_scene(folder / "red-green.toml"), [("design.printer", "profiles/mine.toml")])
    assert scene.design.printer == str(folder / "profiles" / "mine.toml")
    assert scene.design.printer_profile().name == "mine"
    whole = override(load_scene(folder / "red-green.toml"), [("design", {"printer": "profiles/mine.toml"})])
    assert whole.design.printer == str(folder / "profiles" / "mine.toml")


def test_keys_checked_against_each_other_change_together(sweep_file):
    """One key at a time, a ``ridge_period`` of 4 would be refused with the scene's ``ridge_width``
    (1 to 3 allowed), or a ``ridge_width`` of 3 with its period of 3: the keys of one table are set
    together."""
    scene = load_scene(sweep_file.parent / "scenes" / "red-green.toml")
    fan = override(scene, [("design.ridge_along", "view"), ("design.ridge_view", 1), ("views.0.elevation_deg", 30.0)])
    assert (fan.design.ridge_along, fan.design.ridge_view, fan.views[0].elevation_deg) == ("view", 1, 30.0)
    scene = override(scene, [("design.ridge_period", 3), ("design.ridge_width", 2)])
    narrow = override(scene, [("design.ridge_width", 3), ("design.ridge_period", 4)])
    assert (narrow.design.ridge_period, narrow.design.ridge_width) == (4, 3)
    with pytest.raises(InputError, match=r"^design.ridge_view: 5 is outside the valid range \[0, 1\]"):
        override(scene, [("design.ridge_along", "view"), ("design.ridge_view", 5)])
    with pytest.raises(InputError, match=r"^design.ridge_width: 3 is outside the valid range \[1, 2\]"):
        override(scene, [("design.ridge_width", 3)])
    with pytest.raises(InputError, match="^design.ridge_wdth: unknown key 'design.ridge_wdth'"):
        override(scene, [("design.ridge_period", 4), ("design.ridge_wdth", 3)])


@pytest.mark.parametrize("text, field", [
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.optimizer.stepz" = [1]\n', "design.optimizer.stepz"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"desing.config" = ["clamp"]\n', "desing.config"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.seed.x" = [1]\n', "design.seed.x"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"views.2.elevation_deg" = [1.0]\n', "views.2.elevation_deg"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"base_dir" = ["/"]\n', "base_dir"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.optimizer.steps" = [0]\n', "design.optimizer.steps"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.config" = ["clamp+wobble"]\n', "design.config"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"finetune.iterations" = [10]\n', "finetune.iterations"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.optimizer.steps" = 200\n', "design.optimizer.steps"),
    ('scenes = ["scenes/*.toml"]\ntiers = ["surface"]\n[grid]\n"check.tier" = ["albedo"]\n', "check.tier"),
    ('scenes = ["nowhere/*.toml"]\n', "scenes"),
    ('scenes = []\n', "scenes"),
    ('scenes = ["scenes/*.toml"]\nstages = ["design", "paint"]\n', "stages"),
    ('scenes = ["scenes/*.toml"]\nstages = ["check"]\n', "stages"),
    ('scenes = ["scenes/*.toml"]\ntiers = ["plastic"]\n', "tiers"),
    ('scenes = ["scenes/*.toml"]\nseeds = [-1]\n', "seeds"),
    ('scenes = ["scenes/*.toml"]\nprinters = ["no-such-printer"]\n', "printers"),
    ('scenes = ["scenes/*.toml"]\nscene = "x"\n', "scene"),
    ('scenes = ["scenes/*.toml"]\nseeds = []\n', "seeds"),
    ('scenes = ["scenes/*.toml"]\nprinters = []\n', "printers"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"views.00.elevation_deg" = [30.0]\n', "views.00.elevation_deg"),
    # the design stage's own checks, before any job runs: too few steps for the subdivisions, a
    # ridge period wider than the grid
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.optimizer.steps" = [1]\n"design.config" = ["subdivide+clamp"]\n',
     "design.optimizer.steps"),
    ('scenes = ["scenes/*.toml"]\n[grid]\n"design.init" = ["ridges"]\n"design.config" = ["clamp"]\n'
     '"design.ridge_period" = [9]\n', "design.ridge_period"),
])
def test_bad_sweep_files_name_the_key(sweep_file, text, field):
    path = sweep_file.parent / f"bad-{abs(hash(text))}.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        resolve(load_sweep(path))
    assert err.value.field.split(": ")[-1] == field, str(err.value)  # what the file's schema refuses names it


def test_globs_take_scene_files_and_printers_need_their_own_names(sweep_file, tmp_path):
    other = tmp_path / "scenes"
    write_scene(other, "one")
    (other / "ablation.toml").write_text("strips = 16\n")  # another kind of TOML file: not a scene
    assert [j.scene.name for j in resolve(SweepSpec(scenes=("scenes/*.toml",), base_dir=str(tmp_path)))] == ["one"]
    with pytest.raises(InputError, match="bands|strips"):  # named on its own, it is read as a scene
        resolve(SweepSpec(scenes=("scenes/ablation.toml",), base_dir=str(tmp_path)))
    profile = (ROOT / "vdinv" / "printers" / "polyjet-j850.toml").read_text()
    (tmp_path / "same.toml").write_text(profile)  # the shipped profile under another reference: one printer
    assert len(resolve(SweepSpec(scenes=("scenes/*.toml",), printers=("polyjet-j850", "same.toml"),
                                 base_dir=str(tmp_path)))) == 1
    assert "lateral_bleed_mm = 0.3" in profile
    (tmp_path / "rough.toml").write_text(profile.replace("lateral_bleed_mm = 0.3", "lateral_bleed_mm = 0.4"))
    with pytest.raises(InputError, match="^printers: printer profile .*rough.toml: name: 'polyjet-j850' is a shipped "
                                         "profile's name, and this profile differs from it"):
        resolve(SweepSpec(scenes=("scenes/*.toml",), printers=("polyjet-j850", "rough.toml"), base_dir=str(tmp_path)))
    mine = profile.replace('name = "polyjet-j850"', 'name = "mine"')
    (tmp_path / "mine-a.toml").write_text(mine)
    (tmp_path / "mine-b.toml").write_text(mine.replace("lateral_bleed_mm = 0.3", "lateral_bleed_mm = 0.4"))
    with pytest.raises(InputError, match="^printers: .*mine-a.toml and .*mine-b.toml are both named 'mine' but"):
        resolve(SweepSpec(scenes=("scenes/*.toml",), printers=("mine-a.toml", "mine-b.toml"), base_dir=str(tmp_path)))


def test_a_job_id_follows_the_bytes_of_its_target_images(tmp_path):
    path = write_scene(tmp_path, "picture", 'image = "target.png"')
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "target.png")
    spec = SweepSpec(scenes=("picture.toml",), stages=STAGES, base_dir=str(tmp_path))
    first = resolve(spec)[0].id
    Image.fromarray(np.full((4, 4, 3), 255, np.uint8)).save(tmp_path / "target.png")  # edited in place
    assert resolve(spec)[0].id != first
    assert load_scene(path).identity()["images"]["target.png"] is not None
    profile = (ROOT / "vdinv" / "printers" / "fdm-4color.toml").read_text().replace('name = "fdm-4color"',
                                                                                  'name = "mine"')
    (tmp_path / "mine.toml").write_text(profile)
    path.write_text(path.read_text().replace("[design]\n", '[design]\nprinter = "mine.toml"\n'))
    first = load_scene(path).identity()
    (tmp_path / "mine.toml").write_text(profile.replace("black = [0.0, 0.0, 0.0]", "black = [0.02, 0.02, 0.02]"))
    assert load_scene(path).identity() != first  # the gamut mode's palette edited in place


def test_stopping_a_dask_executor_shuts_it_down_without_cancel_futures():
    """Dask's ``ClientExecutor.shutdown`` takes only ``wait``: stopping one used to raise a
    TypeError inside the interrupt's handler."""
    from distributed.cfexecutor import ClientExecutor

    calls = []

    class Stand(ClientExecutor):  # the executor's own shutdown signature, without a cluster
        def __init__(self):
            pass

        def shutdown(self, wait=True):
            calls.append(wait)

    sweep_module.stop_workers(Stand())
    assert calls == [False]


def test_a_failed_jobs_damaged_files_give_no_metrics_instead_of_stopping_the_summary(tmp_path):
    folder = tmp_path / "job"
    for name, text in (("design/metrics.json", '{"overall": {"mean_delta_e_2000": 2.0}}'), ("check/check.json", "{")):
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    metrics = sweep_module.job_metrics(folder)
    assert metrics["analytic_mean_delta_e"] == 2.0 and metrics["render_mean_delta_e"] is None
    assert metrics["render_source"] is None
    (folder / "check" / "check.json").write_text('{"views": [{"target_vs_render": {"mean": 4.0}}, {}]}')
    assert sweep_module.job_metrics(folder)["render_mean_delta_e"] is None  # a view without its scores
    (folder / "design" / "metrics.json").write_text("[1, 2]")
    assert sweep_module.job_metrics(folder)["analytic_mean_delta_e"] is None


def test_what_changes_no_result_keeps_a_runs_key(tmp_path):
    """The description and the checkpoints' spacing are not in a scene's identity (so a design
    run's or a sweep job's key keeps its checkpoints); a setting that changes a result is."""
    path = write_scene(tmp_path, "keyed", "color = [0.2, 0.5, 0.9]")
    scene = load_scene(path)
    same = replace(scene, description="another description", design=replace(scene.design, checkpoint_every=7),
                   finetune=replace(scene.finetune, checkpoint_every=3))
    assert same.identity() == scene.identity()
    assert run_key(same, same.design.settings()) == run_key(scene, scene.design.settings())
    assert replace(scene, design=replace(scene.design, seed=scene.design.seed + 1)).identity() != scene.identity()


def test_scheduler_and_workers_options():
    assert parse_scheduler("tcp://10.0.0.2:8786") == ("tcp", "tcp://10.0.0.2:8786")
    assert parse_scheduler("local:3") == ("local", 3)
    for bad in ("tcp://host", "tcp://host:http", "local:0", "local:", "10.0.0.2:8786", "udp://h:1", "local:\u00b2",
                "tcp://host:\u00b2", "local:1000"):
        with pytest.raises(InputError, match="--scheduler"):
            parse_scheduler(bad)
    with pytest.raises(InputError, match="--workers"), backend(0):
        pass


def test_suite_takes_every_scene_of_a_folder(tmp_path):
    write_scene(tmp_path, "one")
    write_scene(tmp_path, "two")
    (tmp_path / "setup.toml").write_text("strips = 16\n")  # an ablation setup, not a scene
    spec = suite_spec(tmp_path)
    assert spec.scenes == ("one.toml", "two.toml") and spec.stages == SUITE_STAGES
    shipped = resolve(suite_spec(ROOT / "scenes"))
    assert {j.scene.name for j in shipped} == {load_scene(p).name for p in (ROOT / "scenes").glob("*.toml")
                                               if p.name != "ablation-2d.toml"}
    with pytest.raises(InputError):
        suite_spec(tmp_path / "empty")
    (tmp_path / "broken.toml").write_bytes(b"\xff\xfename = 1\n")  # could be a scene: named, not skipped
    with pytest.raises(InputError, match="broken.toml: not a UTF-8 text file"):
        suite_spec(tmp_path)


def test_a_suite_takes_its_printer_profile_from_where_the_command_runs(tmp_path, monkeypatch, capsys):
    from vdinv.cli import main as cli

    write_scene(tmp_path / "scenes", "one")
    (tmp_path / "here").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    assert cli(["suite", str(tmp_path / "scenes"), "--printer", "mine.toml", "--out", str(tmp_path / "out")]) == 2
    assert f"error: --printer: {(tmp_path / 'here' / 'mine.toml').resolve()}: file not found" in capsys.readouterr().err


def test_a_suite_without_out_writes_under_runs_suite(tmp_path, monkeypatch):
    """`vdinv suite scenes/` as issue 8 writes it: without --out, runs/suite/<the folder's name>, the
    same folder each time, so that a rerun resumes."""
    import vdinv.cli as cli

    write_scene(tmp_path / "scenes", "one")
    outs = []
    monkeypatch.setattr(cli, "_run_sweep", lambda spec, args: outs.append((spec.scenes, args.out)) or 0)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["suite", "scenes"]) == 0 and cli.main(["suite", str(tmp_path / "scenes")]) == 0
    assert outs == [(("one.toml",), str(Path("runs") / "suite" / "scenes"))] * 2
    assert cli.main(["suite", "scenes", "--out", "mine"]) == 0 and outs[-1][1] == "mine"


def test_a_second_sweep_into_a_folder_in_use_is_refused(sweep_file, tmp_path, capsys):
    from vdinv.cli import main as cli
    from vdinv.io import folder_lock

    out = tmp_path / "out"
    with folder_lock(out, "vdinv sweep"):  # another sweep, writing there now
        assert cli(["sweep", str(sweep_file), "--out", str(out), "--workers", "1"]) == 2
    assert f"error: {out}: another vdinv sweep is writing into this folder now" in capsys.readouterr().err
    assert not (out / "jobs").exists()


def test_shipped_example_sweeps_resolve():
    files = sorted((ROOT / "sweeps").glob("*.toml"))
    assert files
    for path in files:
        assert resolve(load_sweep(path))


# ---- running ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dask_run(sweep_file, tmp_path_factory):
    """The sweep on a 2-worker Dask LocalCluster on loopback, one worker killed mid-job."""
    out = tmp_path_factory.mktemp("dask")
    jobs = resolve(load_sweep(sweep_file))
    with backend(2, "local:2") as where:
        records = execute(jobs, out, where, command="test", job_function=kill_worker_once, progress=False)
    return out, jobs, records, where


def test_dask_local_cluster_finishes_despite_a_killed_worker(dask_run, serial):
    out, jobs, records, where = dask_run
    assert where.dashboard.startswith("http://127.0.0.1:") and where.dashboard in where.description
    assert statuses(records) == ["done"] * 4
    assert len(list(out.glob("killed-*"))) == 1  # the worker was killed once, its job run again
    assert len({r["worker"] for r in records}) >= 2
    assert_same_as_serial(out, serial, [j.id for j in jobs])
    for r in records:
        assert r["peak_rss_scope"] == "job" and r["peak_rss_mb"] > 50 and r["seconds"] > 0
        assert r["metrics"]["render_source"] == "check/check.json" and r["pass"] is not None
        assert r["metrics"]["analytic_mean_delta_e"] == json.loads(
            (out / "jobs" / r["id"] / "design" / "metrics.json").read_text())["overall"]["mean_delta_e_2000"]


def test_summary_tables_heat_maps_and_links(dask_run, tmp_path):
    out, _, records, where = dask_run
    write_summary(tmp_path, records, command="test", seconds=1.0, backend=where.description)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["counts"] == {"done": 4, "skipped": 0, "failed": 0} and summary["jobs"] == records
    write_summary(out, records, command="test", seconds=1.0, backend=where.description)
    md, page = (out / "summary.md").read_text(), (out / "index.html").read_text()
    for r in records:
        assert f"](jobs/{r['id']}/index.html)" in md and f'href="jobs/{r["id"]}/index.html"' in page
    for name in ("analytic_mean_delta_e", "render_mean_delta_e", "render_worst_view_delta_e", "peak_rss_mb"):
        assert (out / f"heatmap_{name}.png").read_bytes()[:4] == b"\x89PNG"
        assert f"(heatmap_{name}.png)" in md and f'src="heatmap_{name}.png"' in page
    assert "| design.config=subdivide+clamp |" in md and "| configuration | red-green | stripes-green |" in md


def quick_job(job, out, command):
    """A stand-in job, no run: the red-green clamp job kills its worker process the first time, a
    job of a scene named poison every time."""
    marker = Path(out) / f"killed-{job.id}"
    if job.scene.name == "poison" or job.scene.name == "red-green" and job.scene.design.config == "clamp" \
            and not marker.exists():
        marker.touch()
        os._exit(1)
    return {"id": job.id, "status": "done"}


def test_local_pool_resubmits_unfinished_jobs_after_a_killed_worker(sweep_file, tmp_path, capsys):
    jobs = resolve(load_sweep(sweep_file))
    with backend(2) as where:
        assert statuses(execute(jobs, tmp_path, where, command="test", job_function=quick_job)) == ["done"] * 4
        assert capsys.readouterr().err.count("go to a fresh pool") == 1
        poison = replace(jobs[1], id="poison", scene=replace(jobs[1].scene, name="poison"))
        records = execute([poison], tmp_path, where, command="test", job_function=quick_job, restarts=1)
    assert records[0]["status"] == "failed" and records[0]["error"] == "its worker process died 2 times alone"
    assert records[0]["scene"] == "poison" and records[0]["metrics"]["analytic_mean_delta_e"] is None


def marking_job(job, out, command):
    """:func:`quick_job` behind the started marker that run_job writes."""
    folder = job_folder(out, job)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "started").write_text("test\n")
    record = quick_job(job, out, command)
    (folder / "started").unlink()
    return record


def test_a_job_that_kills_its_worker_fails_alone(sweep_file, tmp_path, capsys):
    """One worker: the poison job starts first and kills the pool; it runs again alone until it
    has killed its worker restarts + 1 times, and the jobs that had not started still run."""
    jobs = resolve(load_sweep(sweep_file))[1:]  # not the job that kills its worker once
    poison = replace(jobs[0], id="poison", scene=replace(jobs[0].scene, name="poison"))
    with backend(1) as where:
        records = execute([poison, *jobs], tmp_path, where, command="test", job_function=marking_job, restarts=2)
    assert statuses(records) == ["failed", "done", "done", "done"]
    assert records[0]["error"] == "its worker process died 3 times alone"
    assert "1 job(s) that were running run again one at a time, 3 go to a fresh pool" in capsys.readouterr().err
    assert not list(tmp_path.glob("jobs/*/started"))


def test_a_complete_job_is_skipped_only_while_its_files_are_whole(dask_run, tmp_path):
    """finished(): the record as this sweep names the job, and None (the job redone) for a damaged
    job.json or config.json, or a stage whose files are gone."""
    out = tmp_path / "out"
    shutil.copytree(dask_run[0], out)
    job = dask_run[1][2]
    relabelled = replace(job, overrides=(("design.config", "relabelled"),))
    record = finished(relabelled, out)
    assert record["status"] == "skipped" and record["overrides"] == {"design.config": "relabelled"}
    folder = job_folder(out, job)
    saved = (folder / "job.json").read_text()
    for text in ('{"config_hash": "cbd5', f'{{"config_hash": "{job.id}"}}', "[1]"):
        (folder / "job.json").write_text(text)
        assert finished(job, out) is None, text
    (folder / "job.json").write_text(saved)
    (folder / "design" / "design.npz").unlink()
    assert finished(job, out) is None


def test_a_running_dask_scheduler_by_address(sweep_file, tmp_path):
    from distributed import LocalCluster

    jobs = resolve(load_sweep(sweep_file))[1:]  # not the job that kills its worker
    with LocalCluster(n_workers=1, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None) \
            as cluster, \
            backend(1, cluster.scheduler_address) as where:
        assert where.description.startswith(f"the Dask scheduler at {cluster.scheduler_address}")
        assert statuses(execute(jobs, tmp_path, where, command="test", job_function=quick_job)) == ["done"] * 3


def test_damaged_jobs_are_redone_failures_recorded_complete_jobs_skipped(dask_run, serial, sweep_file, tmp_path,
                                                                          capsys, monkeypatch):
    out = tmp_path / "out"
    shutil.copytree(dask_run[0], out)
    ids = [j.id for j in dask_run[1]]
    (out / "jobs" / ids[0] / "job.json").unlink()  # killed after its last stage, before job.json
    (out / "jobs" / ids[1] / "job.json").unlink()  # killed mid-design: no marker, a damaged design
    (out / "jobs" / ids[1] / "design" / "stage.json").unlink()
    (out / "jobs" / ids[1] / "design" / "design.npz").write_bytes(b"truncated")
    write_scene(tmp_path / "extra", "broken", 'image = "missing.png"')
    base = load_sweep(sweep_file)
    spec = replace(base, scenes=base.scenes + (str(tmp_path / "extra" / "broken.toml"),))
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(InputError, match=r"broken.toml \(design.config = .clamp.\): views\[0\].target.image: file not found: .*missing.png"):
        main(spec, out, workers=1, scheduler=None, command="test")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before  # nothing ran, nothing was written
    # an image there when the sweep is resolved and gone when its jobs run: those jobs fail
    image = tmp_path / "extra" / "missing.png"
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(image)
    real = sweep_module.resolve
    monkeypatch.setattr(sweep_module, "resolve", lambda spec: (real(spec), image.unlink(missing_ok=True))[0])
    assert main(spec, out, workers=1, scheduler=None, command="test") == 1
    records = json.loads((out / "summary.json").read_text())["jobs"]
    assert statuses(records) == ["done", "done", "skipped", "skipped", "failed", "failed"]
    assert all("missing.png" in r["error"] for r in records[4:])
    assert "InputError" in (out / "jobs" / records[4]["id"] / "error.txt").read_text()
    assert "2 done, 2 skipped, 2 failed" in capsys.readouterr().out
    assert_same_as_serial(out, serial, ids)
    assert main(base, out, workers=1, scheduler=None, command="test") == 0  # the failures left out: all complete
    assert statuses(json.loads((out / "summary.json").read_text())["jobs"]) == ["skipped"] * 4
    summary = {p: p.read_bytes() for p in out.iterdir() if p.is_file()}
    for workers, scheduler, flag in ((0, None, "--workers"), (1, "local:0", "--scheduler")):  # refused; summary kept
        with pytest.raises(InputError, match=flag):
            main(base, out, workers=workers, scheduler=scheduler, command="test")
        assert {p: p.read_bytes() for p in out.iterdir() if p.is_file()} == summary


@pytest.mark.slow
def test_killed_sweep_completes_when_run_again(sweep_file, serial, tmp_path):
    code = ("import sys; from vdinv.sweep import load_sweep, main; "
            f"sys.exit(main(load_sweep({str(sweep_file)!r}), {str(tmp_path)!r}, workers=2, scheduler=None, "
            "command='test'))")
    driver = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not list(tmp_path.glob("jobs/*/job.json")) and time.monotonic() < deadline and driver.poll() is None:
        time.sleep(0.1)
    os.killpg(driver.pid, signal.SIGKILL)  # the driver and its workers, mid-sweep
    driver.wait()
    finished = {p.parent.name for p in tmp_path.glob("jobs/*/job.json")}
    assert 1 <= len(finished) < 4
    assert main(load_sweep(sweep_file), tmp_path, workers=2, scheduler=None, command="test") == 0
    records = json.loads((tmp_path / "summary.json").read_text())["jobs"]
    assert {r["id"] for r in records if r["status"] == "skipped"} == finished
    assert {r["status"] for r in records if r["id"] not in finished} == {"done"}
    assert_same_as_serial(tmp_path, serial, [r["id"] for r in records])


def test_a_suite_without_a_printer_runs_each_scene_on_its_own(tmp_path):
    """A gamut-mode scene (design.printer) runs on its printer, the others on the default; --printer
    puts every scene on one."""
    write_scene(tmp_path, "plain")
    (tmp_path / "gamut.toml").write_text(SCENE.format(name="gamut", left="color = [1.0, 0.0, 0.0]").replace(
        "[design]\n", '[design]\nprinter = "fdm-4color"\n'))
    jobs = {j.scene.name: j.printer for j in resolve(suite_spec(tmp_path))}
    assert jobs == {"gamut": "fdm-4color", "plain": "polyjet-j850"}
    assert {j.printer for j in resolve(suite_spec(tmp_path, printers=("ideal",)))} == {"ideal"}


def test_an_axis_that_only_differs_from_scene_to_scene_is_not_one():
    """A suite's scenes on their own printers: the printer is the scene's, not a row of the heat maps."""
    from vdinv.sweep_report import varying_axes

    records = [{"scene": "a", "overrides": {}, "printer": "p1"}, {"scene": "b", "overrides": {}, "printer": "p2"}]
    assert varying_axes(records) == []
    assert varying_axes(records + [{"scene": "a", "overrides": {}, "printer": "p2"}]) == ["printer"]


def test_a_new_sweep_withdraws_the_whole_summary_of_the_last(tmp_path):
    from vdinv.sweep_report import withdraw_summary

    names = ("summary.json", "summary.md", "index.html", "heatmap_mean.png", "notes.txt")
    for name in names:
        (tmp_path / name).write_text("the last sweep's")
    withdraw_summary(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # what is not the summary stays


DRIVER = """
import time
from vdinv.sweep import backend
with backend(2) as where:
    pool = where.new_executor()
    futures = [pool.submit(time.sleep, 600) for _ in range(2)]  # both workers busy
    while len(pool._processes) < 2:
        time.sleep(0.1)
    print(" ".join(map(str, pool._processes)), flush=True)
    time.sleep(600)
"""


def test_local_workers_end_when_their_driver_is_killed(tmp_path):
    """A driver killed with SIGKILL (no handler runs) leaves no worker behind: each notices that its
    parent has gone within PARENT_POLL_S and exits, instead of finishing its jobs orphaned."""
    driver = subprocess.Popen([sys.executable, "-c", DRIVER], stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in driver.stdout.readline().split()]
    assert len(workers) == 2
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 20 * sweep_module.PARENT_POLL_S
    alive = workers
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [p for p in workers if _running(p)]
    for p in alive:  # do not leave them to the rest of the suite
        os.kill(p, signal.SIGKILL)
    assert not alive, f"workers {alive} outlived their driver"


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_terminated_sweep_stops_its_workers_at_once_and_exits_143(tmp_path):
    """SIGTERM to a sweep whose two workers are busy with long jobs (a third queued), the driver
    started as under a shell's ``&`` (SIGINT ignored, which its spawned workers inherit): it exits
    with 143 within seconds and leaves no worker, where it used to wait for every running and
    queued job (minutes) or, with SIGINT ignored, for ever; and no warning of leaked semaphores."""
    root = tmp_path / "long"
    for name in ("a", "b", "c"):
        write_scene(root / "scenes", name)
        path = root / "scenes" / f"{name}.toml"
        path.write_text(path.read_text().replace("steps = 20", "steps = 1000000"))
    (root / "sweep.toml").write_text('scenes = ["scenes/*.toml"]\nstages = ["design"]\n')
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, "-m", "vdinv.cli", "sweep", str(root / "sweep.toml"), "--out",
                               str(out), "--workers", "2"], stderr=subprocess.PIPE, text=True,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 240  # the workers start and compile, then their jobs checkpoint
        while len(list(out.glob("jobs/*/design/checkpoint.npz"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.5)
        assert len(list(out.glob("jobs/*/design/checkpoint.npz"))) == 2, "two jobs were running"
        workers = [int(p) for p in subprocess.run(["pgrep", "-P", str(driver.pid)], capture_output=True,
                                                  text=True).stdout.split()]
        started = time.monotonic()
        driver.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=60) == 143
        assert time.monotonic() - started < 30
        err = driver.stderr.read()  # to its end: the resource tracker's warnings come after the driver's exit
        assert "sweep: terminated; rerun the same command to resume" in err
        assert "leaked semaphore" not in err, err  # the stopped workers' tqdm locks (2 of them) were left behind
        time.sleep(1.0)
        assert not [p for p in workers if _running(p)]
    finally:
        if driver.poll() is None:
            driver.kill()
        for p in subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split():
            os.kill(int(p), signal.SIGKILL)
