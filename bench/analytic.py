"""Forward + gradient of the 3D analytic heightfield model (logistic step, one ray per pixel).

Cases follow issue 3: 64x64 bars with 3 perspective views of 128x128 px, 256x256 bars with 4 views
of 256x256 px, and sweeps over bars and over pixels. Each case times one MSE loss with its
gradients w.r.t. heights and colours (best of several repeats, after a warm-up that compiles).

    python bench/analytic.py [--json]

``ms_mitsuba`` / ``ratio`` compare with one Mitsuba ``direct_projective`` gradient step at 4 spp
on the same design and views; they are ``null`` until the Mitsuba stage exists (issue 5).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from vdinv.cameras import View
from vdinv.design3d import HeightfieldProblem
from vdinv.heightfield import Canvas
from vdinv.steps import Step

CASES = [(64, 3, 128), (256, 4, 256), (32, 3, 128), (128, 3, 128), (64, 3, 64), (64, 3, 256)]
PITCH, K_H = 0.5, 4.0


def problem(bars: int, views: int, pixels: int, rng: np.random.Generator) -> HeightfieldProblem:
    size = bars * PITCH
    vs = tuple(View(azimuth_deg=float(a), elevation_deg=45.0, projection="perspective", resolution=(pixels, pixels),
                    distance_mm=2.5 * size, fov_deg=30.0) for a in np.linspace(0, 360, views, endpoint=False))
    targets = tuple(rng.uniform(0, 1, (pixels, pixels, 3)) for _ in vs)
    return HeightfieldProblem(vs, targets, (size, size), K_H, Canvas(pitch_mm=PITCH))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    step = Step(name="logistic", tau_mm=0.05)
    if not args.json:
        print("| bars | views | pixels/view | ms forward+grad |\n|---|---|---|---|")
    for bars, views, pixels in CASES:
        prob = problem(bars, views, pixels, rng)
        h, c = rng.uniform(0, K_H, (bars, bars)), rng.uniform(0, 1, (bars, bars, 3))
        prob.loss_grad(h, c, step)
        times = []
        for _ in range(5):
            t = time.perf_counter()
            prob.loss_grad(h, c, step)
            times.append(time.perf_counter() - t)
        ms = 1e3 * min(times)
        row = {"case": f"{bars}x{bars} bars, {views} views of {pixels}x{pixels}", "bars": bars * bars, "views": views,
               "pixels": views * pixels * pixels, "ms_forward_grad": round(ms, 2), "ms_mitsuba": None, "ratio": None,
               "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
        if args.json:
            print(json.dumps(row))
        else:
            print(f"| {bars}x{bars} | {views} | {pixels}x{pixels} | {ms:.1f} |")


if __name__ == "__main__":
    main()
