"""The pre-print fidelity check: files, check.json, exit codes, white normalisation."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from vdinv.check_stage import PAIRS, check, settings_for, views_key
from vdinv.cli import main
from vdinv.colorimetry import STAT_KEYS
from vdinv.designs import Design, save
from vdinv.imaging import read_exr
from vdinv.printers import load_printer
from vdinv.scenes import GridSpec, LightingSpec, Scene, ViewSpec
from vdinv.targets import TargetSpec

GREY = (0.4, 0.3, 0.2)

SCENE = """
name = "flat"
[grid]
nx = 6
ny = 4
pitch_mm = 0.5
max_height_mm = 1.0
[check]
tier = "albedo"
spp = 16
[[views]]
azimuth_deg = 0.0
elevation_deg = 90.0
projection = "orthographic"
extent_mm = 1.6
resolution = [16, 16]
target = {{ color = {target} }}
[[views]]
azimuth_deg = 45.0
elevation_deg = 90.0
projection = "perspective"
distance_mm = 20.0
fov_deg = 4.0
resolution = [12, 12]
target = {{ color = {target} }}
"""


@pytest.fixture
def flat(tmp_path):
    path = tmp_path / "flat.npz"
    save(Design(np.zeros((4, 6)), np.broadcast_to(GREY, (4, 6, 3)).copy(), 0.5), path)
    return path


def _scene(tmp_path, target):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.format(target=list(target)))
    return path


def test_a_faithful_design_passes_and_writes_the_contract(tmp_path, flat, capsys):
    out = tmp_path / "check"
    assert main(["check", str(flat), str(_scene(tmp_path, GREY)), "--printer", "ideal", "--out", str(out)]) == 0
    result = json.loads((out / "check.json").read_text())
    assert result["pass"] is True and [v["index"] for v in result["views"]] == [0, 1]
    for v in result["views"]:
        assert v["pass"] is True
        for pair in ("target_vs_render", "target_vs_analytic", "analytic_vs_render"):
            assert set(v[pair]) == set(STAT_KEYS)
            assert v[pair]["max"] < 0.05
        render = read_exr(out / "views" / f"view_{v['index']}_render.exr")
        np.testing.assert_allclose(render, np.broadcast_to(GREY, render.shape), atol=1e-5)
        assert (out / "views" / f"view_{v['index']}_delta_e.exr").is_file()
        with Image.open(out / "views" / f"view_{v['index']}_mask.png") as im:
            assert (np.asarray(im)[..., 0] > 127).sum() == v["object_pixels"] > 0
    assert "PASS" in capsys.readouterr().out
    broken = tmp_path / "broken.toml"  # bad input stops before the folder's check is withdrawn
    broken.write_text(_scene(tmp_path, GREY).read_text().replace(f"{{ color = {list(GREY)} }}",
                                                                   '{ image = "missing.png" }', 1))
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    assert main(["check", str(flat), str(broken), "--printer", "ideal", "--out", str(out)]) == 2
    assert "missing.png" in capsys.readouterr().err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_an_unfaithful_design_fails_with_exit_code_1(tmp_path, flat):
    out = tmp_path / "check"
    assert main(["check", str(flat), str(_scene(tmp_path, (0.1, 0.6, 0.1))), "--printer", "ideal", "--tier", "albedo",
                 "--out", str(out)]) == 1
    result = json.loads((out / "check.json").read_text())
    assert result["pass"] is False and all(v["target_vs_render"]["mean"] > 3 for v in result["views"])
    for pair in ("target_vs_render", "target_vs_analytic", "analytic_vs_render", "gamut_target_vs_render"):
        means = [v[pair]["mean"] for v in result["views"]]  # the summary over views that color.md asks for
        assert result["overall"][pair] == {"mean_delta_e_2000": pytest.approx(np.mean(means)),
                                           "worst_view_mean_delta_e_2000": max(means)}


@pytest.mark.parametrize("args, message", [
    (["missing.npz"], "missing.npz"),
    (["{flat}", "--printer", "nope"], "unknown printer 'nope'"),
    (["{flat}", "--spp", "0"], "--spp: 0 is outside the valid range"),
    (["{flat}", "--max-noise", "-0.5"], "--max-noise: -0.5 is outside the valid range [0, inf)"),
    (["{flat}", "--max-noise", "inf"], "--max-noise: inf is outside the valid range [0, inf)"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, flat, capsys, args, message):
    out = tmp_path / "check"
    args = [a.format(flat=flat) for a in args]
    assert main(["check", args[0], str(_scene(tmp_path, GREY)), *args[1:], "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("lighting", [LightingSpec(), LightingSpec(kind="area", elevation_deg=50.0, ambient=0.0)],
                         ids=["environment", "area"])
def test_white_normalisation_makes_a_white_diffuser_one(tmp_path, lighting):
    """A flat white design under the ideal printer's diffuse surface renders as 1 after dividing by
    the white reference, whatever the light; a grey one as its albedo."""
    view = ViewSpec(azimuth_deg=0.0, elevation_deg=90.0, projection="perspective", distance_mm=20.0, fov_deg=4.0,
                    resolution=(8, 8), target=TargetSpec(color=(1.0, 1.0, 1.0)))
    scene = Scene(name="white", grid=GridSpec(nx=6, ny=6, pitch_mm=0.5, max_height_mm=1.0), views=(view,),
                  lighting=lighting)
    settings = settings_for(scene, tier="surface", spp=256)
    for value in (1.0, 0.5):
        design = Design(np.zeros((6, 6)), np.full((6, 6, 3), value), 0.5)
        out = tmp_path / f"w{value}"
        check(scene, design, load_printer("ideal"), settings, out, progress=False)
        render = read_exr(out / "views" / "view_0_render.exr")
        np.testing.assert_allclose(render.mean(axis=(0, 1)), value, rtol=0.02)


def test_a_check_into_a_folder_another_check_writes_is_refused(tmp_path, flat, capsys):
    from vdinv.io import folder_lock

    out = tmp_path / "out"
    with folder_lock(out, "vdinv check"):  # as a check in another process holds it
        assert main(["check", str(flat), str(_scene(tmp_path, GREY)), "--printer", "ideal", "--out", str(out)]) == 2
    assert f"{out}: another vdinv check is writing into this folder now" in capsys.readouterr().err
    assert not (out / "check.json").exists() and not (out / "views").exists()


def test_checks_of_the_same_views_compare_and_checks_of_others_are_refused(tmp_path, flat):
    """``views_key`` hashes the cameras and targets only: a check of another design or printer has
    the same, a check against another target another, and ``vdinv compare`` refuses that pair."""
    from vdinv.compare import compare
    from vdinv.errors import InputError
    from vdinv.scenes import load_scene

    grey, green = _scene(tmp_path, GREY), tmp_path / "green.toml"
    green.write_text(grey.read_text().replace(str(list(GREY)), "[0.1, 0.6, 0.1]"))
    other = tmp_path / "other.npz"
    save(Design(np.full((4, 6), 0.5), np.full((4, 6, 3), 0.7), 0.5), other)
    runs = {"a": (flat, grey, "ideal"), "b": (other, grey, "polyjet-j850"), "c": (flat, green, "ideal")}
    keys = {}
    for name, (design, scene, printer) in runs.items():
        main(["check", str(design), str(scene), "--printer", printer, "--out", str(tmp_path / name)])
        result = json.loads((tmp_path / name / "check.json").read_text())
        keys[name] = result["views_key"]
        assert result["scene"] == "flat"
    assert keys["a"] == keys["b"] != keys["c"]
    scene = load_scene(grey)
    assert keys["a"] == views_key(scene, scene.targets())
    turned = replace(scene, views=(replace(scene.views[0], azimuth_deg=10.0), scene.views[1]))
    assert views_key(turned, turned.targets()) != keys["a"]
    result = compare(tmp_path / "a", tmp_path / "b", tmp_path / "ab")
    assert (result["a"]["printer"], result["b"]["printer"], result["b"]["tier"]) == ("ideal", "polyjet-j850", "albedo")
    assert "(fidelity check FAIL, albedo tier, 16 spp, polyjet-j850)" in (tmp_path / "ab" / "compare.md").read_text()
    with pytest.raises(InputError, match="other cameras or targets"):
        compare(tmp_path / "a", tmp_path / "c", tmp_path / "ac")
    assert not (tmp_path / "ac").exists()


def test_two_views_of_one_camera_are_both_checked(tmp_path, flat):
    """Mitsuba gives two identical sensors one id; each view still renders from its own sensor,
    in view order (a check of such a scene stopped with an internal error)."""
    scene = _scene(tmp_path, GREY)
    text = scene.read_text()
    first = text[text.index("[[views]]"):text.index("[[views]]", text.index("[[views]]") + 1)]
    scene.write_text(text.replace(first, first + first, 1))
    out = tmp_path / "check"
    assert main(["check", str(flat), str(scene), "--printer", "ideal", "--out", str(out)]) == 0
    result = json.loads((out / "check.json").read_text())
    assert [v["index"] for v in result["views"]] == [0, 1, 2]
    np.testing.assert_array_equal(read_exr(out / "views" / "view_0_render.exr"),
                                  read_exr(out / "views" / "view_1_render.exr"))
    assert read_exr(out / "views" / "view_2_render.exr").shape == (12, 12, 3)


def test_render_noise_compares_alternate_passes_and_falls_with_the_samples(tmp_path):
    """A random design on the ideal printer's surface tier. A render of 40 spp is the mean of its
    even passes (16 + 4 samples) and its odd ones (16 + 4), to 1e-12, and the two differ; a render
    of one pass (1 spp) keeps no halves. A render of 72 spp that goes on from the one of 40 renders
    only its four passes after their common pair and equals the render of 72 from scratch to the
    bit; one of another seed cannot go on from it. The check's ``render_noise`` (the CIEDE2000
    between the halves, per view, summarised in ``overall``) falls with the samples about as
    ``1 / sqrt(spp)``: at most 0.4 times as large at 512 spp as at 32 (measured: 0.22 and 0.25),
    and it is null in a check of one pass."""
    from mitsuba_cases import random_design, scene as case_scene

    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_render import pass_plan, render_view
    from vdinv.mitsuba_scene import object_dict, printed_object

    ideal = load_printer("ideal")
    design, lit = random_design(), case_scene("perspective", "orthographic")
    mi_scene = mitsuba().load_dict(object_dict(printed_object(design, ideal, "surface"), lit, ideal, spp=16))
    assert pass_plan(40) == (16, 16, 4, 4) and pass_plan(16) == (8, 8) and pass_plan(1) == (1,)
    assert pass_plan(35) == (16, 16, 2, 1) and pass_plan(64) == (16,) * 4
    whole = render_view(mi_scene, 0, 40, 3)
    even, odd = whole.halves
    np.testing.assert_allclose(whole.rgb, (even.rgb + odd.rgb) / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(whole.alpha, (even.alpha + odd.alpha) / 2, rtol=0, atol=1e-12)
    assert np.abs(even.rgb - odd.rgb).max() > 1e-3 and render_view(mi_scene, 0, 1, 3).halves is None
    rendered = []
    more = render_view(mi_scene, 0, 72, 3, resume=whole, on_pass=lambda: rendered.append(1))
    fresh = render_view(mi_scene, 0, 72, 3)
    assert len(rendered) == 4 and more.pairs.pairs == fresh.pairs.pairs == 2
    for a, b in ((more, fresh), *zip(more.halves, fresh.halves)):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.alpha, b.alpha)
    with pytest.raises(ValueError, match="seed 3"):
        render_view(mi_scene, 0, 72, 4, resume=whole)
    noise = {}
    for spp in (1, 32, 512):
        result = check(lit, design, ideal, settings_for(lit, tier="surface", spp=spp), tmp_path / str(spp),
                       progress=False)
        noise[spp] = [v["render_noise"] for v in result["views"]]
        if spp == 1:
            assert noise[spp] == [None, None] and "render_noise" not in result["overall"]
            continue
        assert all(set(n) == set(STAT_KEYS) and n["mean"] > 0 for n in noise[spp])
        assert result["overall"]["render_noise"]["mean_delta_e_2000"] == pytest.approx(
            np.mean([n["mean"] for n in noise[spp]]))
    for low, high in zip(noise[32], noise[512]):
        assert high["mean"] <= 0.4 * low["mean"], (low["mean"], high["mean"])


def test_the_cli_shows_the_noise_and_says_when_it_could_fail_a_faithful_print(tmp_path, capsys):
    """Random bars on the ideal printer's surface tier: at 32 spp the noise column reaches the mean
    threshold of 3 in both views (measured: 4.06 and 5.19) and the note says so, suggesting the spp
    that would bring the worst below 1.5 (480, in whole pairs of passes, aiming at 0.9 of it); at 2048 spp it is far below
    (measured: 0.52 and 0.63) and there is no note."""
    rng = np.random.default_rng(0)
    design = tmp_path / "bars.npz"
    save(Design(rng.uniform(0, 1, (4, 6)), rng.uniform(0, 1, (4, 6, 3)), 0.5), design)
    scene = _scene(tmp_path, GREY)
    for spp, noisy in (("32", True), ("2048", False)):
        assert main(["check", str(design), str(scene), "--printer", "ideal", "--tier", "surface", "--spp", spp,
                     "--out", str(tmp_path / spp)]) == 1
        out = capsys.readouterr().out
        result = json.loads((tmp_path / spp / "check.json").read_text())
        means = [v["render_noise"]["mean"] for v in result["views"]]
        for v, mean in zip(out.splitlines()[1:3], means):
            assert v.split()[5] == f"{mean:.2f}"
        assert ("note: In views 0, 1 the render noise reaches the mean threshold (3) at 32 spp" in out) == noisy
        enough = 32 * math.ceil(32 * (max(means) / (0.9 * 1.5)) ** 2 / 32)  # the worst view's noise below 1.5
        assert (f"raise --spp to about {enough} (the noise falls as 1/sqrt(spp)), or bound the noise with "
                "--max-noise." in out) == noisy
        assert all(m >= 3.0 for m in means) if noisy else all(m < 1.0 for m in means)


def test_the_noise_note_names_the_views_whose_verdict_the_noise_could_decide():
    """At a mean threshold of 3 and 64 spp: a view whose noise reaches 3, and a failing view whose
    mean exceeds 3 by at most half its noise, get the note; a view that fails by more, and one that
    passes, do not. The suggested spp is the most that one of them needs: noise 3.5 to 1.5 (448)
    or noise 1.2 to twice the excess of 0.4 (192), in whole pairs of passes."""
    from vdinv.check_stage import noise_note

    def view(index, mean, noise):
        return {"index": index, "target_vs_render": {"mean": mean}, "render_noise": {"mean": noise}}

    def result(*views):
        return {"thresholds": {"max_mean_delta_e": 3.0}, "spp": 64, "views": list(views)}

    close, far, passing, noisy = view(0, 3.4, 1.2), view(1, 3.4, 0.6), view(2, 2.0, 1.0), view(3, 10.0, 3.5)
    assert noise_note(result(far, passing), "--spp", "--max-noise") is None
    both = noise_note(result(close, far, passing, noisy), "--spp", "--max-noise")
    assert both == ("In view 3 the render noise reaches the mean threshold (3) at 64 spp: the render's own noise, "
                    "about half of it, takes at least half of what a view may score, so a faithful print could fail "
                    "on noise alone; in view 0 the mean exceeds the threshold (3) by at most half the render noise, "
                    "about the render's own noise, so the print may be faithful; raise --spp to about 448 (the "
                    "noise falls as 1/sqrt(spp)), or bound the noise with --max-noise.")
    assert noise_note(result(close, far), "--spp", "--max-noise").startswith(
        "In view 0 the mean exceeds the threshold (3) by at most half the render noise")
    assert "raise --spp to about 192 " in noise_note(result(close, far), "--spp", "--max-noise")


def test_enough_spp_follows_the_noise_in_whole_pairs_of_passes_within_the_limit():
    """``spp (noise / (0.9 target))^2`` in whole pairs of passes of 16 (multiples of 32), at least
    1.5 times ``spp`` (twice for an unmeasured noise), at most MAX_CHECK_SPP."""
    from vdinv.check_stage import enough_spp
    from vdinv.scenes import MAX_CHECK_SPP

    assert enough_spp(64, 6.41, 1.5) == 1472  # 64 (6.41 / 1.35)^2 = 1442.9: 46 pairs
    assert enough_spp(64, 1.6, 1.5) == 96  # 64 (1.6 / 1.35)^2 = 89.9, below 1.5 x 64
    assert enough_spp(1, None, 1.5) == 32 and enough_spp(20, None, 1.5) == 64  # twice, in whole pairs
    assert enough_spp(4096, 50.0, 0.1) == MAX_CHECK_SPP


def test_max_noise_renders_each_view_again_until_its_noise_is_below_it(tmp_path, capsys):
    """Random bars on the ideal printer's surface tier, checked from 16 spp with ``max_noise =
    1.5``: every view ends with a noise of at most 1.5 at more samples (its ``spp``, whole pairs of
    passes), the summary line names them, and each view's record is what a check at its spp gives
    (the further renders go on from the first ones). Without ``max_noise`` the same check keeps 16
    spp, whose noise is above 1.5. From 1 spp (one pass: no noise measured) the views end within
    1.5 too."""
    rng = np.random.default_rng(0)
    design = tmp_path / "bars.npz"
    save(Design(rng.uniform(0, 1, (4, 6)), rng.uniform(0, 1, (4, 6, 3)), 0.5), design)
    scene = _scene(tmp_path, GREY)
    base = ["check", str(design), str(scene), "--printer", "ideal", "--tier", "surface"]
    assert main([*base, "--max-noise", "1.5", "--out", str(tmp_path / "noise")]) == 1
    out = capsys.readouterr().out
    result = json.loads((tmp_path / "noise" / "check.json").read_text())
    assert result["spp"] == 16 and result["max_noise"] == 1.5
    for v in result["views"]:
        assert v["spp"] > 16 and v["spp"] % 32 == 0 and v["render_noise"]["mean"] <= 1.5, v
    spp = sorted(v["spp"] for v in result["views"])
    assert (f"{spp[0]}-{spp[-1]} spp" if spp[0] != spp[-1] else f"{spp[0]} spp") in out
    assert "until it is at most 1.5" in out
    for v in result["views"]:  # the same record as a plain check at the view's spp
        assert main([*base, "--spp", str(v["spp"]), "--out", str(tmp_path / str(v["spp"]))]) == 1
        same = json.loads((tmp_path / str(v["spp"]) / "check.json").read_text())["views"][v["index"]]
        assert {k: same[k] for k in (*PAIRS, "render_noise", "white_level", "spp")} == \
            {k: v[k] for k in (*PAIRS, "render_noise", "white_level", "spp")}
    assert main([*base, "--out", str(tmp_path / "plain")]) == 1
    plain = json.loads((tmp_path / "plain" / "check.json").read_text())
    assert plain["max_noise"] == 0.0 and all(v["spp"] == 16 and v["render_noise"]["mean"] > 1.5
                                             for v in plain["views"])
    assert main([*base, "--spp", "1", "--max-noise", "1.5", "--out", str(tmp_path / "one")]) == 1
    one = json.loads((tmp_path / "one" / "check.json").read_text())
    assert all(v["spp"] % 32 == 0 and v["render_noise"]["mean"] <= 1.5 for v in one["views"])
