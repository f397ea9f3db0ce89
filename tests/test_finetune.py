"""Fine-tuning in Mitsuba: the render mesh, gradients against finite differences, a scene that
fine-tuning provably improves, and resumption."""

import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from mitsuba_cases import VIEWS, random_design, scene
from vdinv.cli import main
from vdinv.designs import Design, load, save
from vdinv.errors import InputError
from vdinv.exports import printable_mesh
from vdinv.finetune import DifferentiableScene
from vdinv.finetune_stage import analytic_height_grad, finetune, initial_logits
from vdinv.colour_params import to_colors
from vdinv.mitsuba_env import mitsuba
from vdinv.mitsuba_render import render_view
from vdinv.mitsuba_scene import scene_dict
from vdinv.printers import load_printer
from vdinv.render_mesh import BASE, render_mesh, visible_patches
from vdinv.scenes import FinetuneSpec, GridSpec, RenderSpec, Scene, ViewSpec
from vdinv.targets import TargetSpec

COLOR_RTOL = 0.02  # colour gradients against central differences of the same seed, at 256 spp
COLOR_ATOL = 2e-5  # ... (gradients here are 1e-3 to 1e-2)
HEIGHT_RTOL = 0.15  # one isolated bar: direct_projective at 64 spp against central differences at 4096 spp
EDGE_RTOL = 0.25  # the analytic Jacobian of a two-colour bar: it sees visibility, not the shading it changes (16% here)


@pytest.fixture(scope="module")
def mi():
    return mitsuba()


def test_the_render_mesh_shows_the_printable_object(mi):
    """Centred albedo renders of the render mesh and of the printable mesh agree on 99% of pixels
    (the 2 um slits between boxes aside)."""
    names = list(VIEWS)
    design, printer = random_design(), load_printer("ideal")
    d = scene_dict(design, scene(*names), printer, "albedo", spp=1, centred=True)
    reference = mi.load_dict(d)
    m = render_mesh(6, 8, 0.5, printer.base_thickness_mm)
    table = np.concatenate([design.face_colors.reshape(-1, 3), np.ones((1, 3))])
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "face_color"}})
    shape = mi.Mesh("design", len(m.positions), len(m.faces), props=props)
    shape.add_attribute("face_color", 3, table[np.where(m.source == BASE, -1, m.source)].astype(np.float32).ravel())
    params = mi.traverse(shape)
    params["vertex_positions"] = mi.Float(m.vertices(design.heights).astype(np.float32).ravel())
    params["faces"] = mi.UInt32(m.faces.astype(np.uint32).ravel())
    params.update()
    d["design"] = shape
    ours = mi.load_dict(d)
    for i in range(len(names)):
        same = np.abs(render_view(ours, i, 1, 0).rgb - render_view(reference, i, 1, 0).rgb).max(axis=-1) < 1e-4
        assert same.mean() >= 0.99, names[i]


def test_visible_patches_cover_the_printable_surface():
    design = random_design()
    m = render_mesh(6, 8, 0.5, 1.0)
    area, _ = visible_patches(m, design.heights, 0.5)
    printed = trimesh.Trimesh(*[getattr(printable_mesh(design, load_printer("ideal")), k) for k in ("vertices", "faces")])
    assert area.sum() == pytest.approx(printed.area, rel=1e-2)  # the inset shrinks each box by 2 um a side
    tri = m.vertices(design.heights)[m.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centres = tri.mean(axis=1)
    bar_centres = np.stack([(m.bar % 8 + 0.5) * 0.5, (m.bar // 8 + 0.5) * 0.5, design.heights.ravel()[m.bar] / 2 - 0.5], -1)
    assert np.all(np.einsum("ij,ij->i", normals, centres - bar_centres) > 0)  # wound outwards


def _tiny(grid, printer="ideal", target=(0.1, 0.1, 0.1), background=(0.0, 0.0, 0.0)):
    view = ViewSpec(azimuth_deg=20.0, elevation_deg=30.0, projection="perspective", distance_mm=20.0, fov_deg=12.0,
                    resolution=(32, 32), target=TargetSpec(color=target))
    return Scene(name="tiny", grid=GridSpec(nx=grid, ny=grid, pitch_mm=1.0, max_height_mm=3.0, colors="faces"),
                 views=(view,), render=RenderSpec(background=background)), load_printer(printer)


@pytest.mark.parametrize("printer, bleed", [("ideal", "exact"), ("polyjet-j850", "exact"), ("polyjet-j850", "grid")])
def test_colour_gradient_matches_finite_differences(mi, printer, bleed, monkeypatch):
    """The PolyJet's 0.3 mm bleed mixes the 1 mm faces, through the exact matrix or the voxel grid
    (vdinv.bleed), which a print of more triangles than the matrix may hold gets. At 256 spp: on
    the glossy resin the gradient's estimate and the central differences of the same seed differ by
    up to 2.7% at 64 spp (measured, session 28), 1.5% at 256."""
    import vdinv.bleed

    if bleed == "grid":
        monkeypatch.setattr(vdinv.bleed, "MAX_BLEED_PAIRS", 0)
    sc, printer = _tiny(3, printer)
    rng = np.random.default_rng(0)
    h, c = rng.uniform(0.5, 2.0, (3, 3)), rng.uniform(0.2, 0.9, (3, 3, 5, 3))
    diff = DifferentiableScene(sc, printer, spp=256, white=[np.ones(3)])
    grad = diff.step(h, c, 7, with_heights=False).grad_faces
    for k in [(1, 1, 0, 1), (0, 2, 1, 0), (2, 2, 3, 2)]:
        e = np.zeros_like(c)
        e[k] = 0.05
        fd = (diff.step(h, c + e, 7, with_heights=False).loss - diff.step(h, c - e, 7, with_heights=False).loss) / 0.1
        assert grad[k] == pytest.approx(fd, rel=COLOR_RTOL, abs=COLOR_ATOL), k


def _height_difference(sc, printer, h, c):
    """The loss's central difference (4096 spp, one seed for both sides) for every height moved by 0.1 mm."""
    fine = DifferentiableScene(sc, printer, spp=4096, white=[np.ones(3)])
    return (fine.step(h + 0.1, c, 7, with_heights=False).loss - fine.step(h - 0.1, c, 7, with_heights=False).loss) / 0.2


def test_height_gradient_of_an_isolated_bar_matches_finite_differences(mi):
    sc, printer = _tiny(1)
    h, c = np.array([[1.5]]), np.full((1, 1, 5, 3), 0.8)
    grads = [DifferentiableScene(sc, printer, spp=64, white=[np.ones(3)]).step(h, c, s, with_heights=True).grad_heights
             for s in range(3)]
    assert np.mean(grads) == pytest.approx(_height_difference(sc, printer, h, c), rel=HEIGHT_RTOL)


def test_the_default_height_gradient_sees_a_silhouette_move_over_a_coloured_background(mi):
    """Over a background that is not black, raising the bar covers more of it. The analytic
    Jacobian counts that (0.0123 against 0.0126 by central differences, within HEIGHT_RTOL);
    Mitsuba's projective sampling gives the coverage no gradient (0.066), which is why a scene with
    a background refuses ``height_gradient = "projective"``."""
    sc, printer = _tiny(1, background=(0.9, 0.6, 0.3))
    h, c = np.array([[1.5]]), np.full((1, 1, 5, 3), 0.8)
    diff = DifferentiableScene(sc, printer, spp=64, white=[np.ones(3)])
    grads = [analytic_height_grad(sc, printer, h, c, diff.step(h, c, s, with_heights=False).image_grads).item()
             for s in range(3)]
    assert np.mean(grads) == pytest.approx(_height_difference(sc, printer, h, c), rel=HEIGHT_RTOL)
    with pytest.raises(InputError, match="^finetune.height_gradient: 'projective' gives no gradient where a silhouette"):
        replace(sc, finetune=replace(sc.finetune, height_gradient="projective"))


def test_the_default_height_gradient_counts_the_colour_edge_between_top_and_walls(mi):
    """A black-topped bar with white walls: raising it moves the edge between its two colours on
    the image, with no change of visibility there. Mitsuba's ``direct_projective`` samples
    silhouettes only and misses that term (it measured -0.003 here against 0.057); the default
    height gradient, the same image gradients through the analytic visibility Jacobian, keeps it."""
    sc, printer = _tiny(1)
    h, c = np.array([[1.5]]), np.zeros((1, 1, 5, 3))
    c[0, 0, 1:] = 1.0
    assert FinetuneSpec().height_gradient == "analytic"
    diff = DifferentiableScene(sc, printer, spp=64, white=[np.ones(3)])
    grads = [analytic_height_grad(sc, printer, h, c, diff.step(h, c, s, with_heights=False).image_grads).item()
             for s in range(3)]
    assert np.mean(grads) == pytest.approx(_height_difference(sc, printer, h, c), rel=EDGE_RTOL)


def test_initial_logits_reproduce_printable_colours():
    primaries = load_printer("fdm-4color").primaries
    colours = to_colors(np.random.default_rng(0).normal(0, 1, (20, 4)), primaries)
    np.testing.assert_allclose(to_colors(initial_logits(colours, primaries), primaries), colours, atol=0.01)


GLOSS_SCENE = """
name = "gloss"
[grid]
nx = 4
ny = 4
pitch_mm = 1.0
max_height_mm = 1.0
[check]
spp = 64
[finetune]
iterations = {iterations}
color_iterations = {iterations}
spp = 8
lr_color = 0.03
loss = "mse"
checkpoint_every = 3
[[views]]
azimuth_deg = 30.0
elevation_deg = 70.0
projection = "perspective"
distance_mm = 30.0
fov_deg = 6.0
resolution = [24, 24]
target = {{ color = [0.12, 0.25, 0.18] }}
"""


def _gloss(tmp_path, iterations=30):
    path = tmp_path / "gloss.toml"
    path.write_text(GLOSS_SCENE.format(iterations=iterations))
    design = tmp_path / "flat.npz"
    save(Design(np.full((4, 4), 0.5), np.broadcast_to((0.12, 0.25, 0.18), (4, 4, 3)).copy(), 1.0), design)
    return path, design


def test_finetuning_compensates_gloss(tmp_path, capsys):
    """A flat design in exactly the target colour looks lighter under the PolyJet profile's glossy
    surface (specular reflection of the white environment); fine-tuning darkens it back."""
    scene_file, design = _gloss(tmp_path)
    out = tmp_path / "ft"
    assert main(["finetune", str(design), str(scene_file), "--out", str(out)]) == 0
    result = json.loads((out / "finetune.json").read_text())
    (view,) = result["views"]
    assert view["before"]["mean"] > 2.0
    assert view["after"]["mean"] <= 0.7 * view["before"]["mean"]
    assert (result["color_iterations"], result["height_gradient"]) == (30, None)  # colours only: no height gradient
    assert result["overall"] == {when: {"mean_delta_e_2000": view[when]["mean"],
                                        "worst_view_mean_delta_e_2000": view[when]["mean"]} for when in ("before", "after")}
    for name in ("design.npz", "mesh/design.3mf", "before/check.json", "after/check.json", "history.json",
                 "convergence.png", "finetune_checkpoint.npz"):  # the checkpoint stays: --resume can extend the run
        assert (out / name).is_file(), name
    verdict = json.loads((out / "after" / "check.json").read_text())["pass"]
    assert result["pass"] is verdict
    assert f"fidelity check after fine-tuning {'PASS' if verdict else 'FAIL'}" in capsys.readouterr().out
    strict = tmp_path / "strict.toml"  # a threshold no print meets: the check after fails
    strict.write_text(scene_file.read_text().replace("[check]\n", "[check]\nmax_mean_delta_e = 1e-6\n"))
    args = ["finetune", str(design), str(strict), "--iterations", "2", "--out", str(tmp_path / "strict")]
    assert main(args) == 0 and main(args + ["--fail-on-check"]) == 1
    assert json.loads((tmp_path / "strict" / "finetune.json").read_text())["pass"] is False


def test_an_interrupted_finetune_resumes_to_the_same_result(tmp_path, monkeypatch):
    from vdinv.scenes import load_scene

    scene_file, design_path = _gloss(tmp_path, iterations=6)
    sc, design, printer = load_scene(scene_file), load(design_path), load_printer("polyjet-j850")
    finetune(sc, design, printer, tmp_path / "whole", progress=False)
    calls = {"n": 0}
    step = DifferentiableScene.step

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return step(self, *args, **kwargs)

    monkeypatch.setattr(DifferentiableScene, "step", failing)
    with pytest.raises(KeyboardInterrupt):
        finetune(sc, design, printer, tmp_path / "cut", progress=False)
    assert (tmp_path / "cut" / "finetune_checkpoint.npz").is_file()
    monkeypatch.setattr(DifferentiableScene, "step", step)
    finetune(sc, design, printer, tmp_path / "cut", resume=True, progress=False)
    whole, cut = load(tmp_path / "whole" / "design.npz"), load(tmp_path / "cut" / "design.npz")
    np.testing.assert_allclose(cut.colors, whole.colors, atol=1e-5)  # LLVM renders repeat to about 1e-7
    history = json.loads((tmp_path / "cut" / "history.json").read_text())
    assert len(history["loss"]) == 6


def test_a_finetune_interrupted_after_its_iterations_resumes_without_repeating_them(tmp_path, monkeypatch):
    """The last iteration is checkpointed too: a run stopped in its export or after check resumes
    with no iteration left to do. Another --check-spp is another run, and a before check of other
    settings is refused by name."""
    import vdinv.check_stage as check_stage
    from vdinv.scenes import load_scene

    scene_file, design_path = _gloss(tmp_path, iterations=6)
    sc, design, printer = load_scene(scene_file), load(design_path), load_printer("polyjet-j850")
    out = tmp_path / "cut"
    real_check, checks = check_stage.check, []

    def check_then_die(*args, **kwargs):
        checks.append(args[4])
        if len(checks) == 2:  # the after check
            raise KeyboardInterrupt
        return real_check(*args, **kwargs)

    monkeypatch.setattr(check_stage, "check", check_then_die)
    with pytest.raises(KeyboardInterrupt):
        finetune(sc, design, printer, out, progress=False)
    monkeypatch.setattr(check_stage, "check", real_check)
    steps = []
    step = DifferentiableScene.step
    monkeypatch.setattr(DifferentiableScene, "step", lambda self, *a, **k: steps.append(1) or step(self, *a, **k))
    result = finetune(sc, design, printer, out, resume=True, progress=False)
    assert steps == [] and len(json.loads((out / "history.json").read_text())["loss"]) == 6
    assert result["views"][0]["after"]["mean"] < result["views"][0]["before"]["mean"]
    with pytest.raises(InputError, match="not a check of this design, scene and printer in the surface tier at 16 "
                                         "samples per pixel"):
        finetune(sc, design, printer, tmp_path / "other", check_spp=16, before=out / "before", progress=False)


def test_resume_with_more_iterations_extends_a_finished_run(tmp_path, monkeypatch):
    """The iteration count is not part of the run's key: a finished 4-iteration run resumed with 7
    does the 3 iterations left and ends where a 7-iteration run does."""
    from vdinv.scenes import load_scene

    scene_file, design_path = _gloss(tmp_path, iterations=4)
    sc, design, printer = load_scene(scene_file), load(design_path), load_printer("polyjet-j850")
    longer = replace(sc, finetune=replace(sc.finetune, iterations=7))
    finetune(longer, design, printer, tmp_path / "whole", progress=False)
    out = tmp_path / "extended"
    first = finetune(sc, design, printer, out, progress=False)
    before_written = (out / "before" / "check.json").stat().st_mtime_ns
    steps = []
    step = DifferentiableScene.step
    monkeypatch.setattr(DifferentiableScene, "step", lambda self, *a, **k: steps.append(1) or step(self, *a, **k))
    result = finetune(longer, design, printer, out, resume=True, progress=False)
    assert len(steps) == 3 and result["iterations"] == 7 and first["iterations"] == 4
    # the 3 iterations after the scene's 4 colour-only ones move heights too, by the default gradient
    assert (first["height_gradient"], result["height_gradient"], result["color_iterations"]) == (None, "analytic", 4)
    assert len(json.loads((out / "history.json").read_text())["loss"]) == 7
    np.testing.assert_allclose(load(out / "design.npz").colors, load(tmp_path / "whole" / "design.npz").colors,
                               atol=1e-5)  # LLVM renders repeat to about 1e-7
    assert result["views"][0]["before"] == first["views"][0]["before"]
    assert (out / "before" / "check.json").stat().st_mtime_ns == before_written  # the before check is reused


def test_resume_refuses_a_damaged_checkpoint_or_before_check_of_this_run(tmp_path, capsys):
    from vdinv.checkpoints import save_checkpoint
    from vdinv.finetune_stage import _key
    from vdinv.scenes import load_scene

    scene_file, design_path = _gloss(tmp_path, iterations=6)
    sc, design, printer = load_scene(scene_file), load(design_path), load_printer("polyjet-j850")
    out = tmp_path / "out"
    out.mkdir()
    logits = initial_logits(design.render_colors, printer.primaries)
    history = {"loss": [], "seconds": [], "logged": [], "delta_e": [], "loss_name": "mse"}
    good = {"heights": design.heights, "mh": design.heights, "vh": design.heights ** 2, "logits": logits, "mc": logits,
            "vc": logits ** 2}  # second moments are at least 0

    def resume_with(meta, arrays):
        save_checkpoint(out / "finetune_checkpoint.npz", _key(sc, design, printer, 64), meta, arrays)
        code = main(["finetune", str(design_path), str(scene_file), "--resume", "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        return err

    meta = {"it": 2, "elapsed": 1.0, "history": history, "color_iterations": 2}
    assert "a damaged checkpoint (heights: expected a float array of shape" in resume_with(meta, {**good, "heights": np.ones((3, 3))})
    assert "a damaged checkpoint (it: missing or of the wrong type)" in resume_with({**meta, "it": "2"}, good)
    top = min(sc.grid.max_height_mm, printer.max_height_mm)  # heights the run never leaves
    assert f"(heights: values from {top + 1:g} to {top + 1:g}, outside the run's [0, {top:g}])" in resume_with(
        meta, {**good, "heights": np.full_like(design.heights, top + 1)})
    assert "a damaged checkpoint (it: -1 iterations done)" in resume_with({**meta, "it": -1}, good)
    assert "a damaged checkpoint (logits: contains NaN or infinite values)" in resume_with(
        meta, {**good, "logits": np.full_like(logits, np.nan)})
    assert ("finetune_checkpoint.npz: 7 iterations are done, more than the 6 asked for: ask for at least 7 "
            "(--iterations)") in resume_with({**meta, "it": 7, "color_iterations": 7}, good)
    assert ("its 5 iterations moved colours alone for the first 4, and this run does for the first 6: resume it "
            "with the same finetune.color_iterations") in resume_with({**meta, "it": 5, "color_iterations": 4}, good)
    # the seconds and the convergence record of the 2 iterations done (it was an internal error, exit 3)
    record = {"loss": [1.0, 0.9], "seconds": [0.5, 1.0], "logged": [0], "delta_e": [[3.0]], "loss_name": "mse"}
    for change, message in (({"loss": "abc"}, "history.loss: expected an array of real numbers"),
                            ({"loss": []}, "history.loss: axis 0 must have length 2, got shape (0,)"),
                            ({"seconds": None}, "history.seconds: expected an array of real numbers"),
                            ({"seconds": [0.5, float("nan")]}, "history.seconds: contains NaN or infinite values"),
                            ({"seconds": [1.0, 0.5]}, "history.seconds: falls"),
                            ({"logged": ["a"]}, "history.logged: expected increasing iterations in [0, 2)"),
                            ({"logged": [2]}, "history.logged: expected increasing iterations in [0, 2)"),
                            ({"delta_e": [[1.0], [2, 3, 4]]}, "history.delta_e: expected one entry per logged"),
                            ({"delta_e": [[1.0, 2.0]]}, "history.delta_e: axis 0 must have length 1, got shape (2,)"),
                            ({"delta_e": [[-1.0]]}, "history.delta_e: values must lie in [0, inf]"),
                            ({"loss": [1.0, True]}, "history.loss: expected an array of real numbers"),
                            ({"loss_name": 3}, "history: not the fine-tuning's")):
        assert f"a damaged checkpoint ({message}" in resume_with({**meta, "history": {**record, **change}}, good)
    for elapsed in (float("nan"), -1e300):
        assert "a damaged checkpoint (elapsed:" in resume_with({**meta, "history": record, "elapsed": elapsed}, good)
    assert not (out / "design.npz").exists()  # refused before anything was written
    finished = tmp_path / "finished"  # a refusal leaves a finished run's results as they are
    assert main(["finetune", str(design_path), str(scene_file), "--iterations", "3", "--out", str(finished)]) == 0
    capsys.readouterr()
    assert main(["finetune", str(design_path), str(scene_file), "--iterations", "2", "--resume", "--out",
                 str(finished)]) == 2
    assert "3 iterations are done, more than the 2 asked for" in capsys.readouterr().err
    assert (finished / "finetune.json").is_file() and (finished / "after" / "check.json").is_file()


def test_resume_redoes_a_before_check_that_is_not_its_own(tmp_path, monkeypatch):
    """A fresh run of another design into the folder, stopped right after its before check, leaves
    that design's check beside this run's checkpoint; resuming this run checks its own design again
    (the check is seeded, so the before scores and the white levels are those of an uninterrupted
    run). A damaged before check is redone likewise."""
    from vdinv.scenes import load_scene

    scene_file, design_path = _gloss(tmp_path, iterations=4)
    sc, design, printer = load_scene(scene_file), load(design_path), load_printer("polyjet-j850")
    whole = finetune(sc, design, printer, tmp_path / "whole", progress=False)
    out = tmp_path / "out"
    calls = {"n": 0}
    step = DifferentiableScene.step

    def stop_at(n):
        def failing(self, *args, **kwargs):
            calls["n"] += 1
            if calls["n"] == n:
                raise KeyboardInterrupt
            return step(self, *args, **kwargs)
        return failing

    monkeypatch.setattr(DifferentiableScene, "step", stop_at(4))  # after its checkpoint of iteration 3
    with pytest.raises(KeyboardInterrupt):
        finetune(sc, design, printer, out, progress=False)
    other = Design(np.full((4, 4), 0.5), np.full((4, 4, 3), 0.8), 1.0)
    calls["n"] = 0
    monkeypatch.setattr(DifferentiableScene, "step", stop_at(1))
    with pytest.raises(KeyboardInterrupt):
        finetune(sc, other, printer, out, progress=False)  # rewrites before/ with the other design's check
    monkeypatch.setattr(DifferentiableScene, "step", step)
    resumed = finetune(sc, design, printer, out, resume=True, progress=False)
    assert resumed["views"][0]["before"] == whole["views"][0]["before"]
    np.testing.assert_allclose(load(out / "design.npz").colors, load(tmp_path / "whole" / "design.npz").colors,
                               atol=1e-5)
    (out / "before" / "check.json").write_text('{"pass": false, "views": [{}]}')
    again = finetune(sc, design, printer, out, resume=True, progress=False)
    assert again["views"][0]["before"] == whole["views"][0]["before"]


def test_finetune_into_a_folder_another_finetune_writes_is_refused(tmp_path, capsys):
    from vdinv.io import folder_lock

    scene_file, design_path = _gloss(tmp_path, iterations=2)
    out = tmp_path / "out"
    with folder_lock(out, "vdinv finetune"):  # as a fine-tuning in another process holds it
        assert main(["finetune", str(design_path), str(scene_file), "--out", str(out)]) == 2
    assert f"{out}: another vdinv finetune is writing into this folder now" in capsys.readouterr().err
    assert not (out / "before").exists()


def test_finetune_refuses_to_write_over_its_own_design(tmp_path, capsys):
    scene_file, design_path = _gloss(tmp_path, iterations=2)
    folder = tmp_path / "designed"
    folder.mkdir()
    save(load(design_path), folder / "design.npz")
    assert main(["finetune", str(folder), str(scene_file), "--out", str(folder)]) == 2
    assert "--out: " in capsys.readouterr().err and (folder / "design.npz").is_file()


def test_bad_input_exits_2(tmp_path, capsys):
    scene_file, design = _gloss(tmp_path)
    assert main(["finetune", str(design), str(scene_file), "--iterations", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--iterations" in capsys.readouterr().err


def test_a_design_taller_than_the_scene_allows_is_refused_before_fine_tuning(tmp_path):
    """Fine-tuning keeps heights within grid.max_height_mm; a taller design would be cut down silently."""
    sc = scene("orthographic")
    tall = Design(np.full((6, 8), 3.0), np.full((6, 8, 3), 0.5), 0.5)
    with pytest.raises(InputError, match=r"^design: bars up to 3 mm, and fine-tuning keeps heights within the "
                                         r"scene's grid.max_height_mm \(2 mm\)"):
        finetune(sc, tall, load_printer("polyjet-j850"), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_projective_heights_with_no_silhouette_in_view_give_no_gradient(tmp_path):
    """A single bar of height 0 seen straight down: Mitsuba's silhouette sampler finds no edge
    (it used to stop the run with 'empty distribution'); the projective height gradient is zero
    there, and fine-tuning goes on."""
    path = tmp_path / "flat.toml"
    path.write_text('name = "flat"\n[grid]\nnx = 1\nny = 1\npitch_mm = 1.0\nmax_height_mm = 1.0\ncolors = "faces"\n'
                    '[check]\nspp = 4\n[finetune]\niterations = 2\ncolor_iterations = 0\nspp = 2\n'
                    'height_gradient = "projective"\n[[views]]\nazimuth_deg = 0.0\nelevation_deg = 90.0\n'
                    'projection = "perspective"\ndistance_mm = 20.0\nfov_deg = 8.0\nresolution = [16, 16]\n'
                    'target = { color = [0.2, 0.6, 0.3] }\n')
    save(Design(np.zeros((1, 1)), np.full((1, 1, 3), 0.5), 1.0), tmp_path / "flat.npz")
    assert main(["finetune", str(tmp_path / "flat.npz"), str(path), "--out", str(tmp_path / "out")]) == 0
    assert load(tmp_path / "out" / "design.npz").heights[0, 0] == 0.0


def test_a_fine_tuning_stopped_at_its_start_leaves_no_earlier_result(tmp_path, monkeypatch):
    """A fresh fine-tuning into a folder that holds an earlier one's results, stopped in its first
    check: the earlier summary and its check of the refined design are gone (compare and report
    read them), not left beside the new run's files."""
    import vdinv.check_stage

    scene_file, design = _gloss(tmp_path, iterations=2)
    out = tmp_path / "ft"
    earlier = ("after/check.json", "finetune.json", "design.npz", "history.json", "convergence.png",
               "mesh/design.3mf", "mesh/design-texture.3mf")  # commands would take its design.npz for this run's
    for name in earlier:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text("an earlier run's")

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(vdinv.check_stage, "check", stopped)
    from vdinv.scenes import load_scene

    with pytest.raises(KeyboardInterrupt):
        finetune(load_scene(scene_file), load(design), load_printer("polyjet-j850"), out, progress=False)
    assert not any((out / name).exists() for name in earlier)


def test_two_views_of_one_camera_fine_tune_together(tmp_path):
    """The gloss scene's view twice: Mitsuba gives the two identical sensors one id, and each view
    still renders through its own (fine-tuning stopped with an internal error); both start and end
    alike."""
    scene_file, design = _gloss(tmp_path, iterations=2)
    text = scene_file.read_text()
    view = text[text.index("[[views]]"):]
    scene_file.write_text(text + view)
    out = tmp_path / "ft"
    assert main(["finetune", str(design), str(scene_file), "--out", str(out)]) == 0
    first, second = json.loads((out / "finetune.json").read_text())["views"]
    assert first["before"]["mean"] == pytest.approx(second["before"]["mean"], rel=0.1)
    assert first["after"]["mean"] == pytest.approx(second["after"]["mean"], rel=0.1)
