"""The 3D analytic renderer against the brute-force ray caster and finite differences."""

from dataclasses import replace

import numba as nb
import numpy as np
import pytest
from raycast3d import cast

from vdinv.cameras import View, rays
from vdinv.heightfield import (Canvas, box_sampling, face_colors, render_view, render_view_grad, render_views_grad,
                               render_views_loss_grad)
from vdinv.losses import mse, weighted_loss
from vdinv.steps import Step

NY, NX, PITCH = 10, 12, 0.5
CANVAS = Canvas(pitch_mm=PITCH, base_color=(0.1, 0.2, 0.3), base_depth_mm=1.0, background=(0.9, 0.8, 0.7))
TARGET = (3.013, 2.527, 0.0)  # off the cell grid, so pixel centres rarely fall on cell edges


def view(projection, azimuth, elevation, resolution=(48, 36)):
    return View(azimuth_deg=azimuth, elevation_deg=elevation, projection=projection, resolution=resolution,
                extent_mm=9.0, distance_mm=20.0, fov_deg=40.0, target_mm=TARGET)


def design(seed, per_face=True, zeros=True):
    rng = np.random.default_rng(seed)
    heights = rng.uniform(0.2, 3.0, (NY, NX))
    if zeros:
        heights[rng.random((NY, NX)) < 0.15] = 0.0
    colors = rng.uniform(0, 1, (NY, NX, 5, 3) if per_face else (NY, NX, 3))
    return heights, colors


WALLS = replace(CANVAS, plate_sides="walls")  # the printed object's plate: border walls run down its sides


def reference(heights, colors, v, lateral=1, vertical=1, canvas=CANVAS):
    b = rays(v, (NX * PITCH, NY * PITCH), lateral_samples=lateral, vertical_samples=vertical)
    out = cast(heights, colors, PITCH, b.origins, b.directions, canvas.base_color, canvas.base_depth_mm,
               canvas.background, canvas.plate_sides)
    return out.reshape(v.height, v.width, lateral * vertical, -1).mean(axis=2)


@pytest.mark.parametrize("canvas", [CANVAS, WALLS], ids=lambda c: c.plate_sides)
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("azimuth", [0, 30, 90, 135, 200, 270, 333])
def test_hard_mode_matches_ray_caster(projection, azimuth, canvas):
    """At least 99.9% of pixel centres identical (to 1e-9), elevations 15 to 90, per-face colours."""
    heights, colors = design(azimuth)
    for elevation in (15, 45, 70, 90):
        v = view(projection, azimuth, elevation)
        image = render_view(heights, colors, v, canvas, Step(name="hard"))
        same = np.abs(image - reference(heights, colors, v, canvas=canvas)).max(-1) < 1e-9
        assert same.mean() >= 0.999, (elevation, same.mean())


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_rising_rays_of_a_low_eye_meet_walls_or_nothing(projection):
    """A perspective eye below the tallest bars, whose upper rays rise: the ray caster's images in
    hard mode, and in logistic and box modes images within the colours (a top seen from below, or a
    step taken at the wrong end of a cell, leaves them)."""
    heights, colors = design(11)
    v = replace(view(projection, 0, 8, resolution=(64, 48)), distance_mm=15.0)
    b = rays(v, (NX * PITCH, NY * PITCH))
    assert projection == "orthographic" or (b.directions[:, 2] > 0).mean() > 0.1
    image = render_view(heights, colors, v, WALLS, Step(name="hard"))
    same = np.abs(image - reference(heights, colors, v, canvas=WALLS)).max(-1) < 1e-9
    assert same.mean() >= 0.999, same.mean()
    for step in (Step(name="logistic", tau_mm=0.02), Step(name="box")):
        image = render_view(heights, colors, v, WALLS, step)
        assert image.min() >= -1e-12 and image.max() <= 1 + 1e-12, step.name
    box = render_view(heights, colors, v, WALLS, Step(name="box"), lateral_samples=8)
    assert np.abs(box - reference(heights, colors, v, 8, 8, canvas=WALLS)).mean() <= 2e-3


def test_an_eye_inside_a_bar_or_below_the_plate_is_refused():
    """Every pass refuses a perspective eye that would look from inside a bar (each ray would show
    that bar's top) or from below the plate; an eye over a lower bar next to it, or level with a
    top, renders."""
    heights, colors = design(3, zeros=False)
    v = View(azimuth_deg=0.0, elevation_deg=30.0, projection="perspective", resolution=(8, 8), distance_mm=1.0,
             fov_deg=40.0, target_mm=(3.3, 2.6, 0.2))
    eye = rays(v, (NX * PITCH, NY * PITCH)).origins[0]
    iy, ix = int(eye[1] // PITCH), int(eye[0] // PITCH)
    grad = [np.zeros((8, 8, 3))]
    for h, refused in ((eye[2] + 0.5, True), (eye[2], False), (eye[2] - 0.5, False)):
        heights[iy, ix] = h
        calls = (lambda: render_view(heights, colors, v, CANVAS, Step(name="hard")),
                 lambda: render_views_grad(heights, colors, (v,), CANVAS, Step(name="box"), grad),
                 lambda: render_views_loss_grad(heights, colors, (v,), CANVAS, Step(name="logistic", tau_mm=0.05),
                                                grad, "mse"))
        for call in calls:
            if refused:
                with pytest.raises(ValueError, match=rf"inside bar \(iy, ix\) = \({iy}, {ix}\)"):
                    call()
            else:
                call()
    low = replace(v, target_mm=(3.3, 2.6, -1.0))
    with pytest.raises(ValueError, match="below the plate's top"):
        render_view(heights, colors, low, CANVAS, Step(name="hard"))


# the printed object's canvas by default; the plain base's sides too with -m slow (about 5 s a case)
@pytest.mark.parametrize("canvas", [pytest.param(CANVAS, marks=pytest.mark.slow, id="base"),
                                    pytest.param(WALLS, id="walls")])
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("azimuth, elevation", [(0, 45), (30, 30), (135, 60), (250, 80), (10, 90)])
def test_box_mode_matches_supersampled_reference(projection, azimuth, elevation, canvas):
    """Mean absolute error at most 2e-3 against 8 x 8 hard samples per pixel (8 lateral columns)."""
    heights, colors = design(7)
    v = view(projection, azimuth, elevation, resolution=(64, 48))
    image = render_view(heights, colors, v, canvas, Step(name="box"), lateral_samples=8)
    assert np.abs(image - reference(heights, colors, v, 8, 8, canvas=canvas)).mean() <= 2e-3


@pytest.mark.parametrize("eye_z", [1.0 + 1e-6, 1.001, 1.01])
def test_box_mode_near_an_eye_takes_each_breakpoint_at_its_own_width(eye_z):
    """An eye just above the top of the bar in front of it: a pixel's rays spread little there and
    much further on, so the share of them that clears a breakpoint must be taken with the spread
    where that breakpoint lies (the running step used to be re-evaluated with each later crossing's
    spread: half of every sky pixel showed a wall of no height, a mean absolute error of 0.12)."""
    rng = np.random.default_rng(1)
    heights = rng.uniform(0.0, 0.6, (6, 8))
    heights[:, 0] = 1.0
    colors = rng.uniform(0, 1, (6, 8, 5, 3))
    colors[:, :, 1] = (1.0, 0.0, 0.0)  # every -x wall red, those of no height too
    el = 10.0
    v = View(azimuth_deg=0.0, elevation_deg=el, projection="perspective", resolution=(16, 16), distance_mm=1.0,
             fov_deg=90.0, target_mm=(0.2 + np.cos(np.radians(el)), 1.5, eye_z - np.sin(np.radians(el))))
    grid = (8 * PITCH, 6 * PITCH)
    b = rays(v, grid, lateral_samples=8, vertical_samples=64)
    ref = cast(heights, colors, PITCH, b.origins, b.directions, WALLS.base_color, WALLS.base_depth_mm,
               WALLS.background, WALLS.plate_sides).reshape(16, 16, 512, 3).mean(axis=2)
    image = render_view(heights, colors, v, WALLS, Step(name="box"), lateral_samples=8)
    assert np.abs(image - ref).mean() <= 1e-3


def test_coarse_wide_angle_perspective_pixels_take_more_box_rows():
    """16 x 12 pixels over a 120-degree field of view: a pixel spans 12.4 degrees at the image's
    centre, and the first-order box over 4 sub-rows had a mean absolute error of 3.7e-3 against
    8 x 128 samples per pixel (8 x 8 samples are too few to be the reference here: with 25 sub-rows
    the image is 6e-4 from 8 x 128 and 2.6e-3 from 8 x 8)."""
    heights, colors = design(21)
    v = View(azimuth_deg=100.0, elevation_deg=75.0, projection="perspective", resolution=(16, 12), distance_mm=4.0,
             fov_deg=120.0)
    assert box_sampling(v, 8)[1] == 25  # 12.4 degrees in sub-rows of at most 0.5
    image = render_view(heights, colors, v, WALLS, Step(name="box"), lateral_samples=8)
    assert np.abs(image - reference(heights, colors, v, 8, 128, canvas=WALLS)).mean() <= 1e-3


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("azimuth, elevation", [(0, 45), (30, 30), (135, 60), (250, 8)])
def test_the_box_half_width_is_the_pixels_spread_where_its_rays_cross_a_wall(projection, azimuth, elevation):
    """The box step's half-width at a wall (``_half_width``) is half the height between the rays
    through a pixel's top and bottom edges where they cross that wall: exactly for orthographic
    pixels, to first order (here 1e-3 relative) for perspective ones. The supersampled reference
    above checks the image; this checks the width itself, which a perspective image's error hides
    (a 30% wider step moved its mean error by 15% only)."""
    from vdinv.heightfield import _half_width

    v = view(projection, azimuth, elevation)
    b = rays(v, (NX * PITCH, NY * PITCH))
    half = 0.5 * b.pixel_height
    checked = 0
    for axis, plane in ((0, 3.0), (1, 2.5)):
        for r in range(0, len(b.directions), 7):
            o, d = b.origins[r], b.directions[r]
            if abs(d[axis]) < 0.2 * np.linalg.norm(d) or (plane - o[axis]) / d[axis] <= 0:  # along it, or behind
                continue
            heights = []
            for delta in (half, -half):  # the pixel's top and bottom edge rays
                o_edge, d_edge = (o, d + delta * b.up) if b.perspective else (o + delta * b.up, d)
                t = (plane - o_edge[axis]) / d_edge[axis]
                heights.append(o_edge[2] + t * d_edge[2])
            t = (plane - o[axis]) / d[axis]
            width = _half_width(t, axis, d[0], d[1], d[2], b.up, b.perspective, half)
            assert width == pytest.approx(abs(heights[0] - heights[1]) / 2, rel=1e-3 if b.perspective else 1e-9)
            checked += 1
    assert checked > 100


@pytest.mark.parametrize("along_mm", [-1500.0, 1200.0, 5e4])
def test_an_orthographic_image_does_not_depend_on_where_its_target_lies_along_the_line_of_sight(along_mm):
    """target_mm moved along the view's forward direction, even far beyond the grid (the rays
    used to start past it and see only the background), gives the same image."""
    from vdinv.cameras import frame

    heights, colors = design(2)
    v = view("orthographic", 30, 45)
    moved = replace(v, target_mm=tuple(np.asarray(TARGET) + along_mm * frame(v, (NX * PITCH, NY * PITCH)).forward))
    for step in (Step(name="hard"), Step(name="box")):
        image = render_view(heights, colors, v, CANVAS, step)
        np.testing.assert_allclose(render_view(heights, colors, moved, CANVAS, step), image, atol=1e-9)
    assert np.abs(image - np.asarray(CANVAS.background)).max(-1).mean() > 0.1  # the bars are in view


def test_a_box_step_without_lateral_samples_is_refused():
    from vdinv.errors import InputError

    heights, colors = design(2)
    for bad in (0, -1, 2.5):
        with pytest.raises(InputError, match="^lateral_samples: "):
            render_view(heights, colors, view("orthographic", 30, 45), CANVAS, Step(name="box"), lateral_samples=bad)


def test_rays_off_the_grid_see_the_background_and_the_base_side_is_seen():
    heights, colors = design(1)
    v = View(azimuth_deg=0, elevation_deg=10, projection="orthographic", resolution=(64, 64), extent_mm=30.0)
    image = render_view(heights, colors, v, CANVAS, Step(name="hard"))
    np.testing.assert_allclose(image[0, 0], CANVAS.background, atol=1e-12)
    assert np.any(np.abs(image - np.asarray(CANVAS.base_color)).max(-1) < 1e-12)


def test_plate_walls_continue_the_border_bars_outer_walls():
    """Where the base plate's side shows, ``plate_sides="walls"`` shows the outer wall colour of the
    border bar above it, and those pixels' gradients reach that wall's colour (exact: the image is
    linear in the colours)."""
    heights, colors = design(1)
    v = View(azimuth_deg=0, elevation_deg=10, projection="orthographic", resolution=(128, 128), extent_mm=30.0)
    plain, walls = (render_view(heights, colors, v, c, Step(name="hard")) for c in (CANVAS, WALLS))
    side = np.abs(plain - np.asarray(CANVAS.base_color)).max(-1) < 1e-12
    assert side.sum() > 40
    outer = colors[:, 0, 1]  # the -x walls of column 0, which this view faces
    assert np.all(np.abs(walls[side][:, None] - outer[None]).max(-1).min(-1) < 1e-12)
    g = np.repeat(side[..., None], 3, axis=-1).astype(np.float64)
    _, grad_c = render_view_grad(heights, colors, v, WALLS, Step(name="hard"), g)
    np.testing.assert_allclose(grad_c[:, 0, 1].sum(0), side.sum() * np.ones(3), rtol=1e-12)


LOW_EYE = replace(view("perspective", 0, 8, resolution=(40, 30)), distance_mm=15.0)  # its upper rays rise


@pytest.mark.parametrize("step", [Step(name="logistic", tau_mm=0.1), Step(name="box")], ids=lambda s: s.name)
@pytest.mark.parametrize("projection", ["orthographic", "perspective", "low eye"])
@pytest.mark.parametrize("per_face", [False, True])
def test_gradients_match_finite_differences(step, projection, per_face):
    """Central differences, h = 1e-6: agreement to 1e-6 of the largest gradient, heights and colours
    (the low eye: a perspective eye below the tallest bars, whose rays rise over part of the grid)."""
    heights, colors = design(3, per_face=per_face, zeros=False)
    rng = np.random.default_rng(5)
    v = LOW_EYE if projection == "low eye" else view(projection, 37, 50, resolution=(40, 30))
    target = rng.uniform(0, 1, (30, 40, 3))

    def loss(h, c):
        return float(np.sum((render_view(h, c, v, CANVAS, step) - target) ** 2))

    image = render_view(heights, colors, v, CANVAS, step)
    grad_h, grad_c = render_view_grad(heights, colors, v, CANVAS, step, 2 * (image - target))
    eps = 1e-6
    for _ in range(10):
        idx = (rng.integers(NY), rng.integers(NX))
        e = np.zeros_like(heights)
        e[idx] = eps
        fd = (loss(heights + e, colors) - loss(heights - e, colors)) / (2 * eps)
        assert grad_h[idx] == pytest.approx(fd, abs=1e-6 * max(1.0, np.abs(grad_h).max()))
    for _ in range(10):
        idx = tuple(int(rng.integers(s)) for s in colors.shape)
        e = np.zeros_like(colors)
        e[idx] = eps
        fd = (loss(heights, colors + e) - loss(heights, colors - e)) / (2 * eps)
        assert grad_c[idx] == pytest.approx(fd, abs=1e-6 * max(1.0, np.abs(grad_c).max()))
    assert np.abs(grad_h).max() > 0


@pytest.mark.parametrize("step", [Step(name="hard"), Step(name="logistic", tau_mm=0.1), Step(name="box")],
                         ids=lambda s: s.name)
def test_per_bar_colours_render_as_the_face_colours_they_stand_for(step):
    """Per-bar colours drop the breakpoint between a wall and the top above it: same image and gradients."""
    heights, colors = design(11, per_face=False)
    faces = face_colors(colors)
    rng = np.random.default_rng(2)
    for v in (view("perspective", 30, 40), view("orthographic", 200, 65)):
        image = render_view(heights, colors, v, CANVAS, step)
        np.testing.assert_allclose(image, render_view(heights, faces, v, CANVAS, step), rtol=0, atol=1e-12)
        if step.name == "hard":
            continue
        g = rng.uniform(-1, 1, image.shape)
        grad_h, grad_c = render_view_grad(heights, colors, v, CANVAS, step, g)
        face_h, face_c = render_view_grad(heights, faces, v, CANVAS, step, g)
        np.testing.assert_allclose(grad_h, face_h, rtol=0, atol=1e-9 * np.abs(face_h).max())
        np.testing.assert_allclose(grad_c, face_c.sum(axis=2), rtol=0, atol=1e-12)


def test_the_result_does_not_depend_on_the_thread_count():
    """Threads take chunks of pixels in turn; 3500 pixels do not split into whole chunks per thread."""
    heights, colors = design(5)
    v = view("perspective", 120, 35, resolution=(70, 50))
    step = Step(name="logistic", tau_mm=0.1)
    g = np.random.default_rng(4).uniform(-1, 1, (50, 70, 3))
    threads = nb.get_num_threads()
    try:
        nb.set_num_threads(1)
        image, (grad_h, grad_c) = render_view(heights, colors, v, CANVAS, step), render_view_grad(
            heights, colors, v, CANVAS, step, g)
    finally:
        nb.set_num_threads(threads)
    np.testing.assert_array_equal(render_view(heights, colors, v, CANVAS, step), image)
    many_h, many_c = render_view_grad(heights, colors, v, CANVAS, step, g)
    np.testing.assert_allclose(many_h, grad_h, rtol=0, atol=1e-12 * np.abs(grad_h).max())
    np.testing.assert_allclose(many_c, grad_c, rtol=0, atol=1e-12)


def test_views_sharing_gradient_buffers_sum_their_gradients():
    heights, colors = design(8)
    step = Step(name="box")
    views = [view("perspective", 30, 40), view("orthographic", 200, 65), view("perspective", 300, 20)]
    rng = np.random.default_rng(6)
    grads = [rng.uniform(-1, 1, (v.height, v.width, 3)) for v in views]
    grad_h, grad_c = render_views_grad(heights, colors, views, CANVAS, step, grads)
    single = [render_view_grad(heights, colors, v, CANVAS, step, g) for v, g in zip(views, grads)]
    np.testing.assert_allclose(grad_h, sum(a for a, _ in single), rtol=0, atol=1e-12 * np.abs(grad_h).max())
    np.testing.assert_allclose(grad_c, sum(b for _, b in single), rtol=0, atol=1e-12)


# each step mode, loss and colour layout once (every variant is a kernel of its own to compile)
FUSED_CASES = [(Step(name="logistic", tau_mm=0.1), "mse", True), (Step(name="box"), "de2000", False),
               (Step(name="hard"), "lab", True)]


@pytest.mark.parametrize(("step", "loss", "per_face"), FUSED_CASES, ids=lambda c: getattr(c, "name", str(c)))
def test_the_fused_loss_pass_equals_the_separate_passes(step, loss, per_face):
    """One trace per ray with a replayed tape gives the images, loss and gradients of render, loss
    and gradient pass, views weighted; a grazing view's rays cross whole rows of cells."""
    heights, colors = design(11, per_face)
    views = [view("perspective", 30, 40), view("orthographic", 200, 65), view("orthographic", 0.0, 3.0)]
    rng = np.random.default_rng(12)
    targets = [rng.uniform(0.02, 1, (v.height, v.width, 3)) for v in views]
    weights = (1.0, 2.5, 0.5)
    images = [render_view(heights, colors, v, WALLS, step) for v in views]
    value, grads = weighted_loss(loss, images, targets, weights)
    grad_h, grad_c = render_views_grad(heights, colors, views, WALLS, step, grads)
    fused, fused_images, fused_h, fused_c = render_views_loss_grad(heights, colors, views, WALLS, step, targets, loss,
                                                                   weights)
    for a, b in zip(fused_images, images):
        np.testing.assert_array_equal(a, b)
    assert fused == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose(fused_h, grad_h, rtol=0, atol=1e-12 * max(np.abs(grad_h).max(), 1e-300))
    np.testing.assert_allclose(fused_c, grad_c, rtol=0, atol=1e-12 * np.abs(grad_c).max())
    assert (np.abs(grad_h).max() > 0) == (step.name != "hard")


def test_mse_loss_and_gradient():
    rng = np.random.default_rng(7)
    images = [rng.uniform(0, 1, (4, 5, 3)), rng.uniform(0, 1, (6, 2, 3)).astype(np.float32)]
    targets = [rng.uniform(0, 1, (4, 5, 3)), rng.uniform(0, 1, (2, 6, 3)).transpose(1, 0, 2)]  # not contiguous
    loss, grads = mse(images, targets)
    diffs = [np.asarray(i, dtype=np.float64) - t for i, t in zip(images, targets)]
    count = sum(d.size for d in diffs)
    assert loss == pytest.approx(sum(float((d**2).sum()) for d in diffs) / count, rel=1e-12)
    for g, d in zip(grads, diffs):
        np.testing.assert_allclose(g, 2 * d / count, rtol=1e-12)



def test_a_view_given_lists_renders_like_one_given_tuples():
    """A library caller's lists (or arrays) for the resolution and the target become tuples, so the
    view stays hashable (the renderer caches per view)."""
    heights, colors = design(2)
    listed = View(azimuth_deg=30.0, elevation_deg=50.0, projection="orthographic", resolution=[12, 9],
                  extent_mm=9.0, target_mm=np.array(TARGET))
    tupled = replace(listed, resolution=(12, 9), target_mm=TARGET)
    assert listed == tupled
    np.testing.assert_array_equal(render_view(heights, colors, listed, CANVAS, Step(name="hard")),
                                  render_view(heights, colors, tupled, CANVAS, Step(name="hard")))


@pytest.mark.parametrize("elevation", [89.99, 89.999, 89.9999])
def test_box_mode_holds_up_to_just_short_of_straight_down(elevation):
    """A pixel's height, as a height on a wall, grows as 1 / cos(el): the rays must start above all
    of it (from 1 m back the box step lost cells behind the origin: 1.4e-2 at 89.999 degrees)."""
    heights, colors = design(4)
    v = View(azimuth_deg=33.0, elevation_deg=elevation, projection="orthographic", resolution=(16, 12),
             extent_mm=9.0, target_mm=TARGET)
    image = render_view(heights, colors, v, CANVAS, Step(name="box"), lateral_samples=8)
    assert np.abs(image - reference(heights, colors, v, 8, 32)).mean() <= 2e-3
