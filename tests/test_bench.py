"""The benchmarks run (their smallest settings, one process each) and print the JSON fields they
promise; their timings are not checked here."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


def rows(*args: str) -> list[dict]:
    proc = subprocess.run([sys.executable, str(BENCH / args[0]), *args[1:], "--json"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


def test_analytic_bench_reports_both_sides_and_the_ratio():
    (row,) = rows("analytic.py", "--quick")
    assert {"case", "bars", "views", "pixels", "ms_forward_grad", "ms_mitsuba", "ratio", "peak_rss_mib",
            "mitsuba_variant", "threads_numba", "threads_drjit"} <= set(row)
    assert row["ms_forward_grad"] > 0 and row["ms_mitsuba"] > 0 and row["peak_rss_mib"] > 0
    assert row["ratio"] == pytest.approx(row["ms_mitsuba"] / row["ms_forward_grad"], rel=0.05)


@pytest.mark.parametrize("args", [("strips.py", "--quick"), ("strips.py", "--quick", "--step", "logistic"),
                                  ("losses.py", "--quick"), ("mesh.py", "--sizes", "6", "--repeats", "1"),
                                  ("wait_policy.py", "--quick", "--busy", "1"),
                                  ("shading.py", "--quick", "--repeats", "1")])
def test_benches_run_and_check_their_baselines(args):
    found = rows(*args)  # strips.py and mesh.py assert their agreement with the baseline themselves
    assert found and all(r["ratio"] is not None and r["ratio"] > 0 for r in found)
    for r in found:
        if "gradient_median_relative_difference" in r:  # losses.py reports it
            assert r["gradient_median_relative_difference"] < 1e-6 and r["loss_relative_difference"] < 1e-12


TINY_PERSPECTIVE = """
name = "tiny-perspective"
[grid]
nx = 6
ny = 6
pitch_mm = 1.0
max_height_mm = 2.0
colors = "faces"
[design]
config = "clamp"
init = "random"
[design.optimizer]
steps = 3
[check]
spp = 4
[finetune]
spp = 2
loss = "mse"
""" + "".join(f"""
[[views]]
azimuth_deg = {azimuth}
elevation_deg = 45.0
projection = "perspective"
distance_mm = 40.0
fov_deg = 20.0
resolution = [16, 16]
target = {{ color = [0.2, 0.5, 0.3] }}
""" for azimuth in (0.0, 90.0))


def test_height_gradients_bench_compares_both_estimators(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_PERSPECTIVE)
    (row,) = rows("height_gradients.py", "--scene", str(scene), "--spp", "2")
    assert {"spp", "agreement_projective", "agreement_analytic", "projective_vs_analytic", "top_share_projective",
            "top_share_analytic", "s_colour_step", "ratio_projective", "ratio_analytic"} <= set(row)
    assert all(-1.0 <= row[k] <= 1.0 for k in ("agreement_projective", "agreement_analytic", "projective_vs_analytic"))
    assert all(0.0 <= row[k] <= 1.0 for k in ("top_share_projective", "top_share_analytic"))
    assert row["s_colour_step"] > 0


def test_top_share_is_the_largest_entries_share_of_the_squared_norm():
    spec = importlib.util.spec_from_file_location("height_gradients", BENCH / "height_gradients.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    top_share = module.top_share
    even = np.ones(1000)
    assert top_share(even) == pytest.approx(0.01)
    spike = np.ones(1000)
    spike[7] = -30.0  # 900 of 1899
    assert top_share(spike) == pytest.approx((900.0 + 9 * 1.0) / 1899.0)
    assert top_share(np.array([0.0, 3.0])) == pytest.approx(1.0)  # at least one entry


@pytest.mark.slow
def test_height_gradients_bench_lowers_the_ridges(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_PERSPECTIVE)
    found = rows("height_gradients.py", "--scene", str(scene), "--spp", "2", "--lower-ridges", "--fd-spp", "4")
    assert [r["estimator"] for r in found][:2] == ["central differences (4 spp)",
                                                   "direct_projective (sppi = 0, fine-tuning's)"]
    assert all(len(r["along"]) == 2 for r in found)


@pytest.mark.slow
def test_mitsuba_tiers_bench_runs():
    found = rows("mitsuba_tiers.py", "--spp", "1", "--repeats", "1")
    assert {r["tier"] for r in found} == {"albedo", "surface", "volume"}
