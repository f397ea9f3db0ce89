"""Issue 3's quality goal on the shipped fine Figure 1 scene (slow: its whole design run)."""

from dataclasses import replace
from pathlib import Path

import pytest

from vdinv.design_stage import design
from vdinv.predict_stage import predict
from vdinv.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
GOAL = 2.0  # mean CIEDE2000 per view, per-face colours
CONVERGED_SAMPLES = 32  # sub-columns per pixel of the rescoring: what the pixels show


@pytest.mark.slow
def test_figure1_on_fine_bars_is_within_2_in_every_view_also_when_densely_sampled(tmp_path):
    """``scenes/figure1-rgb-fine.toml`` designed as shipped (600 steps, about 90 s on 2 cores)
    scores at most 2 per view at its own two sub-columns per pixel and at 32 (measured: 1.89 /
    1.92 / 1.40 and 1.75 / 1.95 / 1.33)."""
    scene = load_scene(ROOT / "scenes" / "figure1-rgb-fine.toml")
    result, metrics = design(scene, tmp_path / "design", progress=False)
    dense = replace(scene, render=replace(scene.render, lateral_samples=CONVERGED_SAMPLES))
    rescored = predict(dense, result, tmp_path / "dense")
    for m in (metrics, rescored):
        means = [v["delta_e_2000"]["mean"] for v in m["views"]]
        assert max(means) <= GOAL, means
