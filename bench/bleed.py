"""The surface tier's lateral bleed: the voxel grid against the exact sparse matrix, same run.

Each case is Figure 1's geometry at one bar pitch: 4 mm ridges one bar wide every 4.5 mm over 32 x
32 mm on a 1 mm plate, random face colours, meshed as the check meshes a print
(``vdinv.mesh.build_mesh``). Both ways blur the triangles' colours by PolyJet's 0.3 mm bleed
(``vdinv.bleed``): the exact matrix (``bleed_matrix``, every pair of centres within 0.9 mm) and
the normalised convolution on a voxel grid (``bleed_grid``). Reported: the pairs, the seconds to
build each and apply it to the colours and its transpose to a gradient (best of ``--repeats``),
their ratio, and the grid's largest and mean difference from the exact blur. Where the exact
matrix would hold more than ``--max-pairs`` pairs (about 100 bytes each) only the grid runs.

    python bench/bleed.py [--json] [--repeats N] [--pitches 0.5 0.25 0.125] [--max-pairs 2e7]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _timing import timings
from scipy.spatial import cKDTree

import vdinv.bleed
from vdinv.bleed import CUT_SIGMAS, bleed_grid, bleed_matrix, bleed_pairs
from vdinv.mesh import build_mesh

SIGMA_MM = 0.3  # polyjet-j850's lateral_bleed_mm
SIZE_MM, HEIGHT_MM, PERIOD_MM = 32.0, 4.0, 4.5


def ridges(pitch_mm: float) -> np.ndarray:
    """Bar heights (n, n) mm: one bar of HEIGHT_MM every PERIOD_MM along x, the rest at 0."""
    n = int(round(SIZE_MM / pitch_mm))
    every = max(1, int(round(PERIOD_MM / pitch_mm)))
    return np.where((np.arange(n) % every == 0)[None, :], HEIGHT_MM, 0.0).repeat(n, axis=0)


def apply(op, colours: np.ndarray) -> float:
    """Blur the colours, and pull a gradient back through the transpose: what a fine-tuning step does."""
    return float((op @ colours).sum() + (op.T @ colours).sum())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--repeats", type=int, default=3, help="best of this many runs of each (default 3)")
    p.add_argument("--pitches", type=float, nargs="+", default=[0.5, 0.25, 0.125], help="bar pitches (mm)")
    p.add_argument("--max-pairs", type=float, default=2e7, help="largest exact matrix to build (pairs)")
    args = p.parse_args()
    vdinv.bleed.MAX_BLEED_PAIRS = args.max_pairs  # the library's own limit, for the exact matrices asked for
    rng = np.random.default_rng(0)
    if not args.json:
        print("| pitch | triangles | pairs | s exact | s grid | ratio | grid - exact: max / mean |\n"
              "|---|---|---|---|---|---|---|")
    for pitch in args.pitches:
        heights = ridges(pitch)
        mesh = build_mesh(heights, rng.uniform(0, 1, heights.shape + (5, 3)), pitch, base_thickness_mm=1.0)
        centres, areas = mesh.vertices[mesh.faces].mean(axis=1), mesh.triangle_areas()
        colours = rng.uniform(0, 1, (len(centres), 3))
        pairs = bleed_pairs(cKDTree(centres), centres, CUT_SIGMAS * SIGMA_MM, np.random.default_rng(0))
        s_grid = min(timings(lambda k: apply(bleed_grid(centres, areas, SIGMA_MM), colours), args.repeats))
        row = {"case": f"ridges on {pitch} mm bars", "triangles": len(centres), "pairs": float(f"{pairs:.3g}"),
               "s_grid": round(s_grid, 3), "s_exact": None, "ratio": None, "max_error": None, "mean_error": None}
        if pairs <= args.max_pairs:
            s_exact = min(timings(lambda k: apply(bleed_matrix(centres, areas, SIGMA_MM), colours), args.repeats))
            error = np.abs(bleed_grid(centres, areas, SIGMA_MM) @ colours - bleed_matrix(centres, areas, SIGMA_MM) @ colours)
            row.update(s_exact=round(s_exact, 3), ratio=round(s_exact / s_grid, 2),
                       max_error=round(float(error.max()), 4), mean_error=round(float(error.mean()), 5))
        if args.json:
            print(json.dumps(row))
        elif row["s_exact"] is None:
            print(f"| {pitch} mm | {len(centres)} | {pairs:.2e} | (not built) | {s_grid:.2f} | | |")
        else:
            print(f"| {pitch} mm | {len(centres)} | {pairs:.2e} | {row['s_exact']:.2f} | {s_grid:.2f} | "
                  f"{row['ratio']:.2f}x | {row['max_error']:.4f} / {row['mean_error']:.5f} |")


if __name__ == "__main__":
    main()
