"""The end-to-end run: every stage saved, a run folder with its configuration, and resumption from
the last finished stage."""

import json

import numpy as np
import pytest

from vdinv.cli import EXIT_INTERNAL, main
from vdinv.designs import Design, save
from vdinv.run_stage import STAGES

SCENE = """
name = "tiny-run"
[grid]
nx = 4
ny = 4
pitch_mm = 0.5
max_height_mm = 1.0
colors = "faces"
[design.optimizer]
steps = 20
subdivide_levels = 1
[check]
spp = 8
[finetune]
iterations = 4
color_iterations = 2
spp = 2
[[views]]
azimuth_deg = 0.0
elevation_deg = 45.0
projection = "perspective"
distance_mm = 20.0
fov_deg = 8.0
resolution = [16, 16]
target = { color = [0.2, 0.6, 0.3] }
[[views]]
azimuth_deg = 180.0
elevation_deg = 45.0
projection = "perspective"
distance_mm = 20.0
fov_deg = 8.0
resolution = [16, 16]
target = { color = [0.6, 0.2, 0.3] }
"""


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SCENE)
    return path


def test_a_run_writes_every_stage_and_resumes_after_a_failure(scene_file, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    import vdinv.run_stage as run_stage

    real = run_stage.gallery

    def broken(*args, **kwargs):
        raise RuntimeError("the renderer fell over")

    monkeypatch.setattr(run_stage, "gallery", broken)
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", str(out)]) == EXIT_INTERNAL
    assert "internal error: RuntimeError: the renderer fell over" in capsys.readouterr().err  # one line, no traceback
    done_before = {s: (out / s / "stage.json").is_file() for s in STAGES[:-1]}
    assert done_before == {"design": True, "printability": True, "export": True, "check": True, "finetune": True,
                           "gallery": False}
    mtimes = {s: (out / s / "stage.json").stat().st_mtime_ns for s in STAGES[:5]}
    monkeypatch.setattr(run_stage, "gallery", real)
    capsys.readouterr()
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for stage in STAGES[:5]:
        assert f"{stage:<13} reused" in printed
        assert (out / stage / "stage.json").stat().st_mtime_ns == mtimes[stage]  # not redone
    assert "gallery       done" in printed
    verdict = json.loads((out / "metrics.json").read_text())["verdict"]
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", str(out), "--fail-on-check"]) == (
        1 if verdict == "fail" else 0)
    config = json.loads((out / "config.json").read_text())
    assert set(config) >= {"key", "command", "scene", "printer", "versions", "seeds"}
    assert set(config["versions"]) == {"vdinv", "mitsuba", "drjit", "variant", "llvm"}
    for name in ("index.html", "report.md", "metrics.json", "run.log", "export/design.3mf", "finetune/design.npz",
                 "finetune/after/check.json", "gallery/oblique_0.png", "printability/printability.json"):
        assert (out / name).is_file(), name
    assert "gallery: done" in (out / "run.log").read_text()
    # A stage redone after an earlier one was starts afresh: a checkpoint left in its folder (here one of
    # another run) is not its own any more.
    from vdinv.checkpoints import save_checkpoint

    save_checkpoint(out / "finetune" / "finetune_checkpoint.npz", "another run", {}, {})
    (out / "design" / "metrics.json").unlink()
    capsys.readouterr()
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", str(out)]) == 0
    assert "finetune      done" in capsys.readouterr().out
    # A run stopped while it redoes a stage leaves that stage and every later one without its marker,
    # so the report shows none of their earlier results (here a finished fine-tuning of the same key).
    import vdinv.check_stage as check_stage

    (out / "export" / "design.glb").unlink()
    monkeypatch.setattr(check_stage, "check", broken)
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", str(out)]) == EXIT_INTERNAL
    assert [s for s in STAGES[:-1] if (out / s / "stage.json").is_file()] == ["design", "printability", "export"]
    assert (out / "finetune" / "after" / "check.json").is_file()
    assert not any((out / name).exists() for name in ("metrics.json", "report.md", "index.html"))  # withdrawn
    assert main(["report", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["verdict"] == "not checked" and metrics["missing"] == ["check", "finetune", "gallery"]
    assert metrics["stages"]["check"] == "failed (RuntimeError: the renderer fell over)"  # run.log's last line
    assert metrics["views"][0]["after_mean_delta_e"] is None
    assert metrics["stages"]["finetune"] == "to be redone (after export)"  # the first stage redone


def test_an_interrupted_run_says_how_to_resume_it_and_logs_where_it_stopped(scene_file, tmp_path, monkeypatch,
                                                                            capsys):
    """Without --out a run makes a new folder each time, so the interrupt names the folder to give
    (the same command would start afresh); run.log says which stage was interrupted, and the rerun
    that its design resumes from its checkpoint."""
    import vdinv.design_stage as design_stage

    real, resumed = design_stage.optimize, []

    def stopped_at_step_10(*args, **kwargs):
        def progress(t, loss):
            if t == 10:
                raise KeyboardInterrupt
        return real(*args, **{**kwargs, "progress": progress, "checkpoint_every": 5})

    monkeypatch.setattr(design_stage, "optimize", stopped_at_step_10)
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scene_file), "--printer", "polyjet-j850"]) == 130
    (folder,) = (tmp_path / "runs" / "tiny-run").iterdir()
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"vdinv run: interrupted; rerun it with --out runs/tiny-run/{folder.name} to resume")  # after the progress bar
    assert (folder / "run.log").read_text().splitlines()[-1].endswith("  design: interrupted")

    def stopped_again(*args, resume=None, **kwargs):
        resumed.append(resume is not None and resume.step == 10)
        raise KeyboardInterrupt

    monkeypatch.setattr(design_stage, "optimize", stopped_again)
    assert main(["run", str(scene_file), "--printer", "polyjet-j850", "--out", f"runs/tiny-run/{folder.name}"]) == 130
    assert resumed == [True]
    assert "interrupted; rerun the same command to resume" in capsys.readouterr().err
    assert (folder / "run.log").read_text().splitlines()[-2].endswith("  design: started (resumes from its checkpoint)")


def test_an_unprintable_design_stops_before_rendering_and_still_reports(tmp_path):
    scene_file = tmp_path / "thin.toml"
    scene_file.write_text(SCENE.replace("pitch_mm = 0.5", "pitch_mm = 0.3"))
    out = tmp_path / "run"
    assert main(["run", str(scene_file), "--printer", "fdm-4color", "--out", str(out)]) == 1  # 0.3 mm < one line
    assert json.loads((out / "printability" / "printability.json").read_text())["printable"] is False
    assert not (out / "export").exists() and not (out / "check").exists() and (out / "index.html").is_file()


def test_an_unprintable_design_on_the_scenes_own_printer_names_it(tmp_path, capsys):
    scene_file = tmp_path / "thinner.toml"
    # bars of 0.05 mm, under the PolyJet's minimum feature of 0.1 mm, framed by a narrower field of view
    scene_file.write_text(SCENE.replace("pitch_mm = 0.5", "pitch_mm = 0.05").replace("fov_deg = 8.0", "fov_deg = 0.8"))
    assert main(["run", str(scene_file), "--out", str(tmp_path / "run")]) == 1
    assert "unprintable on polyjet-j850" in capsys.readouterr().out


def test_a_folder_of_an_earlier_run_is_cleared_and_one_of_another_scene_refused(tmp_path, capsys):
    """An earlier run of this scene with another key leaves nothing to resume or report (here a
    passing check and a damaged checkpoint); the run folder of another scene is left alone."""
    scene_file = tmp_path / "thin.toml"
    scene_file.write_text(SCENE.replace("pitch_mm = 0.5", "pitch_mm = 0.3"))
    out = tmp_path / "run"
    for name in ("check/check.json", "finetune/after/check.json"):
        (out / name).parent.mkdir(parents=True)
        (out / name).write_text(json.dumps({"pass": True}))
    (out / "design").mkdir()
    (out / "design" / "checkpoint.npz").write_bytes(b"not a checkpoint")
    (out / "figures").mkdir()
    (out / "figures" / "view_5_delta_e.png").write_bytes(b"")  # the earlier run's report
    (out / "metrics.json").write_text(json.dumps({"key": "an earlier key", "verdict": "pass"}))
    (out / "config.json").write_text(json.dumps({"key": "an earlier key", "scene": {"name": "tiny-run"}}))
    assert main(["run", str(scene_file), "--printer", "fdm-4color", "--out", str(out)]) == 1  # unprintable
    assert not (out / "check").exists() and not (out / "finetune").exists()
    assert not (out / "figures" / "view_5_delta_e.png").exists()
    assert json.loads((out / "metrics.json").read_text())["verdict"] == "unprintable"
    assert "unprintable on fdm-4color" in capsys.readouterr().out
    assert "removed the stages of an earlier run" in (out / "run.log").read_text()

    other = tmp_path / "other"
    (other / "check").mkdir(parents=True)
    (other / "config.json").write_text(json.dumps({"key": "k", "scene": {"name": "figure1-rgb"}}))
    assert main(["run", str(scene_file), "--printer", "fdm-4color", "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--out" in err and "'figure1-rgb'" in err
    assert sorted(p.name for p in other.iterdir()) == ["check", "config.json"]


def test_a_stage_counts_as_done_only_while_its_outputs_are_there_and_readable(tmp_path):
    """A resumed run redoes a stage whose files went missing or were damaged (and so every stage
    after it) instead of reusing it, or stopping with an internal error when it reads them."""
    from vdinv.check_stage import check_files
    from vdinv.run_stage import stage_done as _done

    folder = tmp_path / "stage"
    folder.mkdir()
    (folder / "stage.json").write_text(json.dumps({"stage": "x", "key": "k", "seconds": 1.0}))
    (folder / "design.npz").write_bytes(b"")
    assert not _done(folder, "k", "design", 1)  # its metrics.json is gone
    (folder / "metrics.json").write_text("{bad")
    assert not _done(folder, "k", "design", 1)
    (folder / "metrics.json").write_text("{}")
    assert not _done(folder, "k", "design", 1)  # its design.npz is damaged (later stages load it)
    save(Design(np.ones((2, 2)), np.full((2, 2, 3), 0.5), 0.5), folder / "design.npz")
    assert _done(folder, "k", "design", 1) and not _done(folder, "another key", "design", 1)
    for text, done in (("{bad", False), ("[]", False), ('{"printable": "yes"}', False), ('{"printable": true}', True)):
        (folder / "printability.json").write_text(text)
        assert _done(folder, "k", "printability", 1) is done, text
    for name in check_files(2)[1:]:
        (folder / name).parent.mkdir(exist_ok=True)
        (folder / name).write_bytes(b"")
    (folder / "check.json").write_text('{"views": []}')
    assert not _done(folder, "k", "check", 2)  # a check.json without its views


def test_fine_tuning_without_the_check_stage_checks_its_start_itself(scene_file, tmp_path):
    """A run of the design and finetune stages only: fine-tuning has no check stage to start from,
    so it checks the design itself (its ``before/``); it used to fail, asking for ``check/``."""
    from vdinv.printers import load_printer
    from vdinv.run_stage import run
    from vdinv.scenes import load_scene

    out = tmp_path / "run"
    result = run(load_scene(scene_file), load_printer("polyjet-j850"), out, command="test",
                 stages=("design", "finetune"), progress=False)
    assert result["stages"]["check"] == "skipped" and result["stages"]["finetune"] == "done"
    assert (out / "finetune" / "before" / "check.json").is_file() and not (out / "check").exists()
    assert json.loads((out / "finetune" / "finetune.json").read_text())["before_check"] == str(
        (out / "finetune" / "before").resolve())


def test_a_second_run_into_a_folder_in_use_is_refused(scene_file, tmp_path, capsys):
    """While one process holds a run folder (its lock), a second run into it is refused before it
    writes anything; the lock goes with the first run."""
    from vdinv.io import folder_lock

    out = tmp_path / "out"
    with folder_lock(out, "vdinv run"):  # as a run in another process holds it
        assert main(["run", str(scene_file), "--printer", "fdm-4color", "--out", str(out)]) == 2
        assert f"{out}: another vdinv run is writing into this folder now" in capsys.readouterr().err
        assert sorted(p.name for p in out.iterdir()) == [".vdinv.lock"]
    assert main(["run", str(scene_file), "--printer", "fdm-4color", "--out", str(out)]) == 0  # the lock released
