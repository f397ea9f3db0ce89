"""Forward + gradient of the 3D analytic heightfield model (logistic step, one ray per pixel).

Cases follow issue 3: 64x64 bars with 3 perspective views of 128x128 px, 256x256 bars with 4 views
of 256x256 px, and sweeps over bars and over pixels. Each case times one MSE loss with its
gradients w.r.t. heights and colours (best of the repeats that fit in :data:`MIN_SECONDS`, at least
:data:`MIN_REPEATS`, after a warm-up that compiles).
The analytic cases are all timed before the first Mitsuba step; ``peak_rss_mib`` is the process's
peak resident size when its case was timed (Mitsuba not yet loaded).

    python bench/analytic.py [--json]

``ms_mitsuba`` / ``ratio`` compare with one Mitsuba ``direct_projective`` gradient step (4 spp:
``sppc = sppp = 4``, ``sppi = 0``, box filter) of the same MSE loss on the same design and views,
measured in the same run: the printable mesh with per-face colours, gradient w.r.t. its vertex
positions (what heights reach through a gather). ``--no-mitsuba`` skips it (``null`` then); it
runs for the cases up to :data:`MITSUBA_MAX_BARS` bars.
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

MITSUBA_SPP = 4
MITSUBA_MAX_BARS = 64 * 64
CASES = [(64, 3, 128), (256, 4, 256), (32, 3, 128), (128, 3, 128), (64, 3, 64), (64, 3, 256)]
PITCH, K_H = 0.5, 4.0
# best of: this machine is shared, and single timings vary by up to 30%
MIN_REPEATS, MIN_SECONDS = 20, 1.0  # the analytic model's repeats: a 2 ms case gets about 400
MITSUBA_REPEATS = 10  # Mitsuba's steps, 0.1-0.8 s each


def problem(bars: int, views: int, pixels: int, rng: np.random.Generator) -> HeightfieldProblem:
    size = bars * PITCH
    vs = tuple(View(azimuth_deg=float(a), elevation_deg=45.0, projection="perspective", resolution=(pixels, pixels),
                    distance_mm=2.5 * size, fov_deg=30.0) for a in np.linspace(0, 360, views, endpoint=False))
    targets = tuple(rng.uniform(0, 1, (pixels, pixels, 3)) for _ in vs)
    return HeightfieldProblem(vs, targets, (size, size), K_H, Canvas(pitch_mm=PITCH))


def mitsuba_step_ms(prob: HeightfieldProblem, heights: np.ndarray, colors: np.ndarray,
                    repeats: int = MITSUBA_REPEATS) -> float:
    """Best time (ms) of one ``direct_projective`` forward + backward step over every view."""
    import drjit as dr

    from vdinv.designs import Design
    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_scene import mesh_shape, printed_object, sensor
    from vdinv.printers import load_printer

    mi = mitsuba()
    obj = printed_object(Design(heights, colors, PITCH), load_printer("ideal"), "albedo")
    reach = float(np.hypot(*prob.size_mm) + 2 * K_H)
    scene = {"type": "scene", "design": mesh_shape(obj, {"type": "diffuse", "reflectance": {"type": "mesh_attribute",
                                                                                             "name": "face_color"}}),
             "integrator": {"type": "direct_projective", "sppc": MITSUBA_SPP, "sppp": MITSUBA_SPP, "sppi": 0},
             "environment": {"type": "constant", "radiance": 1.0}}
    for i, v in enumerate(prob.views):
        scene[f"view_{i}"] = sensor(v, prob.size_mm, reach, spp=MITSUBA_SPP, sample_border=True)
    scene = mi.load_dict(scene)
    params = mi.traverse(scene)
    key = "design.vertex_positions"
    targets = [mi.TensorXf(np.ascontiguousarray(t, dtype=np.float32)) for t in prob.targets]
    sensors = {s.id(): s for s in scene.sensors()}

    def step(seed: int) -> None:
        dr.enable_grad(params[key])
        params.update()
        loss = 0.0
        for i, target in enumerate(targets):
            image = mi.render(scene, params, sensor=sensors[f"view_{i}"], seed=seed * 16 + i)
            loss = loss + dr.mean(dr.square(image[..., :3] - target), axis=None)
        dr.backward(loss)
        grad = dr.grad(params[key])
        dr.eval(grad)
        dr.sync_thread()

    step(0)  # compiles
    times = []
    for k in range(repeats):
        t = time.perf_counter()
        step(k + 1)
        times.append(time.perf_counter() - t)
    return 1e3 * min(times)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--no-mitsuba", action="store_true", help="skip the Mitsuba baseline")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    step = Step(name="logistic", tau_mm=0.05)
    if not args.json:
        print("| bars | views | pixels/view | ms forward+grad | ms Mitsuba | ratio |\n|---|---|---|---|---|---|")
    timed = []
    for bars, views, pixels in CASES:  # every analytic case first: Dr.Jit's worker threads would compete
        prob = problem(bars, views, pixels, rng)
        h, c = rng.uniform(0, K_H, (bars, bars)), rng.uniform(0, 1, (bars, bars, 3))
        prob.loss_grad(h, c, step)
        times = []
        while len(times) < MIN_REPEATS or sum(times) < MIN_SECONDS:
            t = time.perf_counter()
            prob.loss_grad(h, c, step)
            times.append(time.perf_counter() - t)
        timed.append((bars, views, pixels, prob, h, c, 1e3 * min(times),
                      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
    for bars, views, pixels, prob, h, c, ms, rss in timed:
        ms_mi = None if args.no_mitsuba or bars * bars > MITSUBA_MAX_BARS else mitsuba_step_ms(prob, h, c)
        row = {"case": f"{bars}x{bars} bars, {views} views of {pixels}x{pixels}", "bars": bars * bars, "views": views,
               "pixels": views * pixels * pixels, "ms_forward_grad": round(ms, 2),
               "ms_mitsuba": None if ms_mi is None else round(ms_mi, 1),
               "ratio": None if ms_mi is None else round(ms_mi / ms, 1), "peak_rss_mib": round(rss, 1)}
        if args.json:
            print(json.dumps(row))
        else:
            mi_cells = "| - | - |" if ms_mi is None else f"| {ms_mi:.0f} | {ms_mi / ms:.0f}x |"
            print(f"| {bars}x{bars} | {views} | {pixels}x{pixels} | {ms:.1f} {mi_cells}")

if __name__ == "__main__":
    main()
