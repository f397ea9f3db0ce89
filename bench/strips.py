"""Forward + gradient of the 2D strip model: fast path against the naive O(n m) evaluation.

Both run in the same process on the same designs: the fast path (:func:`vdinv.strips.render` and
:func:`vdinv.strips.render_grad`, sparse step support) and a naive version that builds the full
rays x breakpoints step matrix (:func:`vdinv.steps.composite_dense`). Reported: milliseconds per
forward+gradient (best of several repeats) and their ratio.

    python bench/strips.py [--json] [--step box|logistic|hard] [--quick]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _timing import timings

from vdinv.steps import Step, composite_dense
from vdinv.strips import (Camera2D, StripScene, camera_breaks, camera_breaks_grad, camera_levels, camera_levels_grad,
                          face_colors, render, render_grad)

CASES = [(32, 256, 2), (128, 1024, 2), (512, 4096, 2), (512, 4096, 8), (2048, 16384, 2), (8192, 65536, 2)]
DENSE_LIMIT = 6e7  # largest rays x breakpoints matrix the naive version is run on


def setup(n, m, cams, rng):
    width, k_h = 0.25 * n, 4.0
    cameras = tuple(Camera2D.covering(("left", "right")[i % 2], 20 + 50 * i / max(cams - 1, 1), m,
                                      total_width_mm=width, max_height_mm=k_h) for i in range(cams))
    scene = StripScene(cameras=cameras, total_width_mm=width, max_height_mm=k_h)
    return scene, rng.uniform(0, k_h, n), rng.uniform(0, 1, (n, 3)), [rng.uniform(0, 1, (m, 3)) for _ in cameras]


def fast(scene, h, c, targets, step):
    images, tape = render(h, c, scene, step)
    return render_grad(tape, [2 * (a - t) for a, t in zip(images, targets)])


def naive(scene, h, c, targets, step):
    width = scene.total_width_mm / h.size
    faces = face_colors(c)
    grad_h, grad_f = np.zeros_like(h), np.zeros_like(faces)
    for cam, tgt in zip(scene.cameras, targets):
        breaks, tape = camera_breaks(h, cam, width)
        levels = camera_levels(faces, cam, scene)
        _, grad_b, grad_l = composite_dense(breaks, levels, cam.rays, step, lambda values: 2 * (values - tgt))
        grad_h += camera_breaks_grad(tape, grad_b, cam)
        grad_f += camera_levels_grad(grad_l, cam)
    return grad_h, grad_f.sum(1)


def best_ms(fn, *args, repeats=5):
    return 1e3 * min(timings(lambda k: fn(*args), repeats))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--step", default="box", choices=["box", "logistic", "hard"])
    p.add_argument("--quick", action="store_true", help="the first case only (checks that the bench runs)")
    args = p.parse_args()
    step = Step(name=args.step, tau_mm=0.02)
    rng = np.random.default_rng(0)
    if not args.json:
        print(f"step = {args.step}\n| strips | rays/camera | cameras | fast ms | naive ms | naive/fast |\n|---|---|---|---|---|---|")
    for n, m, cams in CASES[:1] if args.quick else CASES:
        scene, h, c, targets = setup(n, m, cams, rng)
        gf = fast(scene, h, c, targets, step)
        ms_fast = best_ms(fast, scene, h, c, targets, step)
        ms_naive = None
        if m * (2 * n + 1) <= DENSE_LIMIT:
            gn = naive(scene, h, c, targets, step)
            # the logistic fast path drops tails beyond 16 temperatures (1.1e-7 of each jump)
            tol = 1e-5 if args.step == "logistic" else 1e-8
            for fast_grad, naive_grad in zip(gf, gn):  # heights, then colours
                np.testing.assert_allclose(fast_grad, naive_grad, atol=tol * (1 + np.abs(naive_grad).max()))
            ms_naive = best_ms(naive, scene, h, c, targets, step, repeats=2)
        ratio = ms_naive / ms_fast if ms_naive else None
        row = {"case": f"{n}x{m}x{cams}", "strips": n, "rays_per_camera": m, "cameras": cams, "step": args.step,
               "ms_forward_grad": round(ms_fast, 3), "ms_naive": ms_naive and round(ms_naive, 3),
               "ratio": ratio and round(ratio, 1)}
        if args.json:
            print(json.dumps(row))
        else:
            print(f"| {n} | {m} | {cams} | {ms_fast:.2f} | {'-' if ms_naive is None else f'{ms_naive:.1f}'} | "
                  f"{'-' if ratio is None else f'{ratio:.0f}x'} |")


if __name__ == "__main__":
    main()
