"""The 2D strip model against the brute-force ray caster and finite differences."""

import numpy as np
import pytest
from raycast2d import cast

from vdinv.errors import InputError
from vdinv.steps import Rays, Step
from vdinv.strips import Camera2D, StripScene, camera_breaks, camera_breaks_grad, check_design, render, render_grad

WIDTH, K_H = 6.0, 4.0


def scene_for(*cameras):
    return StripScene(cameras=cameras, total_width_mm=WIDTH, max_height_mm=K_H,
                      base_color=(0.1, 0.2, 0.3), background=(0.9, 0.8, 0.7))


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("elevation", [10, 23, 37, 45, 58, 71, 80])
@pytest.mark.parametrize("per_face", [False, True])
def test_hard_mode_agrees_with_ray_caster(side, elevation, per_face):
    """Every ray away from exact ties (1e-9 mm from a breakpoint) sees the caster's colour (to 1e-12)."""
    rng = np.random.default_rng(elevation + 100 * per_face + (side == "right"))
    for n in (1, 7, 20):
        cam = Camera2D.covering(side, elevation, 400, total_width_mm=WIDTH, max_height_mm=K_H)
        cam = Camera2D(side=side, elevation_deg=elevation, rays=Rays.uniform(-1.0, cam.rays.edges[-1] + 1.0, 400))
        scene = scene_for(cam)
        heights = rng.uniform(0, K_H, n)
        heights[rng.random(n) < 0.2] = 0.0
        colors = rng.uniform(0, 1, (n, 3, 3) if per_face else (n, 3))
        (image,), _ = render(heights, colors, scene, Step(name="hard"))
        reference = cast(heights, colors, scene, cam, cam.rays.centers)
        breaks, _ = camera_breaks(heights, cam, WIDTH / n)
        clear = np.abs(cam.rays.centers[:, None] - breaks[None, :]).min(1) > 1e-9
        assert clear.mean() > 0.95
        np.testing.assert_allclose(image[clear], reference[clear], rtol=0, atol=1e-12)  # telescoped sums round


def test_base_and_background_are_seen():
    cam = Camera2D(side="left", elevation_deg=45, rays=Rays(np.array([-2.0, -1.0, 100.0, 101.0])))
    scene = scene_for(cam)
    (image,), _ = render(np.ones(3), np.full((3, 3), 0.5), scene, Step(name="hard"))
    np.testing.assert_array_equal(image[0], scene.base_color)
    np.testing.assert_array_equal(image[-1], scene.background)


def loss_and_grad(heights, colors, scene, targets, step):
    images, tape = render(heights, colors, scene, step)
    loss = sum(float(np.sum((a - t) ** 2)) for a, t in zip(images, targets))
    return loss, render_grad(tape, [2 * (a - t) for a, t in zip(images, targets)])


@pytest.mark.parametrize("step", [Step(name="logistic", tau_mm=0.15), Step(name="box")], ids=lambda s: s.name)
@pytest.mark.parametrize("per_face", [False, True])
def test_gradients_match_finite_differences(step, per_face):
    """Central differences with h = 1e-6 (mm, colour units): agreement to 1e-5 of the largest gradient."""
    rng = np.random.default_rng(11 + per_face)
    n = 9
    cams = (Camera2D.covering("left", 40, 150, total_width_mm=WIDTH, max_height_mm=K_H),
            Camera2D.covering("right", 65, 120, total_width_mm=WIDTH, max_height_mm=K_H))
    scene = scene_for(*cams)
    heights = rng.uniform(0.2, K_H - 0.2, n)
    colors = rng.uniform(0, 1, (n, 3, 3) if per_face else (n, 3))
    targets = [rng.uniform(0, 1, (c.rays.count, 3)) for c in cams]
    _, (grad_h, grad_c) = loss_and_grad(heights, colors, scene, targets, step)
    eps = 1e-6

    def fd(h, c, dh, dc):
        return (loss_and_grad(h + dh, c + dc, scene, targets, step)[0]
                - loss_and_grad(h - dh, c - dc, scene, targets, step)[0]) / (2 * eps)

    fd_h = np.array([fd(heights, colors, eps * e, 0.0) for e in np.eye(n)])
    assert np.abs(fd_h).max() > 0
    np.testing.assert_allclose(grad_h, fd_h, atol=1e-5 * np.abs(fd_h).max())
    flat = np.zeros(colors.size)
    fd_c = np.empty(colors.size)
    for i in range(colors.size):
        flat[:] = 0
        flat[i] = eps
        fd_c[i] = fd(heights, colors, 0.0, flat.reshape(colors.shape))
    np.testing.assert_allclose(grad_c.ravel(), fd_c, atol=1e-5 * np.abs(fd_c).max())


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_tied_running_max_passes_its_gradient_to_the_earlier_strip(side):
    """Two strips whose exit margins tie (strip 1 stands exactly one slope-step of width taller
    than strip 0 would need): the running max after both passes its gradient to strip 0, the
    earlier one along the camera's rays, as the docstring says; a strip above the tie takes it."""
    cam = Camera2D.covering(side, 45, 8, total_width_mm=3.0, max_height_mm=K_H)
    w = 1.0  # three strips over 3 mm
    step = cam.slope * w
    order = [0, 1, 2] if side == "left" else [2, 1, 0]  # strip indices in camera order
    for above, holder in ((0.0, 0), (0.5, 1)):
        h = np.zeros(3)
        h[order[0]], h[order[1]], h[order[2]] = 2.0, 2.0 - step + above, 0.0  # theta_1 = theta_0 (+ above)
        theta = h[order] + cam.slope * w * np.arange(1, 4)  # as camera_breaks computes the exit margins
        assert (theta[1] == theta[0]) == (above == 0.0)  # an exact tie, not one rounded either way
        breaks, tape = camera_breaks(h, cam, w)
        grad = np.zeros_like(breaks)
        grad[4] = 1.0  # M_1, the running max after the first two strips in camera order
        assert camera_breaks_grad(tape, grad, cam).tolist() == np.eye(3)[order[holder]].tolist(), above


def test_hidden_strip_gets_no_height_gradient():
    cams = (Camera2D.covering("left", 45, 300, total_width_mm=WIDTH, max_height_mm=K_H),
            Camera2D.covering("right", 45, 300, total_width_mm=WIDTH, max_height_mm=K_H))
    scene = scene_for(*cams)
    heights = np.array([0.0, 4.0, 0.1, 4.0, 0.0, 0.0])  # strip 2 is hidden from both sides
    colors = np.random.default_rng(0).uniform(size=(6, 3))
    targets = [np.zeros((300, 3))] * 2
    _, (grad_h, grad_c) = loss_and_grad(heights, colors, scene, targets, Step(name="box"))
    assert grad_h[2] == 0 and np.all(grad_c[2] == 0)
    assert grad_h[1] != 0


@pytest.mark.parametrize("kwargs, field", [
    (dict(total_width_mm=-1.0), "total_width_mm"),
    (dict(max_height_mm=float("nan")), "max_height_mm"),
    (dict(background=(0.0, 2.0, 0.0)), "background"),
])
def test_bad_scene_is_rejected(kwargs, field):
    cam = Camera2D.covering("left", 45, 10, total_width_mm=1.0, max_height_mm=1.0)
    base = dict(cameras=(cam,), total_width_mm=1.0, max_height_mm=1.0)
    with pytest.raises(InputError, match=f"^{field}:"):
        StripScene(**{**base, **kwargs})


def test_bad_cameras_are_rejected():
    rays = Rays.uniform(0, 1, 4)
    with pytest.raises(InputError, match="^side: unknown value 'top'; valid: left, right"):
        Camera2D(side="top", elevation_deg=45, rays=rays)
    with pytest.raises(InputError, match=r"^elevation_deg: 90 is outside the valid range \(0, 90\)"):
        Camera2D(side="left", elevation_deg=90, rays=rays)


def test_bad_designs_are_rejected():
    scene = scene_for(Camera2D.covering("left", 45, 10, total_width_mm=WIDTH, max_height_mm=K_H))
    ok_c = np.full((3, 3), 0.5)
    with pytest.raises(InputError, match="^heights: contains NaN"):
        check_design([1.0, np.nan, 1.0], ok_c, scene)
    with pytest.raises(InputError, match=r"^heights: values must lie in \[0, 4\]"):
        check_design([1.0, 5.0, 1.0], ok_c, scene)
    with pytest.raises(InputError, match=r"^colors: values must lie in \[0, 1\]"):
        check_design([1.0, 1.0, 1.0], ok_c + 0.6, scene)
    with pytest.raises(InputError, match="^colors: axis 0 must have length 3"):
        check_design([1.0, 1.0, 1.0], np.full((2, 3), 0.5), scene)
    with pytest.raises(InputError, match="^colors: per-face colours need shape"):
        check_design([1.0, 1.0, 1.0], np.full((3, 2, 3), 0.5), scene)
    h, c = check_design([1.0, 2.0, 3.0], ok_c, scene)
    assert h.dtype == np.float64 and c.shape == (3, 3)
