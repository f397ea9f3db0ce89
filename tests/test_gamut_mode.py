"""Gamut mode: colours as convex mixes (softmax of logits) of a printer palette, printable by construction."""

import json
from importlib.resources import files

import numpy as np
import pytest
from test_design_cli import write_scene
from test_optimize import hidden_truth_problem

from vdinv.cli import main
from vdinv.colour_params import PaletteMix, logits_grad, mix_weights, to_colors
from vdinv.design2d import StripProblem
from vdinv.design_stage import run_key
from vdinv.designs import load
from vdinv.gamut import nearest_printable
from vdinv.optimize import OptimizerSettings, coarse_shape, initial_design, optimize
from vdinv.printers import load_printer
from vdinv.scenes import load_scene
from vdinv.steps import Step
from vdinv.strips import render

PRINTER = "fdm-4color"  # a small gamut (white, black, red, blue): the printable constraint bites
PRIMARIES = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])  # five inks
K_H = 3.0


def test_logits_gradient_matches_central_differences():
    """Tolerance: central differences with step 1e-6 on a smooth loss of size ~10 (round-off about
    1e-16 * 10 / 1e-6 = 1e-9, truncation about 1e-11) agree to 1e-8 absolute, 1e-6 relative."""
    rng = np.random.default_rng(0)
    logits = rng.normal(0.0, 2.0, (3, 4, len(PRIMARIES)))
    target = rng.uniform(0.0, 1.0, (3, 4, 3))

    def loss(z):
        return float(np.sum(np.sin(3.0 * (to_colors(z, PRIMARIES) - target))))

    grad = logits_grad(logits, PRIMARIES, 3.0 * np.cos(3.0 * (to_colors(logits, PRIMARIES) - target)))
    eps, fd = 1e-6, np.empty_like(logits)
    for idx in np.ndindex(logits.shape):
        e = np.zeros_like(logits)
        e[idx] = eps
        fd[idx] = (loss(logits + e) - loss(logits - e)) / (2 * eps)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)


def test_weights_are_a_stable_softmax():
    np.testing.assert_allclose(mix_weights(np.zeros((2, 5))), 0.2)
    np.testing.assert_allclose(to_colors(np.zeros(5), PRIMARIES), PRIMARIES.mean(axis=0))
    np.testing.assert_allclose(mix_weights(np.array([1000.0, 0.0, -1000.0])), [1.0, 0.0, 0.0])
    model = PaletteMix(PRIMARIES)
    h, z = initial_design("uniform", (4, 4), (5, 3), K_H, np.random.default_rng(0), model)
    assert h.shape == (4, 4) and z.shape == (4, 4, 5, len(PRIMARIES)) and np.all(z == 0)
    _, z = initial_design("random", (4, 4), (3,), K_H, np.random.default_rng(0), model)
    assert z.shape == (4, 4, len(PRIMARIES)) and np.all(np.isfinite(z))


def palette_truth_problem():
    """Strip targets rendered from a hidden design whose colours are palette mixes: a loss of 0 is
    reachable in gamut mode."""
    base, heights, _ = hidden_truth_problem()
    colors = to_colors(np.random.default_rng(3).normal(0.0, 2.0, (16, len(PRIMARIES))), PRIMARIES)
    images, _ = render(heights, colors, base.scene, Step(name="box"))
    return StripProblem(base.scene, tuple(images))


def test_gamut_mode_lowers_the_loss_and_is_deterministic():
    model = PaletteMix(PRIMARIES)
    problem = palette_truth_problem()
    settings = OptimizerSettings(techniques=("subdivide", "clamp", "perturb", "barrier"), steps=120,
                                 subdivide_levels=1, perturb_every=10, lr_color=0.1)
    h0, z0 = initial_design("random", coarse_shape((16,), settings), (3,), K_H, np.random.default_rng(5), model)
    a = optimize(problem, h0, z0, settings, rng=np.random.default_rng(9), color_model=model)
    b = optimize(problem, h0, z0, settings, rng=np.random.default_rng(9), color_model=model)
    for x, y in ((a.heights, b.heights), (a.color_vars, b.color_vars), (a.colors, b.colors),
                 (a.loss_history, b.loss_history)):
        np.testing.assert_array_equal(x, y)
    assert a.accepted_perturbations > 0
    assert a.color_vars.shape == (16, len(PRIMARIES))
    np.testing.assert_array_equal(a.colors, to_colors(a.color_vars, PRIMARIES))
    assert a.loss_history[-1] < a.loss_history[0] / 20


@pytest.mark.parametrize("colors", ["bar", "faces"])
def test_every_designed_colour_is_printable(colors, tmp_path):
    scene_file = write_scene(tmp_path / "tiny.toml", colors, PRINTER)
    out = tmp_path / "out"
    assert main(["design", str(scene_file), "--out", str(out)]) == 0
    design = load(out / "design.npz")
    palette = load_printer(PRINTER).primaries
    for c in (design.colors, design.render_colors):
        np.testing.assert_allclose(nearest_printable(c, palette), c, rtol=0, atol=1e-6)
    with np.load(out / "palette_weights.npz") as saved:
        weights, names, primaries = saved["weights"], saved["palette"], saved["primaries"]
    assert weights.shape == design.render_colors.shape[:-1] + (len(palette),)
    assert list(names) == list(load_printer(PRINTER).palette) and np.array_equal(primaries, palette)
    assert weights.min() >= 0 and np.allclose(weights.sum(axis=-1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(weights @ primaries, design.render_colors, rtol=0, atol=1e-12)
    loss = json.loads((out / "history.json").read_text())["loss"]
    assert loss[-1] < loss[0]

    # the same folder designed again in RGB: the weights, no longer this design's, go
    assert main(["design", str(write_scene(tmp_path / "rgb.toml", colors)), "--out", str(out), "--steps", "2"]) == 0
    assert not (out / "palette_weights.npz").exists()


def test_the_run_key_holds_the_profile(tmp_path, monkeypatch):
    """... of a profile named relative to the scene file's folder, wherever the command runs."""
    (tmp_path / "profiles").mkdir()
    profile = tmp_path / "profiles" / "printer.toml"
    text = files("vdinv").joinpath("printers", f"{PRINTER}.toml").read_text().replace(f'name = "{PRINTER}"',
                                                                                       'name = "mine"')
    profile.write_text(text)
    scene_file = write_scene(tmp_path / "tiny.toml", "bar", "profiles/printer.toml")
    monkeypatch.chdir(tmp_path / "profiles")
    scene = load_scene(scene_file)
    assert scene.design.printer == str(profile.resolve()) and scene.design.printer_profile().name == "mine"
    key = run_key(scene, scene.design.settings())
    assert key != run_key(load_scene(write_scene(tmp_path / "rgb.toml", "bar")), scene.design.settings())
    profile.write_text(text.replace("white = [1.0, 1.0, 1.0]", "white = [0.9, 0.9, 0.9]"))
    assert run_key(scene, scene.design.settings()) != key


@pytest.mark.parametrize("printer, message", [
    ("nope", "design.printer: expected a shipped printer (fdm-4color, ideal, polyjet-j850) or the path "
             "of a profile .toml, got 'nope'"),
    ("printers/mine.toml", "design.printer: {tmp}/printers/mine.toml: file not found"),  # beside the scene file
    ("/nowhere/mine.toml", "design.printer: /nowhere/mine.toml: file not found"),
])
def test_an_unknown_printer_is_refused(printer, message, tmp_path, capsys):
    scene_file = write_scene(tmp_path / "tiny.toml", "bar", printer)
    assert main(["design", str(scene_file), "--out", str(tmp_path / "out")]) == 2
    assert message.format(tmp=tmp_path.resolve()) in capsys.readouterr().err
