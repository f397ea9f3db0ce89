"""Bad input anywhere on the command line: one line naming the field, exit code 2, no traceback;
an error in vdinv itself: one line and exit code 3 (1 stays a failed check)."""

import json

from pathlib import Path

import numpy as np
import pytest

from vdinv.cli import EXIT_INTERNAL, main
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.imaging import write_exr

SCENE = """
name = "t"
[grid]
nx = 4
ny = 4
pitch_mm = 0.5
max_height_mm = 1.0
[render]
background = [0.0, 0.0, 0.0]
[design]
config = "clamp"
[[views]]
elevation_deg = 45.0
extent_mm = 4.0
resolution = [16, 16]
target = { color = [0.0, 1.0, 0.0] }
"""


@pytest.fixture
def files(tmp_path):
    design = tmp_path / "design.npz"
    save(Design(np.full((4, 4), 0.5), np.full((4, 4, 3), 0.5), 0.5), design)
    return tmp_path, design


def _run(args, capsys, code=2):
    assert main([str(a) for a in args]) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("edit, message", [
    (("nx = 4", "nx = nan"), "grid.nx: expected an integer, got nan"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nkind = "area"\nelevation_deg = 0.3'),
     "lighting.elevation_deg: 0.3 is outside the valid range [0.5, 90]"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nkind = "area"\nelevation_deg = 90.0\ndistance_mm = 0.5'),
     "lighting.distance_mm: 0.5 puts the light inside the print, at (1, 1, 0.5) mm"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nkind = "area"\nsize_mm = 1e-300'),
     "lighting.size_mm: 1e-300 is outside the valid range [0.01, 1e+06]"),
    (('config = "clamp"', 'config = "clamp"\n[design.optimizer]\nsteps = 1000000000'),
     "design.optimizer.steps: 1000000000 is outside the valid range [1, 1000000]"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nsize_mm = 5.0'),
     'lighting.size_mm: applies only to kind = "area", not to the environment'),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nkind = "environment"\nambient = 0.0'),
     'lighting.ambient: applies only to kind = "area", not to the environment'),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nradiance = [1.0, 0.0, 1.0]'),
     "lighting.radiance: each channel must lie in [1e-06, 1e+06] (renders are divided by the white reference's), "
     "got [1.0, 0.0, 1.0]"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nradiance = [1e-300, 1e-300, 1e-300]'),  # black in float32
     "lighting.radiance: each channel must lie in [1e-06, 1e+06]"),
    (('config = "clamp"', 'config = "clamp"\n[lighting]\nradiance = [1e308, 1e308, 1e308]'),
     "lighting.radiance: values must lie in [0, 1e+06]"),
    (("elevation_deg = 45.0", "elevation_deg = 1e-300"), "views[0].elevation_deg: 1e-300 is outside the valid range [0.5, 90]"),
    (("extent_mm = 4.0", 'projection = "perspective"\ndistance_mm = 0.001\nfov_deg = 20.0'),
     "views[0].distance_mm: 0.001 puts the eye inside the print"),
    (("extent_mm = 4.0", 'projection = "perspective"\ndistance_mm = 10.0\nfov_deg = 20.0\ntarget_mm = [1.0, 1.0, -8.0]'),
     "views[0].target_mm: z = -8 puts the eye below the plate's top, at z = -0.929 mm; the eye must look from z >= 0: "
     "raise z to at least -7.07"),
    (("extent_mm = 4.0", "extent_mm = 1e308"), "views[0].extent_mm: 1e+308 is outside the valid range (0, 1e+06]"),
    (("resolution = [16, 16]", "resolution = [8192, 4096]"), "views: 33554432 pixels in all; at most 16777216"),
    (('config = "clamp"', 'config = "clamp"\n[finetune]\nheight_gradient = "projective"'),
     "finetune.height_gradient: 'projective' moves heights through the perspective views, and this scene has none"),
    (('background = [0.0, 0.0, 0.0]\n[design]\nconfig = "clamp"\n[[views]]\nelevation_deg = 45.0\nextent_mm = 4.0',
      'background = [0.0, 0.0, 0.5]\n[design]\nconfig = "clamp"\n[finetune]\nheight_gradient = "projective"\n'
      '[[views]]\nelevation_deg = 45.0\nprojection = "perspective"\ndistance_mm = 20.0\nfov_deg = 20.0'),
     "finetune.height_gradient: 'projective' gives no gradient where a silhouette moves over the background, so it "
     "needs render.background = [0, 0, 0]"),
    (("resolution = [16, 16]", "resolution = [16, inf]"), "views[0].resolution: expected an integer, got inf"),
    (("background = [0.0, 0.0, 0.0]", 'background = "black"'), "render.background: expected an array, got 'black'"),
    (('config = "clamp"', "config = 3"), "design.config: expected a string, got 3"),
    (("color = [0.0, 1.0, 0.0]", "hex = 65280"), "views[0].target.hex: expected a string, got 65280"),
    (("color = [0.0, 1.0, 0.0]", "color = [0.0, 2.0, 0.0]"), "views[0].target.color: values must lie in [0, 1]"),
    (("color = [0.0, 1.0, 0.0]", 'pattern = "stripes", colors = [[0.0, 0.0], [1.0, 1.0, 1.0]]'),
     "views[0].target.colors: expected an array of real numbers with rows of equal length"),
    (("color = [0.0, 1.0, 0.0]", 'color = ["0", "1", "0"]'), "views[0].target.color: expected an array of real numbers"),
    (("extent_mm = 4.0", "extent_mm = 4.0\ntarget_mm = [100.0, 0.0, 0.0]"), "views[0]: no pixel of this view sees the grid"),
    (("pitch_mm = 0.5\n", ""), "grid.pitch_mm: missing: this key is required"),
    (("nx = 4", "nx = 4.0"), "grid.nx: expected an integer, got 4.0 (write it without a decimal point)"),
    (("background = [0.0, 0.0, 0.0]", "background = [0.0, 0.0, 0.0]\nbase_depth_mm = 1e300"),
     "render.base_depth_mm: 1e+300 is outside the valid range [0, 10000]"),
    (("background = [0.0, 0.0, 0.0]", "background = [0.0, 0.0, 0.0]\ntau_mm = 1e300"),
     "render.tau_mm: 1e+300 is outside the valid range (0, 10000]"),
    (("background = [0.0, 0.0, 0.0]", 'background = [0.0, 0.0, 0.0]\nshading = "sun"'),
     "render.shading: unknown value 'sun'; valid: none, sky"),
    (("background = [0.0, 0.0, 0.0]", 'background = [0.0, 0.0, 0.0]\nshading = "sky"\nshading_samples = 24'),
     "render.shading_samples: 24: a power of two from 1 to 65536 is required"),
    (("background = [0.0, 0.0, 0.0]", 'background = [0.0, 0.0, 0.0]\nshading = "sky"'
                                      '\n[lighting]\nkind = "area"\nelevation_deg = 50.0'),
     'render.shading: "sky" lights the faces as the uniform environment does, and this scene\'s lighting.kind is '
     '"area"'),
    (("color = [0.0, 1.0, 0.0]", 'pattern = "stripes", period_px = 1e-310'),
     "views[0].target.period_px: 1e-310 is outside the valid range [1, 1e+06]"),
    (('name = "t"', 'name = "../escape"'), "name: '../escape': 1 to 100 letters, digits"),
    (('config = "clamp"', 'config = "clamp"\n[check]\nseed = 50000000000000000000'),
     "check.seed: 50000000000000000000 is outside the valid range [0, 4294967295]"),
    (('config = "clamp"', 'config = "clamp"\n[check]\nmax_noise = -1.0'),
     "check.max_noise: -1.0 is outside the valid range [0, inf)"),
    (('config = "clamp"', 'config = "clamp"\n[check]\nmax_noise = nan'),
     "check.max_noise: nan is outside the valid range [0, inf)"),
])
def test_bad_scene_values(files, capsys, edit, message):
    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace(*edit))
    assert f"{scene}: {message}" in _run(["predict", design, scene, "--out", tmp / "out"], capsys)  # names the file
    assert not (tmp / "out").exists()


@pytest.mark.parametrize("optimizer, grid, message", [
    ("subdivide_levels = 3", "", "grid.ny: 4 bars, which coarse to fine cannot halve subdivide_levels = 3 times: "
                                 "a multiple of 8"),
    ("steps = 2", "", "design.optimizer.steps: 2 steps cannot reach full resolution"),
    ("seed = 999", "", "design.optimizer.seed: unknown key"),  # design.seed seeds a design
    ("subdivide_levels = 1", "ny = 1", "design.config: coarse to fine (subdivide, in 'subdivide+clamp') halves the "
                                       "square bars along both axes, and a grid of 4 x 1 has a single row or column"),
])
def test_optimizer_settings_that_do_not_fit_coarse_to_fine_name_their_table(files, capsys, optimizer, grid, message):
    tmp, _ = files
    scene = tmp / "scene.toml"
    text = SCENE.replace('config = "clamp"', f'config = "subdivide+clamp"\n[design.optimizer]\n{optimizer}')
    scene.write_text(text.replace("ny = 4", grid) if grid else text)
    assert message in _run(["design", scene, "--out", tmp / "out"], capsys)
    assert not (tmp / "out").exists()  # refused before the run writes anything


def test_a_ridge_period_wider_than_the_grid_names_its_key(files, capsys):
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace('config = "clamp"', 'config = "clamp"\ninit = "ridges"\nridge_period = 100'))
    assert f"{scene}: design.ridge_period: 100 is outside the valid range [2, 4]" in _run(
        ["design", scene, "--out", tmp / "out"], capsys)  # at the scene's load, naming its file
    assert not (tmp / "out").exists()


def test_a_view_that_misses_the_grid_stops_the_design_before_it_starts(files, capsys):
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace("extent_mm = 4.0", "extent_mm = 4.0\ntarget_mm = [100.0, 0.0, 0.0]"))
    assert f"{scene}: views[0]: no pixel" in _run(["design", scene, "--out", tmp / "out"], capsys)
    assert not (tmp / "out" / "design.npz").exists()


@pytest.mark.parametrize("edit, message", [
    (("extent_mm = 4.0", "extent_mm = 4.0\ntarget_mm = [100.0, 0.0, 0.0]"), "views[0]: no pixel"),
    (("color = [0.0, 1.0, 0.0]", 'image = "missing.png"'), "views[0].target.image: file not found"),
    (('config = "clamp"', 'config = "subdivide+clamp"\n[design.optimizer]\nsteps = 2'),
     "design.optimizer.steps: 2 steps cannot reach full resolution"),
])
def test_a_run_whose_scene_the_design_stage_refuses_makes_no_folder(files, capsys, monkeypatch, edit, message):
    """Everything the design stage checks before it starts is checked before a run's folder exists."""
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace(*edit))
    monkeypatch.chdir(tmp)
    assert f"{scene}: {message}" in _run(["run", scene], capsys)
    assert f"{scene}: {message}" in _run(["run", scene, "--out", tmp / "out"], capsys)
    assert not (tmp / "runs").exists() and not (tmp / "out").exists()


def test_the_rays_of_the_box_step_count_against_the_memory_budget(files, capsys):
    """2048 x 1100 pixels are within the pixel budget, but 64 lateral samples and the masks' 4 trace
    153 million rays."""
    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace("background = [0.0, 0.0, 0.0]", "background = [0.0, 0.0, 0.0]\nlateral_samples = 64")
                     .replace("resolution = [16, 16]", "resolution = [2048, 1100]"))
    assert ("render.lateral_samples: 64 gives the views' pixels 153190400 rays in all (the box step's and the "
            "coverage masks'); at most 134217728" in _run(["predict", design, scene, "--out", tmp / "out"], capsys))
    assert not (tmp / "out").exists()


def test_a_steps_flag_that_does_not_fit_coarse_to_fine_names_the_flag(files, capsys):
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace('config = "clamp"', 'config = "subdivide+clamp"'))
    assert _run(["design", scene, "--out", tmp / "out", "--steps", "2"], capsys).startswith(
        "vdinv design: error: --steps: 2 steps cannot reach full resolution")
    assert not (tmp / "out").exists()
    # the scene's own steps are too few for its subdivisions, and --steps gives enough: it runs
    scene.write_text(SCENE.replace('config = "clamp"', 'config = "subdivide+clamp"\n[design.optimizer]\nsteps = 2\n'
                                                       'subdivide_levels = 2'))
    assert _run(["design", scene, "--out", tmp / "out"], capsys) == (
        f"vdinv design: error: {scene}: design.optimizer.steps: 2 steps cannot reach full resolution through 2 "
        "subdivisions: at least 3")
    assert main(["design", str(scene), "--out", str(tmp / "out"), "--steps", "4"]) == 0


def test_a_scene_that_is_not_utf8(files, capsys):
    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_bytes(SCENE.replace('"t"', '"caf\xe9"').encode("latin-1"))
    assert "not a UTF-8 text file" in _run(["predict", design, scene, "--out", tmp / "out"], capsys)


def test_an_exr_target_must_hold_finite_values_in_range(files, capsys):
    tmp, design = files
    image = np.full((8, 8, 3), 0.5, dtype=np.float32)
    image[2, 3, 1] = np.nan
    write_exr(tmp / "target.exr", image)
    scene = tmp / "scene.toml"
    scene.write_text(SCENE.replace("color = [0.0, 1.0, 0.0]", 'image = "target.exr"'))
    assert f"{scene}: views[0].target.image (" in _run(["predict", design, scene, "--out", tmp / "out"], capsys)


@pytest.mark.parametrize("content, message", [
    (b"", "not an .npz design file (a zip archive of .npy arrays)"),
    (b"heights = 1\n", "not an .npz design file (a zip archive of .npy arrays)"),  # text, not pickled data
    (None, "pitch_mm: expected a real number (mm)"),
    (np.zeros(3), "not an .npz design file"),  # a plain .npy under the name
])
def test_bad_design_files(files, capsys, content, message):
    tmp, _ = files
    path = tmp / "bad.npz"
    if content is None:
        np.savez(path, heights=np.zeros((4, 4)), colors=np.zeros((4, 4, 3)), pitch_mm=np.array("half"))
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        with path.open("wb") as f:
            np.save(f, content)
    assert message in _run(["printability", path, "--printer", "ideal"], capsys)


def test_an_out_that_is_a_file(files, capsys):
    tmp, design = files
    (tmp / "afile").write_text("x")
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    for out in (tmp / "afile", tmp / "afile" / "sub"):
        assert "--out: " in _run(["predict", design, scene, "--out", out], capsys)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_an_out_where_no_file_can_be_made_is_refused_before_any_work(files, capsys, monkeypatch):
    import vdinv.predict_stage

    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    monkeypatch.setattr(vdinv.predict_stage, "predict", lambda *a, **k: pytest.fail("work started"))
    assert "--out: cannot write into /proc" in _run(["predict", design, scene, "--out", "/proc/vdinv-out"], capsys)


def test_a_damaged_checkpoint_names_its_file(files, capsys):
    """``design --resume``, and a ``vdinv run`` that resumes its design stage (it has no --resume)."""
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    for ckpt, args in ((tmp / "out" / "checkpoint.npz", ["design", scene, "--steps", "2", "--resume"]),
                       (tmp / "run" / "design" / "checkpoint.npz", ["run", scene, "--printer", "ideal"])):
        ckpt.parent.mkdir(parents=True)
        ckpt.write_bytes(b"\x00garbage")
        err = _run(args + ["--out", ckpt.parents[0 if args[0] == "design" else 1]], capsys)
        assert f"error: {ckpt}: not a readable checkpoint" in err and "remove it to start afresh" in err, err
        assert "--resume" not in err


def test_a_check_json_with_nan_is_refused(tmp_path):
    """Python's json reads NaN, which strict JSON readers refuse: it is no score."""
    from vdinv.check_stage import PAIRS, read_check
    from vdinv.colorimetry import STAT_KEYS

    stats = {k: 1.0 for k in STAT_KEYS}
    view = {"index": 0, "pass": True, **{pair: dict(stats) for pair in PAIRS}, "white_level": [1.0, 1.0, 1.0]}
    path = tmp_path / "check.json"
    path.write_text(json.dumps({"pass": True, "views": [view]}))
    assert read_check(path, white_levels=True)["pass"] is True
    view[PAIRS[0]]["mean"] = float("nan")
    path.write_text(json.dumps({"pass": True, "views": [view]}))
    with pytest.raises(InputError, match=f"views\\[0\\].{PAIRS[0]} lacks a number among"):
        read_check(path)


def test_a_damaged_run_folder(tmp_path, capsys):
    (tmp_path / "config.json").write_text("[]")
    assert "expected a JSON object" in _run(["report", tmp_path], capsys)
    (tmp_path / "config.json").write_text(json.dumps({"scene": {}}))
    assert "config.json: lacks key, command, printer, versions, seeds" in _run(["report", tmp_path], capsys)
    (tmp_path / "config.json").write_text(json.dumps({k: {} for k in ("key", "command", "scene", "printer", "versions",
                                                                      "seeds")}))
    assert "holds damaged or incomplete results" in _run(["report", tmp_path], capsys)


def test_a_missing_or_damaged_image_of_a_check_is_one_line_naming_it(tmp_path, capfd):
    from vdinv.plots import read_delta_e, read_png

    missing = tmp_path / "view_0_delta_e.exr"
    with pytest.raises(InputError, match=f"^{missing}: file not found$"):
        read_delta_e(missing)
    assert capfd.readouterr().err == ""  # OpenEXR never saw the missing file, so it printed nothing
    damaged = tmp_path / "view_0_mask.png"
    damaged.write_bytes(b"not a png")
    with pytest.raises(InputError, match=f"^{damaged}: cannot read this PNG"):
        read_png(damaged)
    maps = tmp_path / "view_1_delta_e.exr"
    write_exr(maps, np.ones((4, 5, 3)))  # a colour image where a CIEDE2000 map goes
    with pytest.raises(InputError, match=f"^{maps}: holds the channels RGB, not the one channel Y of a CIEDE2000"):
        read_delta_e(maps)
    write_exr(maps, np.full((4, 5), np.nan))
    with pytest.raises(InputError, match=r"holds values that are no CIEDE2000 \(NaN, infinite or negative\)"):
        read_delta_e(maps)
    write_exr(maps, np.ones((4, 5)))
    assert read_delta_e(maps, (4, 5)).shape == (4, 5)
    with pytest.raises(InputError, match="is 5 x 4 pixels, and its view's render 7 x 5: the check's files are damaged"):
        read_delta_e(maps, (5, 7))


def test_compare_refuses_an_incomplete_check_and_report_reads_any_log(tmp_path, capsys):
    for side in ("a", "b"):
        (tmp_path / side).mkdir()
        (tmp_path / side / "check.json").write_text(json.dumps({"pass": False, "views": []}))
    err = _run(["compare", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "c"], capsys)
    assert "check.json: not a complete vdinv check.json: 'views' is not a non-empty list" in err
    from vdinv.report import last_log_messages

    (tmp_path / "run.log").write_bytes(b"2026-12-14 10:00:00  design: done \xff\n")
    assert last_log_messages(tmp_path / "run.log") == {"design": "done \ufffd"}


def test_an_internal_error_is_one_line_and_exit_code_3(files, capsys, monkeypatch):
    import vdinv.predict_stage

    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(vdinv.predict_stage, "predict", broken)
    err = _run(["predict", design, scene, "--out", tmp / "out"], capsys, code=EXIT_INTERNAL)
    assert "internal error: ZeroDivisionError: a bug" in err


def test_a_refused_write_names_out(files, capsys, monkeypatch):
    import vdinv.predict_stage

    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    out = tmp / "out"

    def refused(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(out / "views" / "view_0_target.exr"))

    monkeypatch.setattr(vdinv.predict_stage, "predict", refused)
    assert "error: --out: " in _run(["predict", design, scene, "--out", out], capsys)


def test_a_scene_with_a_byte_order_mark_reads(files, capsys):
    tmp, design = files
    scene = tmp / "scene.toml"
    scene.write_bytes(b"\xef\xbb\xbf" + SCENE.encode())
    assert main(["predict", str(design), str(scene), "--out", str(tmp / "out")]) == 0


def test_folders_given_as_files_are_named_as_folders(files, capsys):
    tmp, design = files
    assert "a folder, not a TOML file" in _run(["predict", design, tmp, "--out", tmp / "out"], capsys)
    assert _run(["export", design, "--printer", "", "--format", "ply", "--out", tmp / "e"], capsys).endswith(
        "--printer: empty; shipped: fdm-4color, ideal, polyjet-j850 (or give the path of a profile .toml)")
    assert "--out: empty; give a folder" in _run(["export", design, "--printer", "ideal", "--format", "ply",
                                                  "--out", ""], capsys)


def test_an_npz_whose_members_are_not_arrays(files, capsys):
    import zipfile

    tmp, _ = files
    bad = tmp / "junk.npz"
    with zipfile.ZipFile(bad, "w") as z:
        for key in ("heights", "colors", "pitch_mm"):
            z.writestr(f"{key}.npy", b"junk")
    (tmp / "scene.toml").write_text(SCENE)
    assert "heights: not a numpy array (.npy) inside the .npz file" in _run(
        ["predict", bad, tmp / "scene.toml", "--out", tmp / "out"], capsys)


def test_a_compressed_npz_whose_data_is_damaged(files, capsys):
    """``np.savez_compressed`` files load too; a compressed member whose data zlib refuses is a
    damaged design (zlib's error was an internal error, exit 3), for predict and for a checkpoint."""
    import struct
    import zipfile

    tmp, design = files
    packed = tmp / "packed.npz"
    np.savez_compressed(packed, **dict(np.load(design)))
    (tmp / "scene.toml").write_text(SCENE)
    assert main(["predict", str(packed), str(tmp / "scene.toml"), "--out", str(tmp / "ok")]) == 0
    capsys.readouterr()
    data = bytearray(packed.read_bytes())
    with zipfile.ZipFile(packed) as archive:
        offset = archive.getinfo("heights.npy").header_offset
    name, extra = struct.unpack("<HH", data[offset + 26:offset + 30])  # the member's local header
    data[offset + 30 + name + extra] = 0xFF  # its first deflate block of the reserved type 3
    bad = tmp / "flipped.npz"
    bad.write_bytes(bytes(data))
    err = _run(["predict", bad, tmp / "scene.toml", "--out", tmp / "out"], capsys)
    assert f"{bad}: not a readable .npz design file (ValueError: a compressed member does not decompress" in err
    ckpt = tmp / "resumed" / "checkpoint.npz"
    ckpt.parent.mkdir()
    ckpt.write_bytes(bytes(data))
    err = _run(["design", tmp / "scene.toml", "--steps", "2", "--resume", "--out", ckpt.parent], capsys)
    assert f"{ckpt}: not a readable checkpoint (ValueError: a compressed member does not decompress" in err


@pytest.mark.parametrize("edit, message", [
    (("max_height_mm = 198.992", "max_height_mm = 199.0"),
     "max_height_mm: 199 mm is outside the valid range [0.014, 198.992] mm: from one layer to the build volume's "
     "height less the base plate (200 - 1.008 mm), which the bars stand on"),
    (("min_feature_mm = 0.1", "min_feature_mm = 0.001"), "min_feature_mm: 0.001 is outside the valid range [0.0423, "),
    (("base_thickness_mm = 1.008", "base_thickness_mm = 500.0"), "base_thickness_mm: 500.0 is outside the valid range (0, "),
    (("base_thickness_mm = 1.008", "base_thickness_mm = 1.0"),
     "base_thickness_mm: 1 mm is 71.43 layers of 0.014 mm: give a whole number of layers (such as 0.994 or 1.008 mm)"),
    (('name = "polyjet-j850"', "name = 3"), "name: expected a string, got 3"),
    (("build_volume_mm = [490.0, 390.0, 200.0]", "build_volume_mm = [0.05, 0.05, 200.0]"),
     "build_volume_mm: 0.05 x 0.05 mm across is less than min_feature_mm (0.1 mm): no bar fits"),
    (("layer_height_mm = 0.014", "layer_height_mm = 1e-320"),
     "layer_height_mm: 1e-320 is neither 0 (none) nor in [0.0001, 10] mm"),
    (("mean_free_path_mm = 0.05", "mean_free_path_mm = 1e-300"), "mean_free_path_mm: 1e-300 is outside the valid range [0.0001, "),
    (("color_shell_mm = 0.5", "color_shell_mm = 1e308"), "color_shell_mm: 1e+308 is outside the valid range [0.0001, 1e+06]"),
    (("build_volume_mm = [490.0, 390.0, 200.0]", "build_volume_mm = [true, 390.0, 200.0]"),
     "build_volume_mm: expected an array of real numbers"),  # not a 1 mm tray
    (("white = [1.0, 1.0, 1.0]", '"" = [1.0, 1.0, 1.0]'),
     "palette: '': a colour needs a name of one line of printable characters"),
    (("white = [1.0, 1.0, 1.0]", '"bl\\nue" = [1.0, 1.0, 1.0]'),
     "palette: 'bl\\nue': a colour needs a name of one line of printable characters"),
    (('name = "polyjet-j850"', 'name = "my\\nShape { }"'),
     "name: 'my\\nShape { }': one line of printable characters is required"),
])
def test_impossible_printer_profiles_name_the_profile_and_the_key(files, capsys, edit, message):
    from vdinv.printers import _shipped

    tmp, design = files
    profile = tmp / "p.toml"
    profile.write_text(_shipped()["polyjet-j850"].read_text().replace(*edit))
    err = _run(["printability", design, "--printer", profile], capsys)
    assert f"printer profile {profile}: {message}" in err


def test_a_16_bit_grey_png_target_keeps_its_levels(tmp_path):
    from PIL import Image

    from vdinv.targets import _read_image

    ramp = np.tile(np.linspace(0, 65535, 64).astype(np.uint16), (8, 1))
    Image.fromarray(ramp).save(tmp_path / "ramp.png")
    linear, alpha = _read_image(tmp_path / "ramp.png")
    assert alpha is None
    assert linear.shape == (8, 64, 3) and linear[..., 0].min() == 0.0 and linear[..., 0].max() == 1.0
    np.testing.assert_allclose(linear[0, 32, 0], linear[0, 32, 2])
    assert 0.2 < linear[0, 32, 0] < 0.25  # sRGB 0.51 decodes to about 0.22 in linear light


@pytest.mark.parametrize("command", ["predict", "check", "finetune", "bounds"])
def test_a_design_of_another_grid_names_its_file(files, capsys, command):
    """Every command that takes a design and a scene names the design file when their grids differ."""
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    other = tmp / "other.npz"
    save(Design(np.full((4, 4), 0.5), np.full((4, 4, 3), 0.5), 0.25), other)  # the scene's bars, half the pitch
    args = ["bounds", scene, "--design", other] if command == "bounds" else [command, other, scene, "--out", tmp / "o"]
    assert _run(args, capsys).endswith(f"{other}: pitch_mm: 0.25 mm, the scene's grid has 0.5 mm")
    assert not (tmp / "o").exists()


def test_a_design_too_tall_to_fine_tune_names_its_file(files, capsys):
    tmp, _ = files
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    tall = tmp / "tall.npz"
    save(Design(np.full((4, 4), 1.5), np.full((4, 4, 3), 0.5), 0.5), tall)  # the scene allows 1 mm
    assert f"error: {tall}: bars up to 1.5 mm, and fine-tuning keeps heights within" in _run(
        ["finetune", tall, scene, "--out", tmp / "o"], capsys)
    assert not (tmp / "o").exists()
