"""The design, predict and run commands: their files, their JSON, resumption."""

import json
from pathlib import Path

import numpy as np
import pytest

import vdinv.design_stage as design_stage
from vdinv.cli import main
from vdinv.designs import load
from vdinv.scenes import load_scene

SCENE = """name = "tiny"
[grid]
nx = 8
ny = 8
pitch_mm = 0.5
max_height_mm = 2.0
colors = "{colors}"
[render]
lateral_samples = 1
[design]
config = "subdivide+clamp+perturb"
checkpoint_every = 5
{printer}
[design.optimizer]
steps = 24
subdivide_levels = 1
perturb_every = 7
[[views]]
azimuth_deg = 0.0
elevation_deg = 45.0
extent_mm = 6.0
resolution = [24, 24]
target = {{ color = [0.0, 1.0, 0.0] }}
[[views]]
azimuth_deg = 180.0
elevation_deg = 50.0
projection = "perspective"
distance_mm = 20.0
fov_deg = 30.0
resolution = [24, 20]
target = {{ hex = "#ff0000" }}
"""


def write_scene(path, colors, printer=None):
    """The tiny scene with colours per bar or per face, in gamut mode over ``printer`` when given."""
    path.write_text(SCENE.format(colors=colors, printer="" if printer is None else f"printer = {json.dumps(printer)}"))
    return path


@pytest.fixture(params=["bar", "faces"])
def colors(request):
    return request.param


@pytest.fixture
def scene_file(tmp_path, colors):
    return write_scene(tmp_path / "tiny.toml", colors)


def test_design_writes_the_contract(scene_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out)]) == 0
    design = load(out / "design.npz")
    assert design.heights.shape == (8, 8) and design.pitch_mm == 0.5
    for i in range(2):
        for kind in ("target", "predicted"):
            assert (out / "views" / f"view_{i}_{kind}.exr").is_file()
            assert (out / "views" / f"view_{i}_{kind}.png").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert [v["index"] for v in metrics["views"]] == [0, 1]
    for v in metrics["views"]:
        assert set(v["delta_e_2000"]) >= {"mean", "median", "p95", "max", "frac_over_3"} and v["mse"] >= 0
    assert set(metrics["overall"]) == {"mean_delta_e_2000", "worst_view_mean_delta_e_2000"}
    assert not (out / "checkpoint.npz").exists()
    assert "worst view" in capsys.readouterr().out

    again = tmp_path / "again"
    assert main(["predict", str(out / "design.npz"), str(scene_file), "--out", str(again), "--step", "box"]) == 0
    assert json.loads((again / "metrics.json").read_text()) == metrics


def design_interrupted(monkeypatch, args, step=None):
    """``vdinv design ARGS``, stopped by Ctrl-C just after it writes its checkpoint of ``step``
    (default: its first); the real checkpoint writer is back afterwards."""
    real = design_stage._save_checkpoint

    def save_then_die(path, ckpt, key):
        real(path, ckpt, key)
        if step is None or ckpt.step == step:
            raise KeyboardInterrupt

    monkeypatch.setattr(design_stage, "_save_checkpoint", save_then_die)
    assert main(["design", *map(str, args)]) == 130
    monkeypatch.setattr(design_stage, "_save_checkpoint", real)


@pytest.mark.parametrize("printer", [None, "polyjet-j850"])
def test_interrupted_design_resumes_to_the_same_result(colors, printer, tmp_path, monkeypatch, capsys):
    scene_file = write_scene(tmp_path / "tiny.toml", colors, printer)
    full = tmp_path / "full"
    assert main(["design", str(scene_file), "--out", str(full)]) == 0
    cut = tmp_path / "cut"
    design_interrupted(monkeypatch, [scene_file, "--out", cut], step=15)
    assert capsys.readouterr().err.strip().endswith("interrupted; rerun it with --resume to continue from its last "
                                                    "checkpoint")
    assert (cut / "checkpoint.npz").is_file() and not (cut / "design.npz").exists()
    starts, optimize = [], design_stage.optimize
    monkeypatch.setattr(design_stage, "optimize", lambda *a, **k: starts.append(k["resume"].step) or optimize(*a, **k))
    assert main(["design", str(scene_file), "--out", str(cut), "--resume"]) == 0
    assert starts == [15]  # continued from the checkpoint, not started afresh
    a, b = load(full / "design.npz"), load(cut / "design.npz")
    np.testing.assert_array_equal(a.heights, b.heights)
    np.testing.assert_array_equal(a.render_colors, b.render_colors)
    if printer is not None:
        with np.load(full / "palette_weights.npz") as wa, np.load(cut / "palette_weights.npz") as wb:
            np.testing.assert_array_equal(wa["weights"], wb["weights"])


def test_a_design_stopped_before_any_checkpoint_says_to_start_again(tmp_path, monkeypatch, capsys):
    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(design_stage, "optimize", stop)
    out = tmp_path / "out"
    assert main(["design", str(write_scene(tmp_path / "a.toml", "bar")), "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip().endswith("interrupted; it stopped before its first checkpoint: rerun the "
                                                    "same command to start again")


def test_a_design_stopped_before_its_first_checkpoint_beside_another_runs_says_to_start_again(tmp_path, monkeypatch,
                                                                                              capsys):
    """The folder holds another scene's checkpoint, which --resume would refuse: the hint of a run
    stopped before it saved one of its own is to start again."""
    out = tmp_path / "out"
    design_interrupted(monkeypatch, [write_scene(tmp_path / "a.toml", "bar"), "--out", out])
    assert capsys.readouterr().err.strip().endswith("rerun it with --resume to continue from its last checkpoint")

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(design_stage, "optimize", stop)
    assert main(["design", str(write_scene(tmp_path / "b.toml", "faces")), "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip().endswith("interrupted; it stopped before its first checkpoint: rerun the "
                                                    "same command to start again")
    assert main(["design", str(tmp_path / "a.toml"), "--out", str(out), "--resume"]) == 130  # its own: resume it
    assert capsys.readouterr().err.strip().endswith("rerun it with --resume to continue from its last checkpoint")


def test_a_design_into_a_folder_another_design_writes_is_refused(tmp_path, capsys):
    from vdinv.io import folder_lock

    out = tmp_path / "out"
    with folder_lock(out, "vdinv design"):  # as a design in another process holds it
        assert main(["design", str(write_scene(tmp_path / "a.toml", "bar")), "--out", str(out)]) == 2
    assert f"{out}: another vdinv design is writing into this folder now" in capsys.readouterr().err
    assert not (out / "design.npz").exists() and not (out / "scene.json").exists()


def test_a_design_stopped_before_its_first_checkpoint_leaves_no_earlier_design(tmp_path, monkeypatch, capsys):
    """A second design into the same folder, of another scene, stopped at once: the first run's
    design, history and metrics are gone, so no command reads them as this scene's."""
    out = tmp_path / "out"
    assert main(["design", str(write_scene(tmp_path / "a.toml", "bar")), "--out", str(out)]) == 0
    design_interrupted(monkeypatch, [write_scene(tmp_path / "b.toml", "faces"), "--out", out])
    assert not any((out / name).exists() for name in ("design.npz", "history.json", "metrics.json"))
    capsys.readouterr()
    assert main(["check", str(out), str(tmp_path / "b.toml"), "--out", str(tmp_path / "c")]) == 2
    assert "design.npz" in capsys.readouterr().err


def test_resume_refuses_another_scenes_checkpoint(scene_file, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    design_interrupted(monkeypatch, [scene_file, "--out", out])
    assert main(["design", str(scene_file), "--out", str(out), "--resume", "--steps", "30"]) == 2
    assert "a checkpoint of another run" in capsys.readouterr().err


def test_resume_names_a_checkpoint_of_this_run_that_lacks_what_it_needs(tmp_path, capsys, monkeypatch):
    """A checkpoint with this run's key but a missing array, an array of the wrong shape for its
    step (the grid is subdivided at step 12), a step outside the run, a broken generator state, NaN
    parameters, a negative second moment, or heights or colours outside what the clamped run keeps
    them in is a one-line error naming the file, exit 2, before any step runs, not an internal error."""
    scene_file = write_scene(tmp_path / "tiny.toml", "faces")
    out = tmp_path / "out"
    design_interrupted(monkeypatch, [scene_file, "--out", out], step=15)
    ckpt = out / "checkpoint.npz"
    with np.load(ckpt) as data:
        good = {k: data[k] for k in data.files}
    meta = json.loads(str(good["meta"]))
    assert good["h"].shape == (8, 8)  # split at step 12 from the 4 x 4 start
    cases = [({k: v for k, v in good.items() if k != "history"}, "history: expected a float array of shape (15,)"),
             ({**good, "h": good["h"][::2, ::2]}, "h: expected a float array of shape (8, 8)"),
             ({**good, "meta": json.dumps({**meta, "step": 24})}, "step: 24, outside [1, 23]"),
             ({**good, "meta": json.dumps({**meta, "rng": {"state": 1}})}, "rng: not a generator state"),
             # a state word out of uint64's range (OverflowError, an internal error before), or not an integer
             ({**good, "meta": json.dumps({**meta, "rng": {**meta["rng"], "state": {**meta["rng"]["state"], "state": -1}}})},
              "rng: not a generator state"),
             ({**good, "meta": json.dumps({**meta, "rng": {**meta["rng"], "state": {**meta["rng"]["state"], "state": 1.5}}})},
              "rng: not a generator state (numpy changes it when it takes it)"),
             ({**good, "meta": json.dumps({**meta, "accepted": "x"})}, "accepted: missing or of the wrong type"),
             ({**good, "h": np.full_like(good["h"], np.nan)}, "h: contains NaN or infinite values"),
             ({**good, "vc": -np.ones_like(good["vc"])}, "vc: negative values in a second moment"),
             ({**good, "h": np.full_like(good["h"], 2.5)}, "h: values from 2.5 to 2.5, outside the run's [0, 2]"),
             ({**good, "c": good["c"] + 1.0}, "c: colours outside [0, 1], which a clamped run never leaves")]
    capsys.readouterr()
    for arrays, message in cases:
        np.savez(ckpt, **arrays)
        assert main(["design", str(scene_file), "--out", str(out), "--resume"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"vdinv design: error: {ckpt}: a damaged checkpoint ({message}") and "\n" not in err, err
    np.savez(ckpt, **good)
    assert main(["design", str(scene_file), "--out", str(out), "--resume"]) == 0


def test_a_folder_rewritten_half_way_keeps_no_summary_of_the_run_before(scene_file, tmp_path, monkeypatch, capsys):
    """metrics.json goes first and comes back last: a predict that stops after its first image
    leaves no metrics.json beside files of two runs."""
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out), "--steps", "2"]) == 0
    import vdinv.predict_stage as predict_stage

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(predict_stage, "write_view", full)
    assert main(["predict", str(out / "design.npz"), str(scene_file), "--out", str(out)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert not (out / "metrics.json").exists() and (out / "design.npz").is_file()


def test_a_scene_with_fewer_views_leaves_no_view_files_of_the_run_before(scene_file, tmp_path):
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out), "--steps", "2"]) == 0
    (out / "views" / "notes.txt").write_text("a user's file")
    one_view = tmp_path / "one.toml"
    text = scene_file.read_text()
    one_view.write_text(text[:text.rindex("[[views]]")])
    assert main(["predict", str(out / "design.npz"), str(one_view), "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "views").iterdir()) == [
        "notes.txt", "view_0_predicted.exr", "view_0_predicted.png", "view_0_target.exr", "view_0_target.png"]
    assert len(json.loads((out / "metrics.json").read_text())["views"]) == 1


def test_bad_input_leaves_the_run_before_in_place(scene_file, tmp_path, capsys):
    """A target that cannot be read stops predict before it withdraws the folder's summary."""
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out), "--steps", "2"]) == 0
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    broken = tmp_path / "broken.toml"
    broken.write_text(scene_file.read_text().replace('{ hex = "#ff0000" }', '{ image = "missing.png" }'))
    assert main(["predict", str(out / "design.npz"), str(broken), "--out", str(out)]) == 2
    assert "missing.png" in capsys.readouterr().err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_predict_rejects_a_design_of_another_grid(scene_file, tmp_path, capsys):
    out = tmp_path / "out"
    main(["design", str(scene_file), "--out", str(out), "--steps", "2"])
    other = tmp_path / "other.toml"
    other.write_text(scene_file.read_text().replace("nx = 8", "nx = 16"))
    assert main(["predict", str(out / "design.npz"), str(other), "--out", str(tmp_path / "p")]) == 2
    assert f"{out / 'design.npz'}: has 8 x 8 bars, the scene's grid is 16 x 8" in capsys.readouterr().err


def test_predict_rejects_a_design_whose_bar_holds_a_perspective_eye(tmp_path, capsys):
    """The scene's eye stands above its max_height_mm, so the scene is valid; a taller design from
    elsewhere puts a bar around that eye, and predict names the design's heights and the view."""
    from vdinv.designs import Design, save

    scene = tmp_path / "near.toml"
    scene.write_text(SCENE.format(colors="bar", printer="").replace("distance_mm = 20.0",
                                                                    "distance_mm = 3.0\ntarget_mm = [1.0, 2.2, 0.0]"))
    heights = np.full((8, 8), 1.0)
    heights[4, 5] = 3.0  # the eye: (1 + 3 cos 50, 2.2, 3 sin 50) = (2.93, 2.2, 2.30) mm, over bar (4, 5)
    design = save(Design(heights, np.full((8, 8, 3), 0.5), 0.5), tmp_path / "tall.npz")
    assert main(["predict", str(design), str(scene), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert f"{design}: heights: the eye at (2.928, 2.2, 2.298) mm is inside bar (iy, ix) = (4, 5)" in err, err
    assert "(views[1])" in err and "Traceback" not in err
    heights[4, 5] = 2.0
    save(Design(heights, np.full((8, 8, 3), 0.5), 0.5), design)
    assert main(["predict", str(design), str(scene), "--out", str(tmp_path / "p")]) == 0


def test_default_scene_is_packaged():
    from vdinv.cli import _scene

    scene = _scene(None)
    assert scene.name == "figure1-rgb" and len(scene.views) == 3
    assert load_scene(Path(__file__).parents[1] / "scenes" / "figure1-rgb.toml").views == scene.views


def test_resume_without_a_checkpoint_says_it_starts_afresh(tmp_path, capsys):
    scene_file = write_scene(tmp_path / "tiny.toml", "bar")
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out), "--resume", "--steps", "2"]) == 0
    assert f"--resume: no checkpoint.npz in {out}; starting from the beginning" in capsys.readouterr().out
    assert (out / "design.npz").is_file()
