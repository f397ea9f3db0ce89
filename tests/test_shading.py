"""The analytic model's sky light (vdinv.shading): rays against the brute-force caster, view
factors against the crossed-strings formula, the radiosity's gradient against central differences,
and the lit analytic images against Mitsuba's diffuse path tracer."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import vdinv
from raycast3d import cast
from test_run import SCENE as RUN_SCENE
from vdinv.check_stage import analytic_colors, analytic_images, check, settings_for
from vdinv.cli import main
from vdinv.colorimetry import delta_e_2000
from vdinv.design3d import HeightfieldProblem
from vdinv.design_stage import prepare, run_key
from vdinv.designs import Design, load
from vdinv.errors import InputError
from vdinv.heightfield import Canvas, first_hits
from vdinv.imaging import read_exr
from vdinv.mitsuba_scene import printed_object
from vdinv.predict_stage import predict
from vdinv.printers import load_printer
from vdinv.run_stage import STAGES
from vdinv.scenes import GridSpec, LightingSpec, RenderSpec, Scene, ViewSpec, load_scene
from vdinv.shading import BOUNCES, SkyShading, face_geometry, solve, transport
from vdinv.steps import Step
from vdinv.targets import TargetSpec

PITCH = 0.5
PRINTERS = Path(vdinv.__file__).parent / "printers"


def _ridges(n: int = 12) -> np.ndarray:
    h = np.zeros((n, n))
    h[:, ::4] = 2.0
    h[5, 6] = 1.5
    return h


def test_first_hits_are_the_brute_force_casters_faces():
    """Rays from every exposed face into its hemisphere (the transport's rays) meet the face that
    the reference caster finds, on random bars."""
    rng = np.random.default_rng(0)
    heights = rng.uniform(0.0, 2.0, (7, 9)) * (rng.random((7, 9)) < 0.7)
    corner, e1, e2, normal, exposed = face_geometry(heights, PITCH)
    live = np.flatnonzero(exposed)
    u = rng.random((live.size, 2))
    origins = corner[live] + u[:, :1] * e1[live] + u[:, 1:] * e2[live] + 1e-7 * normal[live]
    directions = normal[live] + rng.normal(size=(live.size, 3))
    directions[np.sum(directions * normal[live], axis=1) < 0] *= -1.0  # into the face's hemisphere
    codes = first_hits(heights, origins, directions, PITCH)
    nothing = 5 * heights.size
    labels = np.arange(nothing, dtype=float).reshape(7, 9, 5, 1)
    expected = cast(heights, labels, PITCH, origins, directions, [nothing], 0.0, [nothing])[:, 0]
    assert np.mean(codes == expected) >= 0.999, np.mean(codes == expected)
    assert 0.1 < np.mean(codes == nothing) < 0.9  # both kinds of ray are there
    tops = corner[0::5] + 0.5 * (e1[0::5] + e2[0::5]) + [0.0, 0.0, 1e-7]  # straight up from every top, and down
    up = first_hits(heights, tops, np.broadcast_to([0.0, 0.0, 1.0], tops.shape), PITCH)
    down = first_hits(heights, tops + [0.0, 0.0, 1.0], np.broadcast_to([0.0, 0.0, -1.0], tops.shape), PITCH)
    np.testing.assert_array_equal(up, nothing)
    np.testing.assert_array_equal(down, np.arange(0, nothing, 5))


def test_every_ray_is_counted_and_an_open_white_plate_stays_white():
    """Per face, the sky's share and the faces' shares add up to 1; a flat plate sees only sky,
    so white stays 1 and any albedo shows as itself."""
    light = transport(_ridges(), PITCH, SkyShading(samples=64))
    np.testing.assert_allclose(light.sky + np.asarray(light.hits.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    flat = transport(np.zeros((5, 6)), PITCH, SkyShading(samples=16))
    albedo = np.random.default_rng(1).random((5, 6, 5, 3))
    np.testing.assert_array_equal(solve(flat, albedo).radiosity, albedo)


def test_a_long_channels_floor_sees_the_crossed_strings_share_of_sky():
    """Walls 2 mm tall, 2 mm apart and 40 mm long: away from the ends, the floor between them sees
    the sky through the opening as a 2D channel does, (sqrt(w^2 + H^2) - H) / w, and each wall
    half of what the floor does not (reciprocity in 2D)."""
    ny, w, height = 80, 4, 2.0
    heights = np.zeros((ny, w + 2))
    heights[:, 0] = heights[:, -1] = height
    light = transport(heights, PITCH, SkyShading(samples=256))
    sky = light.sky.reshape(ny, w + 2, 5)[30:50]
    width = w * PITCH
    floor = (math.hypot(width, height) - height) / width
    assert sky[:, 1:-1, 0].mean() == pytest.approx(floor, abs=0.01)
    wall = (height + width - math.hypot(width, height)) / (2 * height)  # a wall to the opening
    assert sky[:, 0, 2].mean() == pytest.approx(wall, abs=0.01)
    assert sky[:, -1, 1].mean() == pytest.approx(wall, abs=0.01)


@pytest.fixture
def fresh_transports():
    """Transports built afresh and not kept for later tests: for tests that patch the bleed's limits."""
    import vdinv.shading

    vdinv.shading._transport.cache_clear()
    yield
    vdinv.shading._transport.cache_clear()


@pytest.mark.parametrize(("bleed_mm", "bleed"), [(0.0, "exact"), (0.3, "exact"), (0.3, "grid")])
def test_the_radiosity_gradient_matches_central_differences(bleed_mm, bleed, monkeypatch, fresh_transports):
    """The reversed bounces (and bleed, by the exact matrix or on the voxel grid that faces too
    many for it get) against central differences of the radiosity (step 1e-6), to 1e-7 relative:
    the radiosity is a polynomial in the albedos, so the differences are exact but for rounding."""
    import vdinv.bleed

    if bleed == "grid":
        monkeypatch.setattr(vdinv.bleed, "MAX_BLEED_PAIRS", 0)
    rng = np.random.default_rng(2)
    light = transport(_ridges(8), PITCH, SkyShading(samples=32, bleed_mm=bleed_mm))
    albedo = rng.uniform(0.2, 0.9, (8, 8, 5, 3))
    weights, direction = rng.normal(size=albedo.shape), rng.normal(size=albedo.shape)
    grad = solve(light, albedo).grad(weights)
    eps = 1e-6
    central = (np.sum(solve(light, albedo + eps * direction).radiosity * weights)
               - np.sum(solve(light, albedo - eps * direction).radiosity * weights)) / (2 * eps)
    assert np.sum(grad * direction) == pytest.approx(central, rel=1e-7)
    assert BOUNCES == 31  # every reflection of the surface tier's paths of 32 segments


@pytest.mark.parametrize("gloss", [False, True])
@pytest.mark.parametrize("layout", ["bar", "faces"])
def test_a_lit_design_steps_colour_gradient_matches_central_differences(layout, gloss):
    """With the sky, and with a glossy resin's gloss per view, the design loss's colour gradient
    runs through the gloss and the radiosity (and, per bar, through every face of the bar), over
    two views of different sizes and weights: the loss is that of the renders, and the gradient
    matches central differences of it (step 1e-6) to 1e-5 relative."""
    rng = np.random.default_rng(4)
    heights = _ridges(8)
    views = tuple(ViewSpec(azimuth_deg=a, elevation_deg=40.0, projection="perspective", distance_mm=30.0,
                           fov_deg=12.0, resolution=r, target=TargetSpec(color=(0.1, 0.7, 0.2))).camera()
                  for a, r in ((30.0, (20, 20)), (200.0, (16, 12))))
    targets = tuple(np.full((v.height, v.width, 3), (0.1, 0.7, 0.2)) for v in views)
    light = SkyShading(samples=16, roughness_alpha=0.08, ior=1.5) if gloss else SkyShading(samples=16)
    problem = HeightfieldProblem(views, targets, (4.0, 4.0), 2.0, Canvas(pitch_mm=PITCH), loss_name="mse",
                                 view_weights=(1.0, 2.5), shading=light)
    colors = rng.uniform(0.2, 0.9, (8, 8, 3) if layout == "bar" else (8, 8, 5, 3))
    step = Step(name="box")
    loss, _, grad = problem.loss_grad(heights, colors, step)
    assert loss == pytest.approx(problem.loss(heights, colors, step), rel=1e-12)
    direction = rng.normal(size=colors.shape)
    eps = 1e-6
    central = (problem.loss(heights, colors + eps * direction, step)
               - problem.loss(heights, colors - eps * direction, step)) / (2 * eps)
    assert np.sum(grad * direction) == pytest.approx(central, rel=1e-5)


@pytest.mark.parametrize(("bleed_mm", "gloss"), [(0.0, False), (0.3, False), (0.3, True)])
def test_the_lit_analytic_images_agree_with_mitsubas_path_tracer(tmp_path, bleed_mm, gloss):
    """Ridges with random face colours on the surface tier (paths of 32 segments, 256 spp): the
    ideal printer's diffuse faces, as shipped and with a lateral bleed of 0.3 mm, and a glossy
    resin with that bleed (GGX alpha 0.08, ior 1.5, as PolyJet's). The check's analytic images,
    lit by the sky in the colours of the printed triangles averaged per face, and with the resin's
    gloss, score a mean CIEDE2000 of at most 3 per view against the render (measured: 1.9-2.5
    without bleed, 2.3-2.5 with it, 2.2-2.5 glossy; with the light's own bleed over the faces'
    centres instead, 4.0-5.4, measured before session 28), less than half of what the same images
    unlit score (measured: 5.1-7.1, 12.5-14.1 and 12.8-13.6), and glossy at most 0.9 times the same
    light without the gloss (2.9-3.4; the resin's energy-conserving gloss since session 28 darkens
    the diffuse light about as much as its specular light adds, so the matte model is nearer than
    it was with principled's, 3.7-4.5)."""
    rng = np.random.default_rng(3)
    heights = _ridges()
    faces = rng.uniform(0.05, 1.0, heights.shape + (5, 3))
    views = tuple(ViewSpec(azimuth_deg=a, elevation_deg=40.0, projection="perspective", distance_mm=40.0,
                           fov_deg=12.0, resolution=(32, 32), target=TargetSpec(color=(0.5, 0.5, 0.5)))
                  for a in (0.0, 90.0, 200.0))
    scene = Scene(name="lit", grid=GridSpec(nx=12, ny=12, pitch_mm=PITCH, max_height_mm=2.0, colors="faces"),
                  render=RenderSpec(shading="sky", shading_samples=64), views=views)
    profile = tmp_path / "bleeding.toml"
    text = (PRINTERS / "ideal.toml").read_text().replace('name = "ideal"', 'name = "bleeding"')
    text = text.replace("lateral_bleed_mm = 0.0", f"lateral_bleed_mm = {bleed_mm}")
    profile.write_text(text.replace("roughness = 0.0", "roughness = 0.08").replace("ior = 1.0", "ior = 1.5")
                       if gloss else text)
    printer = load_printer(profile)
    design = Design(heights, faces.mean(axis=2), PITCH, face_colors=faces)
    record = check(scene, design, printer, settings_for(scene, tier="surface", spp=256), tmp_path / "check",
                   progress=False)
    obj = printed_object(design, printer, "surface")
    colors, shading = analytic_colors(obj, scene, printer)
    assert (shading.ior != 1.0) == gloss and shading.bleed_mm == 0.0  # the bleed is the printed triangles'
    unlit, masks = analytic_images(scene, heights, faces, printer)
    matte, _ = analytic_images(scene, obj.heights, colors, printer, replace(shading, ior=1.0))
    for i, (view, mask) in enumerate(zip(record["views"], masks)):
        render = read_exr(tmp_path / "check" / "views" / f"view_{i}_render.exr")
        lit = view["analytic_vs_render"]["mean"]
        assert lit <= 3.0, (i, lit)
        assert lit < 0.5 * delta_e_2000(unlit[i], render)[mask].mean(), i
        if gloss:
            assert lit <= 0.9 * delta_e_2000(matte[i], render)[mask].mean(), i


def test_a_lit_design_takes_the_bleed_of_the_printer_it_is_for():
    """The design stage lights with the run's printer, else the scene's (polyjet-j850's 0.3 mm
    bleed), and its checkpoint key changes with that bleed."""
    view = ViewSpec(azimuth_deg=0.0, elevation_deg=45.0, projection="orthographic", extent_mm=4.0,
                    resolution=(8, 8), target=TargetSpec(color=(0.5, 0.5, 0.5)))
    scene = Scene(name="s", grid=GridSpec(nx=4, ny=4, pitch_mm=PITCH, max_height_mm=1.0),
                  render=RenderSpec(shading="sky"), views=(view,))
    own, ideal = prepare(scene), prepare(scene, printer=load_printer("ideal"))
    assert own.problem.shading.bleed_mm == load_printer("polyjet-j850").lateral_bleed_mm == 0.3
    assert ideal.problem.shading.bleed_mm == 0.0
    assert run_key(scene, own.settings, own.problem.shading) != run_key(scene, own.settings, ideal.problem.shading)
    assert prepare(replace(scene, render=RenderSpec())).problem.shading is None


def test_a_lit_scene_runs_every_stage_lit_for_the_runs_printer(tmp_path):
    """``vdinv run`` of a lit scene (coarse to fine, fine-tuning that moves heights) goes through
    every stage, and its design is lit with the run's printer: its own prediction is that of the
    ideal printer's light (no bleed), not of the scene's default printer (0.3 mm)."""
    scene_file = tmp_path / "lit.toml"
    scene_file.write_text(RUN_SCENE.replace('colors = "faces"\n', 'colors = "faces"\n[render]\nshading = "sky"\n'))
    out = tmp_path / "run"
    assert main(["run", str(scene_file), "--printer", "ideal", "--out", str(out)]) == 0
    assert all((out / stage / "stage.json").is_file() for stage in STAGES[:-1])  # the report has none
    scene, design = load_scene(scene_file), load(out / "design" / "design.npz")
    own = json.loads((out / "design" / "metrics.json").read_text())["overall"]["mean_delta_e_2000"]
    ideal = predict(scene, design, tmp_path / "ideal", problem=scene.problem(load_printer("ideal")))
    default = predict(scene, design, tmp_path / "default")
    assert own == ideal["overall"]["mean_delta_e_2000"] != default["overall"]["mean_delta_e_2000"]


def test_bad_shading_settings_are_refused_with_their_key():
    view = ViewSpec(azimuth_deg=0.0, elevation_deg=45.0, projection="orthographic", extent_mm=4.0,
                    resolution=(8, 8), target=TargetSpec(color=(0.5, 0.5, 0.5)))
    grid = GridSpec(nx=4, ny=4, pitch_mm=PITCH, max_height_mm=1.0)
    with pytest.raises(InputError, match="render.shading_samples.*power of two"):
        RenderSpec(shading="sky", shading_samples=48)
    with pytest.raises(InputError, match="render.shading: unknown value 'sun'; valid: none, sky"):
        RenderSpec(shading="sun")
    with pytest.raises(InputError, match="render.shading_samples: 65536 gives the light 655360000 rays"):
        Scene(name="s", grid=replace(grid, nx=1000, ny=2), render=RenderSpec(shading="sky", shading_samples=65536),
              views=(view,))
    with pytest.raises(InputError, match='render.shading.*lighting.kind is "area"'):
        Scene(name="s", grid=grid, render=RenderSpec(shading="sky"), views=(view,),
              lighting=LightingSpec(kind="area", elevation_deg=50.0))
    for heights in (np.full((4, 4), np.nan), np.zeros(4)):
        with pytest.raises(ValueError, match=r"heights must be a finite \(ny, nx\) grid"):
            transport(heights, PITCH, SkyShading())
    assert transport([[0.0, 1.0]], PITCH, SkyShading()).sky.shape == (10,)  # nested lists are a grid too


def test_a_lit_bleed_too_large_for_memory_names_the_lit_model(monkeypatch, fresh_transports):
    """The lit model bleeds its faces as the surface tier bleeds its triangles, and a bleed too
    large even for the voxel grid stops with advice for the design stage, not the check's tiers."""
    import vdinv.bleed

    monkeypatch.setattr(vdinv.bleed, "MAX_BLEED_PAIRS", 10)
    monkeypatch.setattr(vdinv.bleed, "MAX_BLEED_VOXELS", 10)
    with pytest.raises(InputError, match=r"lateral_bleed_mm: a bleed of 0.3 mm over the lit model's exposed faces "
                                         r"\(\d+\) needs a grid .*: design with render.shading = \"none\""):
        transport(_ridges(), PITCH, SkyShading(samples=16, bleed_mm=0.3))
