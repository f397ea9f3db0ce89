"""Scene files: every shipped scene loads, and bad scenes name the key."""

from pathlib import Path

import numpy as np
import pytest

from vdinv.errors import InputError
from vdinv.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p for p in (ROOT / "scenes").glob("*.toml") if p.name != "ablation-2d.toml")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenes_load_with_their_targets(path):
    scene = load_scene(path)
    targets = scene.targets()
    assert len(targets) == len(scene.views) >= 2
    for view, target in zip(scene.views, targets):
        assert target.shape == (view.resolution[1], view.resolution[0], 3)
        assert target.min() >= 0 and target.max() <= 1


def test_required_scenes_are_shipped():
    names = {p.stem for p in SHIPPED}
    assert {"figure1-rgb", "figure6-white-black", "two-images"} <= names
    assert sum(n.startswith("ablation-") for n in names) == 5


def test_the_default_scene_is_the_shipped_figure1():
    assert (ROOT / "vdinv" / "data" / "figure1-rgb.toml").read_text() == (ROOT / "scenes" / "figure1-rgb.toml").read_text()


BASE = """name = "t"
[grid]
nx = 4
ny = 4
pitch_mm = 0.5
max_height_mm = 2.0
[[views]]
extent_mm = 4.0
target = { color = [0.0, 1.0, 0.0] }
"""

@pytest.mark.parametrize("edit, message", [
    (("[grid]", "[grid]\ncolour = 1"), "grid.colour: unknown key; valid keys: colors, max_height_mm, nx, ny, pitch_mm"),
    (("nx = 4", "nx = 0"), r"grid.nx: 0 is outside the valid range \[1, 4096\]"),
    (("extent_mm = 4.0", "extent_mm = 4.0\nelevation_deg = 95"), r"views\[0\].elevation_deg: 95 is outside"),
    (("color = [0.0, 1.0, 0.0]", "colr = [0.0, 1.0, 0.0]"), r"views\[0\].target.colr: unknown key"),
    (("extent_mm = 4.0", "extent_mm = 4.0\nweight = 0"), r"views\[0\].weight: 0 is outside the valid range"),
    (("color = [0.0, 1.0, 0.0]", 'image = "missing.png"'), r"views\[0\].target.image: file not found"),
    (("extent_mm = 4.0", "projection = 'perspective'"), r"views\[0\].distance_mm: a perspective view needs"),
    (("extent_mm = 4.0", "extent_mm = 4.0\nfov_deg = 500"), r"views\[0\].fov_deg: 500 is outside the valid range"),
    (("extent_mm = 4.0", "extent_mm = 4.0\ndistance_mm = 50"),
     r"views\[0\].distance_mm: applies only to perspective views; this one is orthographic \(remove the key, or set "
     r"projection = \"perspective\"\)"),
    (("extent_mm = 4.0", "projection = 'perspective'\ndistance_mm = 50\nfov_deg = 20\nextent_mm = 4.0"),
     r"views\[0\].extent_mm: applies only to orthographic views; this one is perspective"),
    (("color = [0.0, 1.0, 0.0]", 'color = [0.0, 1.0, 0.0], seed = 2'),
     r"views\[0\].target.seed: applies only to the random pattern, not to a color target"),
    (("name = \"t\"", "name = \"t\"\nbase_dirs = 1"), r"base_dirs: unknown key; valid keys: check, description, "
                                                     r"design, finetune, grid, lighting, name, render, views$"),
    (("name = \"t\"", "name = \"t\"\nsource = \"elsewhere.toml\""),
     "source: is set from the scene file and its folder; leave it out"),
    (("name = \"t\"", "name = \"t\"\nbase_dir = \"/\""), "base_dir: is set from the scene file and its folder"),
    (("name = \"t\"", "name = \"t\"\n[design]\nconfig = \"clamp+warp\""), "design.config: unknown value 'warp'"),
    (("name = \"t\"", "name = \"t\"\n[design]\ninit = \"ridges\""), "design.init: 'ridges' starts at full resolution"),
    (("name = \"t\"", "name = \"t\"\n[design]\nconfig = \"clamp\"\ninit = \"ridges\"\nridge_along = \"z\""),
     "design.ridge_along: unknown value 'z'"),
    (("name = \"t\"", "name = \"t\"\n[design]\nconfig = \"clamp\"\ninit = \"ridges\"\nridge_period = 4\nridge_width = 4"),
     r"design.ridge_width: 4 is outside the valid range \[1, 3\]"),
    (("name = \"t\"", "name = \"t\"\n[design]\nconfig = \"clamp\"\ninit = \"ridges\"\nridge_along = \"view\"\nridge_view = 1"),
     r"design.ridge_view: 1 is outside the valid range \[0, 0\]"),
    (("name = \"t\"", "name = \"t\"\n[design]\nconfig = \"clamp\"\ninit = \"ridges\"\nridge_azimuth_deg = 180"),
     r"design.ridge_azimuth_deg: 180 is outside the valid range \[0, 180\)"),
])
def test_bad_scenes_name_the_key(tmp_path, edit, message):
    path = tmp_path / "scene.toml"
    path.write_text(BASE.replace(*edit))
    with pytest.raises(InputError, match=message):
        load_scene(path).targets()


@pytest.mark.parametrize("view, message", [
    ("extent_mm = 4.0\nelevation_deg = 90.0", "a view from straight above"),
    ("projection = 'perspective'\ndistance_mm = 1.0\nfov_deg = 30.0\nelevation_deg = 80.0",
     "the view's eye is above the grid's band"),
])
def test_ridges_refuse_a_view_whose_rays_they_cannot_follow(tmp_path, view, message):
    path = tmp_path / "scene.toml"
    path.write_text(BASE.replace("extent_mm = 4.0", view)
                    + '[design]\nconfig = "clamp"\ninit = "ridges"\nridge_along = "view"\nridge_view = 0\n')
    with pytest.raises(InputError, match=f"design.ridge_view: {message}"):
        load_scene(path)


def test_not_toml(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text("name = ")
    with pytest.raises(InputError, match="not valid TOML"):
        load_scene(path)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenes_design(path, tmp_path):
    """A few steps of every shipped scene's own design run (one per resolution level)."""
    from vdinv.design_stage import design

    scene = load_scene(path)
    result, metrics = design(scene, tmp_path, steps=scene.design.settings().subdivide_levels + 1, progress=False)
    assert result.heights.shape == (scene.grid.ny, scene.grid.nx)
    assert len(metrics["views"]) == len(scene.views)


def test_view_weights_reach_the_design_problem(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(BASE.replace("extent_mm = 4.0", "extent_mm = 4.0\nweight = 2.5"))
    assert load_scene(path).problem().view_weights == (2.5,)


@pytest.mark.parametrize("keys", ['ridge_along = "view"\nridge_view = 0', 'ridge_along = "azimuth"\nridge_azimuth_deg = 45.0'])
def test_the_design_run_starts_from_ridges_along_the_named_lines(tmp_path, monkeypatch, keys):
    """``ridge_along = "view"`` and ``"azimuth"`` reach the design run: its start is the fan of that
    view's rays, or the diagonal staircases."""
    import vdinv.design_stage as stage
    from vdinv.optimize import ridges

    path = tmp_path / "scene.toml"
    path.write_text(BASE.replace("nx = 4\nny = 4", "nx = 24\nny = 24").replace(
        "extent_mm = 4.0", "azimuth_deg = 90.0\nprojection = 'perspective'\ndistance_mm = 30.0\nfov_deg = 30.0")
        + f'[design]\nconfig = "clamp"\ninit = "ridges"\nridge_period = 6\n{keys}\n')
    scene = load_scene(path)
    starts = []
    real = stage.initial_design
    monkeypatch.setattr(stage, "initial_design", lambda *a, **k: starts.append(real(*a, **k)) or starts[-1])
    stage.design(scene, tmp_path / "out", steps=1, progress=False)
    lines = ridges((24, 24), 2.0, 6, scene.design.ridge_along, lines=scene.ridge_lines(), pitch_mm=0.5)
    assert not np.array_equal(lines, ridges((24, 24), 2.0, 6, "y"))  # not straight ridges
    np.testing.assert_array_equal(starts[0][0], lines)
