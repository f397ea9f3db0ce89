"""The benchmarks run (their smallest settings, one process each) and print the JSON fields they
promise; their timings are not checked here."""

import json
import subprocess
import sys
from pathlib import Path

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
                                  ("losses.py", "--quick"), ("mesh.py", "--sizes", "6", "--repeats", "1")])
def test_benches_run_and_check_their_baselines(args):
    found = rows(*args)  # strips.py and mesh.py assert their agreement with the baseline themselves
    assert found and all(r["ratio"] is not None and r["ratio"] > 0 for r in found)
    for r in found:
        if "gradient_median_relative_difference" in r:  # losses.py reports it
            assert r["gradient_median_relative_difference"] < 1e-6 and r["loss_relative_difference"] < 1e-12


@pytest.mark.slow
def test_mitsuba_tiers_bench_runs():
    found = rows("mitsuba_tiers.py", "--spp", "1", "--repeats", "1")
    assert {r["tier"] for r in found} == {"albedo", "surface", "volume"}
