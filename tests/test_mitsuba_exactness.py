"""The fast model and the physical renderer describe the same object (albedo tier).

- Centred sampler (one ray through each pixel centre) against the analytic ``hard`` step: equal on
  at least 99.9% of pixels to 1e-4 (exact ties on edges aside).
- Many random samples per pixel (4096, box filter) against the analytic ``box`` step with 64
  lateral sub-columns: mean absolute error at most 2e-3. The remaining error is Monte Carlo noise
  on edge pixels (about 1e-3 at 4096 spp) and the first-order box of perspective rows.
On failure the difference image is written to the test's temporary folder.
"""

import numpy as np
import pytest

from mitsuba_cases import VIEWS, random_design, scene
from vdinv.check_stage import printed_canvas
from vdinv.heightfield import render_view as analytic
from vdinv.imaging import write_exr
from vdinv.mitsuba_env import mitsuba
from vdinv.mitsuba_render import render_view
from vdinv.mitsuba_scene import scene_dict
from vdinv.printability import printed_heights
from vdinv.printers import load_printer
from vdinv.steps import Step

HARD_SHARE, HARD_TOL = 0.999, 1e-4
BOX_SPP, BOX_LATERAL, BOX_MAE = 4096, 64, 2e-3


def _compare(mi_scene, names, design, step, spp, lateral, tmp_path):
    ideal = load_printer("ideal")
    canvas = printed_canvas(scene(*names), ideal)  # the object the Mitsuba scene holds: its plate and heights
    heights = printed_heights(design.heights, ideal)
    out = []
    for i, name in enumerate(names):
        got = render_view(mi_scene, i, spp, 0).rgb
        want = analytic(heights, design.face_colors, VIEWS[name].camera(), canvas, Step(name=step),
                        lateral_samples=lateral)
        diff = np.abs(got - want)
        out.append(diff)
        write_exr(tmp_path / f"{name}_{step}_difference.exr", diff.astype(np.float32))
    return out


@pytest.fixture(scope="module")
def mi():
    return mitsuba()


@pytest.mark.parametrize("seed", [1, 2])
def test_centred_samples_equal_the_hard_step(mi, seed, tmp_path):
    names = list(VIEWS)
    design = random_design(seed=seed)
    mi_scene = mi.load_dict(scene_dict(design, scene(*names), load_printer("ideal"), "albedo", spp=1, centred=True))
    for name, diff in zip(names, _compare(mi_scene, names, design, "hard", 1, 1, tmp_path)):
        share = np.mean(diff.max(axis=-1) <= HARD_TOL)
        assert share >= HARD_SHARE, f"{name}: {share:.4f} of pixels agree; difference images in {tmp_path}"


def test_many_samples_converge_to_the_box_step(mi, tmp_path):
    names = ["orthographic", "perspective"]
    design = random_design(seed=3)
    mi_scene = mi.load_dict(scene_dict(design, scene(*names), load_printer("ideal"), "albedo", spp=BOX_SPP))
    for name, diff in zip(names, _compare(mi_scene, names, design, "box", BOX_SPP, BOX_LATERAL, tmp_path)):
        assert diff.mean() <= BOX_MAE, f"{name}: mean absolute error {diff.mean():.2e}; difference images in {tmp_path}"
