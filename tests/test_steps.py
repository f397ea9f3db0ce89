"""The fast step compositing against the naive dense evaluation and finite differences."""

import numpy as np
import pytest

from vdinv.errors import InputError
from vdinv.steps import Rays, Step, composite, composite_dense, composite_grad

STEPS = [Step(name="hard"), Step(name="logistic", tau_mm=0.07), Step(name="box")]


def random_signal(rng, k=40, channels=3):
    breaks = np.sort(rng.uniform(-1.0, 11.0, k))
    breaks[5:9] = breaks[5]  # repeated breakpoints (hidden strips) are the common case
    return breaks, rng.uniform(0.0, 1.0, (k + 1, channels))


@pytest.mark.parametrize("step", STEPS, ids=lambda s: s.name)
def test_fast_path_matches_dense_reference(step):
    """Exact to rounding, except that the logistic fast path drops tails beyond 16 temperatures:
    at most sigmoid(-16) = 1.1e-7 per breakpoint and unit jump, and its derivative 1.1e-7 / tau."""
    tail = 1.2e-7 if step.name == "logistic" else 0.0
    rng = np.random.default_rng(3)
    rays = Rays(np.sort(rng.uniform(0.0, 10.0, 301)))  # uneven pixels
    for _ in range(5):
        breaks, levels = random_signal(rng)
        values, support = composite(breaks, levels, rays, step)
        g = rng.normal(size=values.shape)
        grad_b, grad_l = composite_grad(breaks, levels, support, g)
        ref_values, ref_b, ref_l = composite_dense(breaks, levels, rays, step, g)
        jumps = np.abs(np.diff(levels, axis=0)).sum(0)
        np.testing.assert_allclose(values, ref_values, atol=1e-12 + tail * jumps.max())
        np.testing.assert_allclose(grad_l, ref_l, atol=1e-10 + 2 * tail * np.abs(g).sum())
        np.testing.assert_allclose(grad_b, ref_b, atol=1e-8 + tail / step.tau_mm * np.abs(g).sum(0).max() * 2)


@pytest.mark.parametrize("step", STEPS[1:], ids=lambda s: s.name)
def test_gradient_matches_finite_differences(step):
    """Central differences, h = 1e-7 mm; tolerance 1e-6 relative to the largest gradient."""
    rng = np.random.default_rng(4)
    rays = Rays.uniform(0.0, 10.0, 200)
    breaks, levels = random_signal(rng, k=15)
    breaks = np.sort(rng.uniform(0.0, 10.0, 15))  # distinct, so a finite difference keeps the order
    target = rng.uniform(size=(200, 3))

    def loss(b, lv):
        return float(np.sum((composite(b, lv, rays, step)[0] - target) ** 2))

    values, support = composite(breaks, levels, rays, step)
    grad_b, grad_l = composite_grad(breaks, levels, support, 2 * (values - target))
    eps = 1e-7
    fd_b = np.array([(loss(breaks + eps * e, levels) - loss(breaks - eps * e, levels)) / (2 * eps) for e in np.eye(15)])
    scale = np.abs(fd_b).max()
    np.testing.assert_allclose(grad_b, fd_b, atol=1e-6 * scale)
    e = np.zeros_like(levels)
    e[4, 1] = 1
    fd_l = (loss(breaks, levels + eps * e) - loss(breaks, levels - eps * e)) / (2 * eps)
    assert grad_l[4, 1] == pytest.approx(fd_l, rel=1e-6)


def test_box_is_the_pixel_average_of_hard_rays():
    rng = np.random.default_rng(5)
    breaks, levels = random_signal(rng)
    coarse = Rays.uniform(0.0, 10.0, 50)
    fine = Rays.uniform(0.0, 10.0, 50 * 4000)
    box = composite(breaks, levels, coarse, Step(name="box"))[0]
    hard = composite(breaks, levels, fine, Step(name="hard"))[0].reshape(50, 4000, 3).mean(1)
    np.testing.assert_allclose(box, hard, atol=1e-3)


def test_bad_step_and_rays_are_rejected():
    with pytest.raises(InputError, match="name: unknown value 'smoothstep'; valid: hard, logistic, box"):
        Step(name="smoothstep")
    with pytest.raises(InputError, match="tau_mm"):
        Step(name="logistic", tau_mm=0.0)
    with pytest.raises(InputError, match="rays.edges"):
        Rays(np.array([0.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="rays.edges"):
        Rays(np.array([0.0, np.nan]))
