"""The optimiser on the 3D heightfield model, and the jitter of its sub-samples from step to step."""

import numpy as np

from vdinv.cameras import View, rays
from vdinv.design3d import HeightfieldProblem, jitter_shift
from vdinv.heightfield import Canvas, render_views_loss_grad
from vdinv.optimize import OptimizerSettings, coarse_shape, initial_design, optimize
from vdinv.steps import Step

N, PITCH, K_H = 8, 0.5, 2.0
VIEWS = tuple(View(azimuth_deg=a, elevation_deg=e, projection=p, resolution=(32, 32), extent_mm=6.0,
                   distance_mm=15.0, fov_deg=35.0)
              for a, e, p in ((0, 45, "orthographic"), (120, 60, "perspective"), (240, 35, "orthographic")))


def hidden_truth(seed=0, per_face=False):
    rng = np.random.default_rng(seed)
    heights = rng.uniform(0.3, K_H - 0.3, (N, N))
    colors = rng.uniform(0.1, 0.9, (N, N, 5, 3) if per_face else (N, N, 3))
    blank = HeightfieldProblem(VIEWS, tuple(np.zeros((32, 32, 3)) for _ in VIEWS), (N * PITCH, N * PITCH), K_H,
                               Canvas(pitch_mm=PITCH, background=(0.2, 0.2, 0.2)))
    targets = tuple(blank.render(heights, colors, Step(name="box")))
    return HeightfieldProblem(VIEWS, targets, blank.size_mm, K_H, blank.canvas), heights, colors


def test_recovers_a_hidden_heightfield_from_a_perturbed_start():
    problem, heights, colors = hidden_truth()
    rng = np.random.default_rng(1)
    h0 = np.clip(heights + rng.normal(0, 0.1, heights.shape), 0, K_H)
    c0 = np.clip(colors + rng.normal(0, 0.1, colors.shape), 0, 1)
    start = problem.loss(h0, c0, Step(name="box"))
    settings = OptimizerSettings(techniques=("clamp",), steps=300, lr_height_mm=0.01, lr_color=0.01)
    result = optimize(problem, h0, c0, settings, rng=rng)
    end = problem.loss(result.heights, result.colors, Step(name="box"))
    assert end < start / 20


def test_coarse_to_fine_on_the_grid():
    problem, _, _ = hidden_truth(seed=2, per_face=True)
    settings = OptimizerSettings(techniques=("subdivide", "clamp", "smooth"), steps=60, subdivide_levels=2)
    h0, c0 = initial_design("uniform", coarse_shape((N, N), settings), (5, 3), K_H, np.random.default_rng(0))
    assert h0.shape == (2, 2)
    result = optimize(problem, h0, c0, settings, rng=np.random.default_rng(0))
    assert result.heights.shape == (N, N) and result.colors.shape == (N, N, 5, 3)
    assert result.loss_history[-1] < result.loss_history[0]


FINE = 32  # bars of 0.125 mm: four to a pixel of the views below, two to the spacing of two sub-samples
FINE_VIEWS = tuple(View(azimuth_deg=a, elevation_deg=40.0, projection=p, resolution=(8, 8), extent_mm=4.0,
                        distance_mm=12.0, fov_deg=19.0)
                   for a, p in ((90.0, "orthographic"), (75.0, "perspective")))


def fine_problem(jitter: bool) -> HeightfieldProblem:
    return HeightfieldProblem(FINE_VIEWS, tuple(np.zeros((8, 8, 3)) for _ in FINE_VIEWS), (4.0, 4.0), K_H,
                              Canvas(pitch_mm=0.125), lateral_samples=2, jitter=jitter)


def test_jitter_shifts_are_centred_at_step_0_and_spread_over_the_spacing():
    shifts = np.array([jitter_shift(k) for k in range(1000)])
    assert shifts[0] == 0.0 and np.all((-0.5 <= shifts) & (shifts < 0.5))
    for first in (0, 1, 37, 500):  # any 16 consecutive steps leave no gap wider than 2/16 of the spacing
        run = np.sort(shifts[first:first + 16])
        assert np.diff(np.concatenate([run, [run[0] + 1.0]])).max() < 2.0 / 16


def test_a_shift_of_one_spacing_moves_each_sub_sample_onto_its_neighbour():
    for view in FINE_VIEWS:
        b = rays(view, (4.0, 4.0), lateral_samples=4, vertical_samples=2)
        moved = b.shifted(1.0)
        rows = lambda a: a.reshape(8, 8, 2, 4, 3)  # noqa: E731 (height, width, sub-rows, sub-columns, xyz)
        for name in ("origins", "directions"):
            np.testing.assert_allclose(rows(getattr(moved, name))[..., :-1, :], rows(getattr(b, name))[..., 1:, :],
                                       atol=1e-12)
        assert b.shifted(0.0) is b


def test_jittered_steps_average_to_the_resolved_pixel_where_fixed_sub_samples_do_not():
    """Bars a quarter of a pixel wide, two sub-samples per pixel: the fixed samples' images miss
    what lies between them (mean absolute error against 64 sub-samples over 0.02), and the mean of
    64 jittered steps' images is within 4e-3 of it (and under a fifth of the fixed error)."""
    rng = np.random.default_rng(3)
    heights, colors = rng.uniform(0.0, K_H, (FINE, FINE)), rng.uniform(0.0, 1.0, (FINE, FINE, 5, 3))
    canvas, step, zeros = Canvas(pitch_mm=0.125), Step(name="box"), [np.zeros((8, 8, 3))] * 2

    def images(samples, shift):
        return render_views_loss_grad(heights, colors, FINE_VIEWS, canvas, step, zeros, "mse",
                                      lateral_samples=samples, lateral_shift=shift)[1]

    resolved, fixed = images(64, 0.0), images(2, 0.0)
    runs = [images(2, jitter_shift(k)) for k in range(64)]
    for v in range(len(FINE_VIEWS)):
        jittered = np.mean([r[v] for r in runs], axis=0)
        fixed_error, jitter_error = np.abs(fixed[v] - resolved[v]).mean(), np.abs(jittered - resolved[v]).mean()
        assert fixed_error > 0.02 and jitter_error < 4e-3 and jitter_error < fixed_error / 5


def test_the_problem_jitters_only_when_asked_and_keeps_step_0_centred():
    rng = np.random.default_rng(4)
    heights, colors = rng.uniform(0.0, K_H, (FINE, FINE)), rng.uniform(0.0, 1.0, (FINE, FINE, 5, 3))
    plain, jittered, step = fine_problem(False), fine_problem(True), Step(name="box")
    centred = plain.loss_grad(heights, colors, step)
    for result in (plain.loss_grad(heights, colors, step, sample=5), jittered.loss_grad(heights, colors, step)):
        assert result[0] == centred[0] and np.array_equal(result[1], centred[1])
    moved = jittered.loss_grad(heights, colors, step, sample=5)
    expected = render_views_loss_grad(heights, colors, FINE_VIEWS, canvas=Canvas(pitch_mm=0.125), step=step,
                                      targets=jittered.targets, loss="mse", lateral_samples=2,
                                      lateral_shift=jitter_shift(5))
    assert moved[0] != centred[0] and moved[0] == expected[0] and np.array_equal(moved[1], expected[2])


def test_the_optimiser_gives_every_evaluation_its_steps_sample():
    """Each step's evaluations (its gradient, and a perturbation's polishing and comparisons) see
    one sample, the step's index."""
    seen = []

    class Recording:
        max_height_mm = K_H

        def loss_grad(self, heights, colors, step, *, sample=0):
            seen.append(sample)
            return float(np.sum(heights ** 2) + np.sum(colors ** 2)), 2 * heights, 2 * colors

    settings = OptimizerSettings(techniques=("clamp", "perturb"), steps=12, perturb_every=4, perturb_tries=2,
                                 perturb_polish=1, perturb_until=1.0)
    optimize(Recording(), np.ones((4, 4)), np.full((4, 4, 3), 0.5), settings, rng=np.random.default_rng(0))
    assert seen == sorted(seen) and set(seen) == set(range(12))
    assert all(seen.count(t) > 1 for t in (4, 8)) and seen.count(1) == 1
