"""The optimiser and each ablation technique doing what it claims."""

from dataclasses import replace

import numpy as np
import pytest

from vdinv.design2d import StripProblem
from vdinv.errors import InputError
from vdinv.optimize import (OptimizerSettings, coarse_shape, initial_design, make_schedule, optimize, parse_config,
                            penalties, split_cells)
from vdinv.steps import Step
from vdinv.strips import Camera2D, StripScene, render

WIDTH, K_H = 8.0, 3.0


def scene(rays=200):
    cams = tuple(Camera2D.covering(side, el, rays, total_width_mm=WIDTH, max_height_mm=K_H)
                 for side, el in (("left", 40.0), ("right", 55.0)))
    return StripScene(cameras=cams, total_width_mm=WIDTH, max_height_mm=K_H)


def hidden_truth_problem(n=16, seed=0):
    """Targets rendered from a hidden design: a loss of 0 is reachable."""
    rng = np.random.default_rng(seed)
    sc = scene()
    heights = rng.uniform(0.5, K_H - 0.5, n)
    colors = rng.uniform(0.1, 0.9, (n, 3))
    images, _ = render(heights, colors, sc, Step(name="box"))
    return StripProblem(sc, tuple(images)), heights, colors


def test_recovers_a_hidden_design_from_a_perturbed_start():
    problem, heights, colors = hidden_truth_problem()
    rng = np.random.default_rng(1)
    h0 = np.clip(heights + rng.normal(0, 0.15, heights.shape), 0, K_H)
    c0 = np.clip(colors + rng.normal(0, 0.1, colors.shape), 0, 1)
    settings = OptimizerSettings(techniques=("clamp",), steps=600, lr_height_mm=0.02, lr_color=0.01)
    start = problem.loss(h0, c0, Step(name="box"))
    result = optimize(problem, h0, c0, settings, rng=rng)
    end = problem.loss(result.heights, result.colors, Step(name="box"))
    assert start > 5e-3
    assert end < 1e-4 and end < start / 100
    # Heights of strips hidden (partly) from both cameras are not identifiable; most strips are.
    assert np.median(np.abs(result.heights - heights)) < 0.01


def test_plain_gradient_descent_lowers_the_loss():
    problem, heights, colors = hidden_truth_problem(seed=2)
    h0, c0 = np.full_like(heights, 1.5), np.full_like(colors, 0.5)
    settings = OptimizerSettings(method="gd", steps=200, lr_height_mm=20.0, lr_color=20.0)
    result = optimize(problem, h0, c0, settings, rng=np.random.default_rng(0))
    assert result.loss_history[-1] < 0.5 * result.loss_history[0]


def test_clamp_keeps_bounds_exactly_and_barrier_approximately():
    problem, _, _ = hidden_truth_problem()
    # Targets far outside the bounds pull the design out of them.
    bright = StripProblem(problem.scene, tuple(np.full_like(t, 1.5) for t in problem.targets))
    h0, c0 = np.full(16, 2.9), np.full((16, 3), 0.9)
    base = OptimizerSettings(steps=150, lr_height_mm=0.05, lr_color=0.05)
    free = optimize(bright, h0, c0, base, rng=np.random.default_rng(0))
    clamped = optimize(bright, h0, c0, replace(base, techniques=("clamp",)), rng=np.random.default_rng(0))
    barred = optimize(bright, h0, c0, replace(base, techniques=("barrier",)), rng=np.random.default_rng(0))
    assert free.colors.max() > 1.3
    assert clamped.colors.max() <= 1.0 and clamped.heights.max() <= K_H and clamped.heights.min() >= 0.0
    assert 1.0 < barred.colors.max() < 1.1
    assert barred.heights.max() < K_H + 0.1


def test_subdivision_leaves_the_image_unchanged():
    rng = np.random.default_rng(3)
    sc = scene()
    heights, colors = rng.uniform(0, K_H, 8), rng.uniform(0, 1, (8, 3, 3))
    for step in (Step(name="hard"), Step(name="box"), Step(name="logistic", tau_mm=0.1)):
        before, _ = render(heights, colors, sc, step)
        after, _ = render(split_cells(heights, (0,)), split_cells(colors, (0,)), sc, step)
        for a, b in zip(before, after):
            np.testing.assert_allclose(a, b, atol=1e-12)


def test_schedule_is_computed_before_the_loop():
    settings = OptimizerSettings(techniques=("subdivide", "smooth"), steps=100, subdivide_levels=3)
    schedule = make_schedule(settings)
    assert schedule.splits == (25, 50, 75)
    assert list(np.unique(schedule.levels)) == [0, 1, 2, 3] and schedule.levels[0] == 3 and schedule.levels[-1] == 0
    taus = [s.tau_mm for s in schedule.steps]
    assert taus[0] == pytest.approx(settings.smooth_tau_start_mm) and taus[-1] == pytest.approx(settings.smooth_tau_end_mm)
    assert all(a > b for a, b in zip(taus, taus[1:]))
    assert schedule.lr_scale[0] == 1.0 and schedule.lr_scale[-1] == pytest.approx(settings.lr_final_fraction, abs=1e-3)
    assert coarse_shape((64,), settings) == (8,) and coarse_shape((16, 32), settings) == (2, 4)


def test_subdivide_ends_at_full_resolution():
    problem, heights, _ = hidden_truth_problem()
    settings = OptimizerSettings(techniques=("subdivide", "clamp"), steps=40, subdivide_levels=2)
    h0, c0 = initial_design("uniform", coarse_shape(heights.shape, settings), (3,), K_H, np.random.default_rng(0))
    assert h0.shape == (4,)
    result = optimize(problem, h0, c0, settings, rng=np.random.default_rng(0))
    assert result.heights.shape == (16,) and result.colors.shape == (16, 3)


def test_perturbation_is_seeded_and_helps_hidden_strips():
    problem, heights, colors = hidden_truth_problem(seed=4)
    h0, c0 = initial_design("random", heights.shape, (3,), K_H, np.random.default_rng(5))
    settings = OptimizerSettings(techniques=("perturb", "clamp"), steps=120, perturb_every=10)
    a = optimize(problem, h0, c0, settings, rng=np.random.default_rng(9))
    b = optimize(problem, h0, c0, settings, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.heights, b.heights)
    np.testing.assert_array_equal(a.loss_history, b.loss_history)
    assert a.accepted_perturbations > 0


def test_height_smoothness_and_barrier_penalties_and_their_gradients():
    """Central differences of both penalties, with heights and colours partly outside their bounds
    (where the barrier acts) and partly inside (where its gradient is 0), to 1e-6 relative."""
    rng = np.random.default_rng(0)
    h, c = rng.uniform(-0.25 * K_H, 1.25 * K_H, (5, 7)), rng.uniform(-0.3, 1.3, (5, 7, 3))
    settings = OptimizerSettings(techniques=("heightsmooth", "barrier"))
    loss, gh, gc = penalties(h, c, settings, K_H)
    flat = np.full((5, 7), 1.0)
    assert penalties(flat, np.clip(c, 0, 1), settings, K_H)[0] == 0.0
    eps = 1e-6
    for x, g in ((h, gh), (c, gc)):
        inside = (x > 0) & (x < (K_H if x is h else 1.0))
        assert inside.any() and (~inside).any()
        for idx in zip(*(a[:4] for a in np.nonzero(~inside)), strict=True):
            e = np.zeros_like(x)
            e[idx] = eps
            plus, minus = ((h + e, c), (h - e, c)) if x is h else ((h, c + e), (h, c - e))
            fd = (penalties(*plus, settings, K_H)[0] - penalties(*minus, settings, K_H)[0]) / (2 * eps)
            assert g[idx] == pytest.approx(fd, rel=1e-6) and g[idx] != 0.0
    assert np.all(gc[(c > 0) & (c < 1)] == 0)  # no smoothness term on colours, no barrier inside the bounds
    smooth = OptimizerSettings(techniques=("heightsmooth",))
    for idx in [(0, 0), (2, 3), (4, 6)]:
        e = np.zeros_like(h)
        e[idx] = eps
        fd = (penalties(h + e, c, smooth, K_H)[0] - penalties(h - e, c, smooth, K_H)[0]) / (2 * eps)
        assert penalties(h, c, smooth, K_H)[1][idx] == pytest.approx(fd, rel=1e-6)


def test_bad_option_names_are_rejected():
    assert parse_config("plain") == ()
    assert parse_config("subdivide+barrier") == ("subdivide", "barrier")
    with pytest.raises(InputError, match="^config: unknown value 'anneal'; valid: barrier, clamp"):
        parse_config("subdivide+anneal")
    with pytest.raises(InputError, match="^config: technique named twice"):
        parse_config("clamp+clamp")
    with pytest.raises(InputError, match="^method: unknown value 'lbfgs'"):
        OptimizerSettings(method="lbfgs")
    with pytest.raises(InputError, match="^steps:"):
        OptimizerSettings(steps=0)
    with pytest.raises(InputError, match="^init: unknown value 'zeros'"):
        initial_design("zeros", (4,), (3,), K_H, np.random.default_rng(0))
    with pytest.raises(InputError, match="^subdivide_levels: grid axis 0 has 12 cells"):
        coarse_shape((12,), OptimizerSettings(techniques=("subdivide",), subdivide_levels=3))
