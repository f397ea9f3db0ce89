"""The printable mesh: vdinv's direct heightfield mesher against a union of boxes by manifold3d, same run.

Each case is one design of random bars (heights in whole PolyJet layers of 14 um up to 4 mm, random
face colours) on a 1 mm plate. The baseline is what one writes with a mesh-boolean library alone,
and what vdinv did before: a plate box and a bar box per cell, united by manifold3d's batch
boolean, each output triangle coloured by the box it comes from. Both meshes are checked to have the
same volume, and the surface area they report is printed: the union's is larger where it keeps
back-to-back faces inside the solid. Reported: seconds per mesh (best of ``--repeats``) and their ratio.

    python bench/mesh.py [--json] [--repeats N] [--sizes 32 64 128]

manifold3d, the baseline's library, comes with the test extras (``pip install -e '.[test]'``).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _timing import timings

from vdinv.mesh import BarMesh, build_mesh

LAYER_MM = 0.014


def union_of_boxes(heights: np.ndarray, colors: np.ndarray, pitch: float, plate: float) -> BarMesh:
    """The baseline: manifold3d's union of a plate box ``[-plate, 0]`` and a bar box ``[0, h]`` (mm)
    per cell; ``colors`` (ny, nx, 5, 3) linear RGB per face (top, -x, +x, -y, +y), the bottom white."""
    import manifold3d as m3

    ny, nx = heights.shape
    parts, owner = [], {}
    for iy, ix in np.ndindex(ny, nx):
        for z0, z1 in ((-plate, 0.0), (0.0, float(heights[iy, ix]))):
            if z1 > z0:
                box = m3.Manifold.cube([pitch, pitch, z1 - z0]).translate([ix * pitch, iy * pitch, z0]).as_original()
                owner[box.original_id()] = (iy, ix)
                parts.append(box)
    out = m3.Manifold.batch_boolean(parts, m3.OpType.Add).to_mesh64()
    vertices = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    tris = np.asarray(out.tri_verts, dtype=np.int64)
    normal = np.cross(vertices[tris[:, 1]] - vertices[tris[:, 0]], vertices[tris[:, 2]] - vertices[tris[:, 0]])
    axis = np.argmax(np.abs(normal), axis=1)
    positive = normal[np.arange(len(tris)), axis] > 0
    face = np.where(axis == 2, np.where(positive, 0, 6), 1 + 2 * axis + positive)  # top, -x, +x, -y, +y, bottom
    colours, sources = np.ones((len(tris), 3)), np.full(len(tris), -1, np.int64)
    runs = np.asarray(out.run_index, dtype=np.int64) // 3
    for run, original in enumerate(np.asarray(out.run_original_id)):
        iy, ix = owner[int(original)]
        sl = slice(runs[run], runs[run + 1])
        walls = face[sl] < 6
        colours[sl][walls] = colors[iy, ix][face[sl][walls]]
        sources[sl][walls] = (iy * colors.shape[1] + ix) * 5 + face[sl][walls]
    return BarMesh(vertices, tris, colours, face, sources)


def best_s(f, repeats: int) -> float:
    return min(timings(lambda k: f(), repeats))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--repeats", type=int, default=3, help="best of this many runs of each mesher (default 3)")
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128], help="grid sizes n (n x n bars)")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    if not args.json:
        print("| bars | triangles | s vdinv | s manifold3d union | ratio | area vdinv / union (mm^2) |\n"
              "|---|---|---|---|---|---|")
    for n in args.sizes:
        heights = np.round(rng.uniform(0, 4, (n, n)) / LAYER_MM) * LAYER_MM
        colors = rng.uniform(0, 1, (n, n, 5, 3))
        ours = build_mesh(heights, colors, 0.5, base_thickness_mm=1.0)
        union = union_of_boxes(heights, colors, 0.5, 1.0)
        a, b = ours.trimesh(), union.trimesh()
        assert abs(a.volume - b.volume) <= 1e-9 * b.volume, (a.volume, b.volume)
        s = best_s(lambda: build_mesh(heights, colors, 0.5, base_thickness_mm=1.0), args.repeats)
        s_ref = best_s(lambda: union_of_boxes(heights, colors, 0.5, 1.0), args.repeats)
        row = {"case": f"{n}x{n} random bars", "bars": n * n, "triangles": len(ours.faces),
               "triangles_union": len(union.faces), "s_vdinv": round(s, 3), "s_union": round(s_ref, 2),
               "ratio": round(s_ref / s, 1), "area_mm2": round(a.area, 3), "area_union_mm2": round(b.area, 3)}
        if args.json:
            print(json.dumps(row))
        else:
            print(f"| {n}x{n} | {len(ours.faces)} | {s:.2f} | {s_ref:.1f} | {s_ref / s:.0f}x | "
                  f"{a.area:.1f} / {b.area:.1f} |")


if __name__ == "__main__":
    main()
