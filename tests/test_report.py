"""The run report (index.html, report.md, metrics.json) and the two-run comparison, on synthetic run
folders: tiny images and JSON in the layout of vdinv.run_stage, no Mitsuba."""

import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vdinv.check_stage import PAIRS
from vdinv.colorimetry import STAT_KEYS
from vdinv.compare import compare
from vdinv.errors import InputError
from vdinv.imaging import write_exr, write_png, write_view
from vdinv.io import write_json
from vdinv.plots import delta_e_scale
from vdinv.report import heat_map_scale, load_run, write_report
from vdinv.run_stage import GALLERY_AZIMUTHS

KEY = "0123456789abcdef"
PRINTER = "polyjet-j850"
PIXELS = 8
ALL_STAGES = ("design", "export", "printability", "check", "finetune", "gallery")


def _stats(mean: float) -> dict:
    return dict(zip(STAT_KEYS, (mean, mean, 2 * mean, 3 * mean, 0.1)))


def _image(rng) -> np.ndarray:
    """A random linear-RGB image (PIXELS, PIXELS, 3) in [0, 1]."""
    return rng.uniform(0.0, 1.0, (PIXELS, PIXELS, 3))


def _check(folder: Path, views: int, mean: float, rng) -> None:
    """A check folder (check.json and views/) whose target-vs-render means are ``mean + i``."""
    records = []
    for i in range(views):
        for name in ("render", "analytic", "target_gamut"):
            write_view(folder / "views" / f"view_{i}_{name}", _image(rng))
        for name in ("delta_e", "delta_e_analytic"):
            write_exr(folder / "views" / f"view_{i}_{name}.exr", rng.uniform(0, 2 * (mean + i), (PIXELS, PIXELS)))
        mask = np.zeros((PIXELS, PIXELS, 3))
        mask[:, : PIXELS // 2] = 1.0  # the object: the left half
        write_png(folder / "views" / f"view_{i}_mask.png", mask)
        record = {"index": i, "pass": mean + i <= 3.0, "seconds": 0.1}
        record.update({p: _stats(mean + i) for p in PAIRS})
        records.append(record)
    write_json(folder / "check.json", {"views": records, "pass": all(r["pass"] for r in records), "tier": "surface",
                                       "spp": 16, "seed": 0, "printer": PRINTER, "variant": "llvm_ad_rgb",
                                       "thresholds": {"max_mean_delta_e": 3.0, "max_p95_delta_e": 6.0}, "seconds": 1.0})


def make_run(root: Path, *, views: int = 2, stages=ALL_STAGES, printable: bool = True, before: float = 2.5,
             after: float = 1.0, seed: int = 0) -> Path:
    """A run folder with the given finished stages; target-vs-render means ``before + i`` (check/)
    and ``after + i`` (finetune/after/) for view i."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True)
    view_specs = [{"azimuth_deg": 30.0 * i, "elevation_deg": 45.0, "projection": "orthographic"} for i in range(views)]
    write_json(root / "config.json", {
        "key": KEY, "command": f"vdinv run tiny.toml --printer {PRINTER} --out {root}",
        "scene_file": str(root / "tiny.toml"),
        "scene": {"name": "tiny", "description": "a synthetic run", "base_dir": str(root), "views": view_specs},
        "printer": {"name": PRINTER},
        "versions": {"vdinv": "0.1.0", "mitsuba": "3.9.1", "drjit": "1.5.0", "variant": "llvm_ad_rgb",
                     "llvm": {"path": "/usr/lib/libLLVM.so", "version": "19.1.7", "source": "test"}},
        "seeds": {"design": 0, "check": 0, "finetune": 0}})
    (root / "tiny.toml").write_text('name = "tiny"\n')
    log = []
    for stage in stages:
        folder = root / stage
        if stage == "design":
            for i in range(views):
                write_view(folder / "views" / f"view_{i}_target", _image(rng))
                write_view(folder / "views" / f"view_{i}_predicted", _image(rng))
            write_json(folder / "metrics.json", {"views": [{"index": i, "mse": 0.01, "delta_e_2000": _stats(0.5 + i)}
                                                           for i in range(views)], "overall": {}})
            write_json(folder / "history.json", {"loss": list(np.geomspace(1.0, 1e-3, 50)), "loss_name": "de2000",
                                                 "accepted_perturbations": 0})
        elif stage == "printability":
            write_json(folder / "printability.json", {"printer": PRINTER, "printable": printable, "findings": [
                {"check": "height", "message": "tallest bar 2.000 mm, printer maximum 1 mm", "fatal": not printable},
                {"check": "gamut", "message": "CIEDE2000 to the nearest printable colour: mean 1.20, max 4.00, "
                                              "5% above 3", "fatal": False}]})
        elif stage == "check":
            _check(folder, views, before, rng)
        elif stage == "finetune":
            _check(folder / "after", views, after, rng)
            write_json(folder / "finetune.json", {"views": [], "seconds": 12.5, "iterations": 20, "loss": "mse",
                                                  "spp": 4})
            write_json(folder / "history.json", {"loss": [1.0, 0.5], "seconds": [0.1, 0.2], "logged": [0, 1],
                                                 "delta_e": [[3.0] * views, [2.0] * views], "loss_name": "mse"})
            write_png(folder / "convergence.png", _image(rng))
        elif stage == "gallery":
            for k, azimuth in enumerate(GALLERY_AZIMUTHS):
                write_view(folder / f"oblique_{k}", _image(rng), {"azimuth_deg": azimuth})
        write_json(folder / "stage.json", {"stage": stage, "key": KEY, "seconds": 1.5})
        log.append(f"2025-01-01 00:00:00  {stage}: done in 1.5 s")
    if not printable:
        log += [f"2025-01-01 00:00:01  {s}: skipped (the design is unprintable on {PRINTER})"
                for s in ("check", "finetune", "gallery")]
    (root / "run.log").write_text("\n".join(log) + "\n")
    return root


class _Sources(HTMLParser):
    """Every src and href of a page."""

    def __init__(self):
        super().__init__()
        self.images, self.links = [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs)
        for name in ("src", "href"):
            if name in attrs:
                self.links.append(attrs[name])


def _sources(run: Path) -> _Sources:
    parser = _Sources()
    parser.feed((run / "index.html").read_text())
    return parser


def test_a_complete_run_gets_the_three_files_and_every_image_resolves(tmp_path):
    run = make_run(tmp_path / "run")
    write_report(run)
    for name in ("index.html", "report.md", "metrics.json"):
        assert (run / name).is_file()
    page = _sources(run)
    srcs = {im["src"] for im in page.images}
    assert all(im["alt"] for im in page.images)
    assert {"design/views/view_1_target.png", "design/views/view_1_predicted.png", "check/views/view_1_render.png",
            "finetune/after/views/view_1_render.png", "figures/view_1_delta_e.png", "figures/design_loss.png",
            "finetune/convergence.png", "gallery/oblique_2.png"} <= srcs
    for src in page.links:
        assert not src.startswith(("/", "http:", "https:", "file:", "//")), src
        assert (run / src).is_file(), src
    html = (run / "index.html").read_text()
    assert 'class="missing"' not in html and "Missing:" not in html
    assert "azimuth 120°" in html  # the gallery captions: run_stage.GALLERY_AZIMUTHS
    md = (run / "report.md").read_text()
    for src in srcs:
        assert f"]({src})" in md
    with Image.open(run / "figures" / "view_0_delta_e.png") as im:
        assert im.width > 400  # four heat maps and a colour bar
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
    assert np.all(pixels == (211, 211, 211), axis=1).mean() > 0.05  # light grey: not the object


def test_heat_maps_of_checks_without_a_mask_show_every_pixel(tmp_path):
    run = make_run(tmp_path / "run")
    for mask in run.glob("**/view_*_mask.png"):
        mask.unlink()
    write_report(run)
    with Image.open(run / "figures" / "view_0_delta_e.png") as im:
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
    assert np.all(pixels == (211, 211, 211), axis=1).mean() < 0.01


def test_report_md_and_metrics_json_carry_the_verdict_and_numbers(tmp_path):
    run = make_run(tmp_path / "run", before=2.5, after=1.0)  # view 1 after: 2.0 <= 3, passes
    write_report(run)
    md = (run / "report.md").read_text()
    assert "Fidelity check: PASS (finetune/after/check.json)" in md
    assert "≤ 3" in md and "≤ 6" in md
    assert f"--printer {PRINTER} --out {run.resolve()}" in md and "tiny.toml" in md
    assert "mitsuba | 3.9.1" in md and "gamut" in md
    m = json.loads((run / "metrics.json").read_text())
    assert set(m) >= {"views", "overall", "printable", "verdict", "seconds", "missing", "thresholds"}
    assert m["verdict"] == "pass" and m["verdict_source"] == "finetune/after/check.json" and m["printable"] is True
    assert m["views"][1] == {"index": 1, "analytic_mean_delta_e": 1.5, "before_mean_delta_e": 3.5,
                             "after_mean_delta_e": 2.0, "pass": True}
    assert m["overall"]["before_mean_delta_e"] == pytest.approx(3.0)
    assert m["seconds"] == {s: 1.5 for s in ALL_STAGES} and m["missing"] == []


def test_the_check_tables_show_the_render_noise_and_say_where_it_could_fail_a_faithful_print(tmp_path):
    run = make_run(tmp_path / "run")
    before = json.loads((run / "check" / "check.json").read_text())
    for view, mean in zip(before["views"], (1.0, 4.0)):  # view 1's noise reaches the threshold of 3
        view["render_noise"] = _stats(mean)
    write_json(run / "check" / "check.json", {**before, "spp": 64})
    write_report(run)
    md = (run / "report.md").read_text()
    after, before = md.split("### After fine-tuning")[1].split("### Before fine-tuning")
    assert "render noise mean" in after and "render noise mean" in before
    assert "| 1.00 | pass |" not in after and "| – | pass |" in after  # the after check has no noise record
    assert "| 1.00 |" in before and "| 4.00 |" in before
    assert "In view 1 the render noise reaches the mean threshold (3) at 64 spp" in before
    assert "raise the scene's \\[check\\] spp to about 576 (the noise" in before  # 64 (4 / 1.35)^2 = 562: 18 pairs of passes
    assert "or bound the noise with its \\[check\\] max_noise." in before
    assert "render noise reaches" not in after


def test_failing_check_without_finetune_takes_the_verdict_from_check(tmp_path):
    run = make_run(tmp_path / "run", stages=ALL_STAGES[:4], before=2.5)  # view 1: 3.5 > 3
    write_report(run)
    m = json.loads((run / "metrics.json").read_text())
    assert m["verdict"] == "fail" and m["verdict_source"] == "check/check.json"
    assert m["views"][1]["after_mean_delta_e"] is None and m["overall"]["after_mean_delta_e"] is None
    assert m["missing"] == ["finetune", "gallery"]
    assert "Fidelity check: FAIL (check/check.json)" in (run / "report.md").read_text()


def test_an_unprintable_run_still_gets_a_report_naming_what_is_missing(tmp_path):
    run = make_run(tmp_path / "run", stages=("design", "export", "printability"), printable=False)
    write_report(run)
    m = json.loads((run / "metrics.json").read_text())
    assert m["verdict"] == "unprintable" and m["printable"] is False
    assert m["missing"] == ["check", "finetune", "gallery"]
    md = (run / "report.md").read_text()
    assert f"check (skipped (the design is unprintable on {PRINTER}))" in md
    assert "*missing: check/views/view_0_render.png*" in md
    html = (run / "index.html").read_text()
    assert "Missing:" in html and "missing: finetune/after/views/view_0_render.png" in html
    assert all((run / im["src"]).is_file() for im in _sources(run).images)


def test_redrawing_after_stages_vanish_drops_their_figures(tmp_path):
    run = make_run(tmp_path / "run")
    write_report(run)
    assert (run / "figures" / "view_0_delta_e.png").is_file()
    for stage in ("check", "finetune"):
        shutil.rmtree(run / stage)
    write_report(run)
    assert not (run / "figures" / "view_0_delta_e.png").exists()
    assert all((run / im["src"]).is_file() for im in _sources(run).images)
    assert json.loads((run / "metrics.json").read_text())["verdict"] == "not checked"


def test_a_folder_that_is_not_a_run_is_refused_by_name(tmp_path):
    with pytest.raises(InputError, match="nowhere"):
        write_report(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty.*config.json"):
        write_report(tmp_path / "empty")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "config.json").write_text('{"key": "k", "seeds": {}}')  # some other tool's config.json
    with pytest.raises(InputError, match=r"other/config.json: lacks command, scene, printer, versions: not the "
                                         "config.json of a `vdinv run`"):
        write_report(tmp_path / "other")


def test_compare_writes_figure_and_tables(tmp_path):
    a = make_run(tmp_path / "a", before=2.5, after=1.0, seed=1)
    b = make_run(tmp_path / "b", stages=ALL_STAGES[:4], before=2.5, seed=2)
    out = tmp_path / "cmp"
    result = compare(a, b, out)
    assert result["views"][1] == {"index": 1, "a_mean_delta_e": 2.0, "b_mean_delta_e": 3.5, "difference": 1.5}
    assert result["a"]["check"] == str(a / "finetune/after") and result["b"]["check"] == str(b / "check")
    assert json.loads((out / "compare.json").read_text()) == result
    md = (out / "compare.md").read_text()
    assert "| 1 | 2.00 | 3.50 | +1.50 |" in md and "](compare.png)" in md
    with Image.open(out / "compare.png") as im:
        assert im.height > 300 and len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 20
    # one run's two checks: what fine-tuning changed
    within = compare(a / "check", a / "finetune" / "after", tmp_path / "within")
    assert within["overall"]["difference"] == pytest.approx(-1.5)
    odd = make_run(tmp_path / "m $\\q$ x", before=2.5, seed=3)  # a folder name that is no matplotlib maths
    assert compare(odd, b, tmp_path / "odd")["a"]["check"] == str(odd / "finetune/after")


def test_compare_without_out_writes_under_runs_compare(tmp_path, monkeypatch, capsys):
    """`vdinv compare RUN_A RUN_B` as issue 7 writes it: without --out, a new folder
    runs/compare/<timestamp>-<hash of the two folders>/ where the command runs."""
    from vdinv.cli import main as cli

    a = make_run(tmp_path / "a", before=2.5, after=1.0, seed=1)
    b = make_run(tmp_path / "b", stages=ALL_STAGES[:4], before=2.5, seed=2)
    monkeypatch.chdir(tmp_path)
    assert cli(["compare", str(a), str(b)]) == 0
    (made,) = (tmp_path / "runs" / "compare").iterdir()
    assert re.fullmatch(r"\d{8}-\d{6}-[0-9a-f]{8}", made.name)
    assert json.loads((made / "compare.json").read_text())["views"][1]["difference"] == 1.5
    assert f"wrote {Path('runs') / 'compare' / made.name / 'compare.png'}" in capsys.readouterr().out


def test_compare_rejects_runs_of_other_views_or_without_a_check(tmp_path):
    a = make_run(tmp_path / "a", views=2)
    b = make_run(tmp_path / "b", views=3)
    with pytest.raises(InputError, match="3 views"):
        compare(a, b, tmp_path / "out")
    c = make_run(tmp_path / "c", stages=("design",))
    with pytest.raises(InputError, match="no fidelity check"):
        compare(a, c, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def _chromium(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["chromium", "--headless", "--disable-gpu", "--no-sandbox", "--allow-file-access-from-files",
                           *args], check=False, capture_output=True, text=True, timeout=60)


def test_the_page_loads_in_a_headless_browser(tmp_path):
    if shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    run = make_run(tmp_path / "run")
    write_report(run)
    url = (run / "index.html").resolve().as_uri()
    shot = tmp_path / "shot.png"
    page = _chromium(f"--screenshot={shot}", "--window-size=1200,2000", "--hide-scrollbars", "--dump-dom", url)
    assert page.returncode == 0, page.stderr[-2000:]
    assert 'data-images="ok"' in page.stdout, page.stdout[:500]  # the page's own check: every <img> loaded
    with Image.open(shot) as im:
        assert im.size == (1200, 2000)
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50
    (run / "gallery" / "oblique_1.png").unlink()  # the page's check does see a broken image
    assert 'data-images="broken: gallery/oblique_1.png"' in _chromium("--dump-dom", url).stdout


def test_stages_without_their_marker_are_not_reported(tmp_path):
    """A run stopped while it redid the check leaves the check and every later stage without its
    stage.json: their earlier files are not reported, and the log says where each stands."""
    run = make_run(tmp_path / "run")
    for stage in ("check", "finetune", "gallery"):
        (run / stage / "stage.json").unlink()
    with (run / "run.log").open("a") as log:
        log.write("2025-01-01 00:00:02  check: started\n")
    write_report(run)
    m = json.loads((run / "metrics.json").read_text())
    assert m["verdict"] == "not checked" and m["missing"] == ["check", "finetune", "gallery"]
    assert m["stages"]["check"] == "started" and m["stages"]["finetune"] == "removed (its stage.json is gone)"
    assert m["views"][0]["before_mean_delta_e"] is None and m["views"][0]["after_mean_delta_e"] is None
    assert not (run / "figures" / "view_0_delta_e.png").exists()
    shown = {im["src"] for im in _sources(run).images}  # their images, still on disk, are not shown either
    assert shown and not any(src.startswith(("check/", "finetune/", "gallery/")) for src in shown), shown
    assert (run / "finetune" / "convergence.png").is_file() and (run / "check" / "views").is_dir()


def test_the_gallery_says_which_design_it_shows(tmp_path):
    fine_tuned = make_run(tmp_path / "all")
    write_report(fine_tuned)
    assert "Mitsuba renders of the fine-tuned object" in (fine_tuned / "report.md").read_text()
    analytic = make_run(tmp_path / "some", stages=("design", "printability", "export", "check", "gallery"))
    write_report(analytic)
    assert "Mitsuba renders of the analytic design" in (analytic / "report.md").read_text()


def test_a_report_of_damaged_results_leaves_none_of_the_earlier_report(tmp_path):
    """Results that do not fit the run (a check of fewer views) are refused before anything of the
    earlier report goes: its pages and figures stay as they were, whole."""
    run = make_run(tmp_path / "run", views=3)
    write_report(run)
    before = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    check = json.loads((run / "check" / "check.json").read_text())
    check["views"] = check["views"][:2]
    (run / "check" / "check.json").write_text(json.dumps(check))
    with pytest.raises(InputError, match="damaged or incomplete"):
        write_report(run)
    after = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after.keys() == before.keys()
    assert all(after[k] == before[k] for k in before if k.parts[0] in ("figures",) or k.name in
               ("index.html", "report.md", "metrics.json"))


def test_a_run_log_restarts_where_an_earlier_run_was_removed(tmp_path):
    run = make_run(tmp_path / "run", stages=("design",))
    with (run / "run.log").open("a") as log:
        log.write("2025-01-01 00:00:02  check: done in 1.0 s\n"
                  "2025-01-01 00:00:03  removed the stages of an earlier run with another key (abcdef01): check\n")
    write_report(run)
    assert json.loads((run / "metrics.json").read_text())["stages"]["check"] == "not run"


def test_heat_maps_stay_when_only_their_sources_are_gone(tmp_path):
    """A run folder copied without its EXRs (as reports/figure1-rgb is) keeps the figures of its
    finished checks when the report is redrawn; a stray file in the gallery is ignored."""
    run = make_run(tmp_path / "run")
    write_report(run)
    drawn = (run / "figures" / "view_0_delta_e.png").read_bytes()
    for exr in run.glob("**/*.exr"):
        exr.unlink()
    (run / "gallery" / "oblique_old.png").write_bytes(b"")
    write_report(run)
    assert (run / "figures" / "view_0_delta_e.png").read_bytes() == drawn
    assert "oblique_old" not in (run / "index.html").read_text()


def test_heat_maps_take_the_smallest_scale_that_holds_the_run(tmp_path):
    low, high = make_run(tmp_path / "low", before=2.5), make_run(tmp_path / "high", before=8.0, after=6.0)
    assert heat_map_scale(load_run(low)) == 10.0  # 95th percentiles up to 7 (2 x (2.5 + 1))
    assert heat_map_scale(load_run(high)) == 20.0  # up to 18
    assert delta_e_scale([55.0]) == 40.0 and delta_e_scale([]) == 10.0


def test_markdown_tables_escape_their_header_cells_too():
    from vdinv.documents import markdown_table

    assert markdown_table(["a|b", "c\nd"], [["x|y", "z"]]).splitlines()[0] == "| a\\|b | c d |"


def test_report_text_is_shown_literally_in_markdown(tmp_path):
    run = make_run(tmp_path / "run")
    config = json.loads((run / "config.json").read_text())
    config["scene"]["description"] = 'a <b>tiny</b> & *starred* `scene` <!-- hidden'
    config["command"] = "vdinv run ```tiny.toml"
    write_json(run / "config.json", config)
    write_report(run)
    md = (run / "report.md").read_text()
    assert "a &lt;b&gt;tiny&lt;/b&gt; &amp; \\*starred\\* \\`scene\\` &lt;!-- hidden" in md
    assert "````sh\n" in md  # a fence longer than the backticks inside


def test_the_reproduce_command_names_the_recorded_scene_file(tmp_path, monkeypatch):
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # paths outside the working folder are shown absolute
    run = make_run(tmp_path / "run")
    write_report(run)
    assert f"vdinv run {run / 'tiny.toml'} --printer" in (run / "report.md").read_text()
    config = json.loads((run / "config.json").read_text())
    config["scene_file"] = None  # a sweep's job: no file holds its scene as it is
    write_json(run / "config.json", config)
    write_report(run)
    md = (run / "report.md").read_text()
    assert "vdinv run SCENE --printer" in md and "config.json names none" in md
    config["scene_file"] = "/elsewhere/site-packages/vdinv/data/figure1-rgb.toml"  # the default scene, installed
    write_json(run / "config.json", config)  # on another machine: this install's copy stands for it
    write_report(run)
    from importlib.resources import files
    packaged = Path(str(files('vdinv') / 'data' / 'figure1-rgb.toml')).resolve()
    assert f"vdinv run {packaged} --printer" in (run / "report.md").read_text()
    config["stages"] = ["design", "printability", "check", "report"]  # a sweep's job of some stages
    write_json(run / "config.json", config)
    write_report(run)
    md = (run / "report.md").read_text()
    assert "the same run, spelled out" not in md
    assert "ran the stages design, printability, check only" in md


def test_the_reproduce_commands_name_files_under_the_working_folder_relative_to_it(tmp_path, monkeypatch):
    run = make_run(tmp_path / "run")
    monkeypatch.chdir(tmp_path)
    write_report(run)
    lines = (run / "report.md").read_text().splitlines()
    assert "vdinv run run/tiny.toml --printer polyjet-j850 --out run" in lines and "vdinv report run" in lines


def test_compare_rejects_views_of_other_sizes(tmp_path):
    a = make_run(tmp_path / "a")
    b = make_run(tmp_path / "b")
    write_view(b / "finetune" / "after" / "views" / "view_1_render", np.zeros((PIXELS, PIXELS + 2, 3)))
    with pytest.raises(InputError, match="view 1 is 10 x 8 pixels"):
        compare(a, b, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_vdinv_report_of_a_folder_a_run_is_writing_is_refused(tmp_path, capsys):
    """``vdinv report`` takes the run folder's lock: while another process holds it (a ``vdinv
    run`` still writing), the report is refused with exit code 2 and the pages stay as they were."""
    from vdinv.cli import main
    from vdinv.io import folder_lock

    run = make_run(tmp_path / "run")
    write_report(run)
    before = (run / "index.html").read_bytes()
    with folder_lock(run, "vdinv run"):
        assert main(["report", str(run)]) == 2
    assert f"{run}: another vdinv run or vdinv report is writing into this folder now" in capsys.readouterr().err
    assert (run / "index.html").read_bytes() == before
    assert main(["report", str(run)]) == 0
    assert main(["report", str(tmp_path / "missing")]) == 2 and not (tmp_path / "missing").exists()


def test_a_design_history_without_its_losses_is_named(tmp_path):
    """A ``design/history.json`` that lacks the loss per step is refused naming that file (it was
    an internal KeyError's text)."""
    run = make_run(tmp_path / "run")
    write_json(run / "design" / "history.json", {"loss_name": "de2000"})
    with pytest.raises(InputError, match=r"design/history.json: lacks 'loss', the design's loss per step"):
        write_report(run)
