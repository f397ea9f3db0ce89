"""The ablation command: its files, its records, its resumption and its shipped setup."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vdinv.ablation import CONFIGS, ROWS, SEED_TABLE, AblationSetup, Cell, load_setup, run_cell, top_conflict_bound
from vdinv.cli import main
from vdinv.config import from_mapping
from vdinv.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    assert main(["ablation", "--quick", "--workers", "1", "--out", str(out)]) == 0
    return out


def test_quick_ablation_writes_the_contract(quick_run):
    records = json.loads((quick_run / "ablation.json").read_text())
    assert len(records) == 5 * 2 * 7
    for r in records:
        assert {"left", "right", "init", "config", "loss", "steps", "seconds"} <= set(r)
        assert r["left"] in ("black", "green", "red", "random", "stripes")
        assert r["right"] in ("black", "green", "red", "random", "stripes")
        assert r["init"] in ("uniform", "random") and r["config"] in CONFIGS
        assert np.isfinite(r["loss"]) and r["loss"] >= 0 and r["steps"] == 60
    assert {(r["left"], r["right"]) for r in records} == set(ROWS)
    md = (quick_run / "ablation.md").read_text()
    assert "Best per row" in md and "subdivide+barrier+perturb+smooth" in md
    figures = sorted(p.name for p in quick_run.glob("row_*.png"))
    assert len(figures) == 5
    for name in figures:
        assert f"]({name})" in md
        assert (quick_run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_interrupted_ablation_resumes_with_identical_results(quick_run, tmp_path):
    first = json.loads((quick_run / "ablation.json").read_text())
    cached = sorted((quick_run / "cells").glob("*.npz"))
    assert len(cached) == 70
    for p in cached[::3]:  # as if the run had been killed before these cells finished
        p.unlink()
    cached[1].write_bytes(b"garbage")  # a damaged cache entry is run again, not an internal error
    assert main(["ablation", "--quick", "--workers", "2", "--out", str(quick_run)]) == 0
    second = json.loads((quick_run / "ablation.json").read_text())
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(first) == strip(second)


def test_cells_are_deterministic():
    setup = AblationSetup().quick()
    cell = Cell(("red", "stripes"), "random", "subdivide+barrier+perturb")
    a, b = run_cell(cell, setup), run_cell(cell, setup)
    np.testing.assert_array_equal(a.heights, b.heights)
    assert a.record["loss"] == b.record["loss"]


def test_shipped_setup_file_is_the_builtin_default():
    assert load_setup(ROOT / "scenes" / "ablation-2d.toml") == AblationSetup()


def test_a_partial_optimizer_table_changes_only_its_own_keys(tmp_path):
    path = tmp_path / "setup.toml"
    path.write_text("[optimizer]\nsteps = 1000\n")
    assert load_setup(path) == replace(AblationSetup(), optimizer=replace(AblationSetup().optimizer, steps=1000))
    path.write_text("[optimizer]\nsteps = 3\n")  # the built-in 4 subdivisions need 5 steps
    with pytest.raises(InputError, match="setup.toml: optimizer.steps: 3 steps cannot reach full resolution through 4"):
        load_setup(path)


def test_setup_rejects_unknown_and_bad_keys():
    with pytest.raises(InputError, match="^optimizer.stepz: unknown key; valid keys:"):
        from_mapping(AblationSetup, {"optimizer": {"stepz": 3}})
    with pytest.raises(InputError, match=r"^elevation_left_deg: 95 is outside the valid range \(0, 90\)"):
        from_mapping(AblationSetup, {"elevation_left_deg": 95})
    with pytest.raises(InputError, match="^optimizer.train_step.name: unknown value 'soft'"):
        from_mapping(AblationSetup, {"optimizer": {"train_step": {"name": "soft"}}})
    with pytest.raises(InputError, match="^optimizer.subdivide_levels: grid axis 0 has 100 cells"):
        from_mapping(AblationSetup, {"strips": 100})
    for setting, message in (({"strips": 10**15}, r"^strips: 1000000000000000 is outside the valid range \[1, 4096\]"),
                             ({"rays": 10**15}, r"^rays: 1000000000000000 is outside the valid range \[1, 65536\]"),
                             ({"rays": 65536, "strips": 512}, "^rays: 65536 rays over 512 strips cross 33554432 strips "
                                                             "in all; at most 16777216"),
                             ({"max_height_mm": 1e300}, r"^max_height_mm: 1e\+300 is outside the valid range"),
                             ({"total_width_mm": 1e300}, r"^total_width_mm: 1e\+300 is outside the valid range "
                                                         r"\(0, 12800\]")):
        with pytest.raises(InputError, match=message):
            from_mapping(AblationSetup, setting)


def test_top_conflict_bound():
    """Hand count for the default setup: 45 degrees, strip width 0.125 mm, ray spacing 20/512 mm:
    floor(0.125 / 0.0390625) = 3 rays per camera on the tallest top; 3*3/6 = 1.5 squared units
    over 2 * 512 rays * 3 channels."""
    setup = AblationSetup()
    assert top_conflict_bound(("black", "green"), setup) == pytest.approx(1.5 / (2 * 512 * 3))
    assert top_conflict_bound(("red", "random"), setup) is None
    assert min(v for v in SEED_TABLE[("black", "green")] if v is not None) < top_conflict_bound(("black", "green"), setup)


def test_a_report_stopped_half_way_leaves_no_report_of_another_setup(tmp_path, monkeypatch):
    """The earlier report goes first (``ablation.json``, its page and every row figure) and the new
    ``ablation.json`` is written last: stopped in its second figure, the folder holds no report."""
    import vdinv.ablation_report as ablation_report

    for name in ("ablation.json", "ablation.md", "row_0_black-green.png", "row_4_random-stripes.png"):
        (tmp_path / name).write_text("an earlier setup's")
    drawn = []

    def second_fails(path, *args):
        if drawn:
            raise KeyboardInterrupt
        drawn.append(path)
        path.write_text("new")

    monkeypatch.setattr(ablation_report, "row_figure", second_fails)
    monkeypatch.setattr(ablation_report, "best_of_row", lambda results, row: None)
    with pytest.raises(KeyboardInterrupt):
        ablation_report.write_report(tmp_path, AblationSetup(), [], "test")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["row_0_black-green.png"]  # the new one, alone
    assert (tmp_path / "row_0_black-green.png").read_text() == "new"
