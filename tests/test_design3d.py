"""The optimiser on the 3D heightfield model."""

import numpy as np

from vdinv.cameras import View
from vdinv.design3d import HeightfieldProblem
from vdinv.heightfield import Canvas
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
