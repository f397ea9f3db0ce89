"""Forward + gradient of the 3D analytic heightfield model (logistic step, one ray per pixel).

Cases follow issue 3: 64x64 bars with 3 perspective views of 128x128 px, 256x256 bars with 4 views
of 256x256 px, and sweeps over bars and over pixels. Each case times one MSE loss with its
gradients w.r.t. heights and colours.

``ms_mitsuba`` / ``ratio`` compare with one Mitsuba ``direct_projective`` gradient step (4 spp:
``sppc = sppp = 4``, ``sppi = 0``, box filter) of an MSE loss on the same design and views: the
printable mesh with per-face colours, gradients w.r.t. its vertex positions (what heights reach
through a gather) and its face colours. What Mitsuba renders is not the analytic image: it shades
the bars under a constant white sky (shadows included) and puts them on the ideal printer's white
plate, where the analytic model shows flat albedo on a black base; the emitter is hidden, so both
show a black background. ``--no-mitsuba`` skips it (``null`` then); it runs for the cases up to
:data:`MITSUBA_MAX_BARS` bars.

The two sides are timed in alternating rounds, so that both see the same load on a shared machine:
each round is a burst of analytic steps (about :data:`BURST_SECONDS`; its mean per step) and one
Mitsuba step, after a warm-up that compiles both. Reported per case: the median and the minimum
over :data:`ROUNDS` rounds of each side, ``ratio`` the ratio of the medians; the analytic burst
starts :data:`SETTLE_SECONDS` after the Mitsuba step, with one untimed step (right after a Mitsuba
step the analytic steps are up to 20% slower). ``peak_rss_mib`` is the resident high-water mark of a
fresh process over its second build and run of the case's analytic model, the first having
loaded the kernels (Linux: the mark reset in between; Mitsuba not loaded). The kernels are
compiled into numba's cache by an earlier such process: one that compiles them keeps the
compiler's memory, and measured 560 MiB for the first case where a process that loads them
measures 247. Each row also says the Mitsuba variant, the thread counts of numba and Dr.Jit and
the load average.

    python bench/analytic.py [--json] [--no-mitsuba] [--rounds N] [--quick]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time

import numpy as np

from vdinv.cameras import View
from vdinv.design3d import HeightfieldProblem
from vdinv.heightfield import Canvas
from vdinv.steps import Step
from vdinv.sweep import peak_rss_mb, reset_peak_rss

MITSUBA_SPP = 4
MITSUBA_MAX_BARS = 64 * 64
CASES = [(64, 3, 128), (256, 4, 256), (32, 3, 128), (128, 3, 128), (64, 3, 64), (64, 3, 256)]
QUICK_CASES = [(16, 2, 32)]  # --quick: one small case, for a check that the bench runs
PITCH, K_H = 0.5, 4.0
ROUNDS = 10  # alternating rounds of each side
BURST_SECONDS = 0.2  # the analytic steps of a round
SETTLE_SECONDS = 0.3  # after a Mitsuba step, before the analytic burst
STEP = Step(name="logistic", tau_mm=0.05)


def problem(bars: int, views: int, pixels: int, rng: np.random.Generator) -> HeightfieldProblem:
    size = bars * PITCH
    vs = tuple(View(azimuth_deg=float(a), elevation_deg=45.0, projection="perspective", resolution=(pixels, pixels),
                    distance_mm=2.5 * size, fov_deg=30.0) for a in np.linspace(0, 360, views, endpoint=False))
    targets = tuple(rng.uniform(0, 1, (pixels, pixels, 3)) for _ in vs)
    return HeightfieldProblem(vs, targets, (size, size), K_H, Canvas(pitch_mm=PITCH))


def mitsuba_step(prob: HeightfieldProblem, heights: np.ndarray, colors: np.ndarray):
    """A function ``step(seed)``: one ``direct_projective`` forward + backward pass over every view,
    synchronised; compiled by a first call here."""
    import drjit as dr

    from vdinv.designs import Design
    from vdinv.mitsuba_env import mitsuba
    from vdinv.mitsuba_render import view_sensors
    from vdinv.mitsuba_scene import mesh_shape, printed_object, sensor
    from vdinv.printers import load_printer

    mi = mitsuba()
    obj = printed_object(Design(heights, colors, PITCH), load_printer("ideal"), "albedo")
    reach = float(np.hypot(*prob.size_mm) + 2 * K_H)
    scene = {"type": "scene", "design": mesh_shape(obj, {"type": "diffuse", "reflectance": {"type": "mesh_attribute",
                                                                                             "name": "face_color"}}),
             "integrator": {"type": "direct_projective", "sppc": MITSUBA_SPP, "sppp": MITSUBA_SPP, "sppi": 0,
                            "hide_emitters": True},
             "environment": {"type": "constant", "radiance": 1.0}}
    for i, v in enumerate(prob.views):
        scene[f"view_{i}"] = sensor(v, prob.size_mm, reach, spp=MITSUBA_SPP, sample_border=True)
    scene = mi.load_dict(scene)
    params = mi.traverse(scene)
    keys = ("design.vertex_positions", "design.face_color")
    targets = [mi.TensorXf(np.ascontiguousarray(t, dtype=np.float32)) for t in prob.targets]
    sensors = view_sensors(scene)

    def step(seed: int) -> None:
        for key in keys:
            dr.enable_grad(params[key])
        params.update()
        loss = 0.0
        for i, target in enumerate(targets):
            image = mi.render(scene, params, sensor=sensors[i], seed=seed * 16 + i)
            loss = loss + dr.mean(dr.square(image[..., :3] - target), axis=None)
        dr.backward(loss)
        grads = [dr.grad(params[key]) for key in keys]
        dr.eval(*grads)
        dr.sync_thread()

    step(0)  # compiles
    return step


def analytic_burst(prob: HeightfieldProblem, heights: np.ndarray, colors: np.ndarray, seconds: float) -> float:
    """Mean time (ms) of one forward + gradient over a burst of steps lasting about ``seconds``,
    after one untimed step."""
    prob.loss_grad(heights, colors, STEP)
    count, start = 0, time.perf_counter()
    while count == 0 or time.perf_counter() - start < seconds:
        prob.loss_grad(heights, colors, STEP)
        count += 1
    return 1e3 * (time.perf_counter() - start) / count


def run_once(bars: int, views: int, pixels: int) -> None:
    """Build the case's analytic model and run one forward + gradient."""
    rng = np.random.default_rng(1)
    prob = problem(bars, views, pixels, rng)
    prob.loss_grad(rng.uniform(0, K_H, (bars, bars)), rng.uniform(0, 1, (bars, bars, 3)), STEP)


def case_memory(bars: int, views: int, pixels: int) -> float:
    """The resident high-water mark (MiB) of a fresh process over one run of the case (see the
    module docstring), in the second of two: the first compiles the kernels into numba's cache."""
    for _ in range(2):
        child = subprocess.run([sys.executable, __file__, "--memory-of", f"{bars},{views},{pixels}"], check=True,
                               capture_output=True, text=True)
    return float(child.stdout.split()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--no-mitsuba", action="store_true", help="skip the Mitsuba baseline")
    p.add_argument("--rounds", type=int, default=ROUNDS, help=f"alternating rounds per case (default {ROUNDS})")
    p.add_argument("--quick", action="store_true", help="one small case in two rounds (checks that the bench runs)")
    p.add_argument("--memory-of", metavar="BARS,VIEWS,PIXELS", help=argparse.SUPPRESS)  # the child of case_memory
    args = p.parse_args()
    if args.memory_of:
        case = tuple(map(int, args.memory_of.split(",")))
        run_once(*case)  # compiles the kernels it takes (or loads them): the peak is not the compiler's
        gc.collect()
        reset = reset_peak_rss()
        run_once(*case)
        print(peak_rss_mb(reset))
        return
    import numba

    cases = QUICK_CASES if args.quick else CASES
    rounds = 2 if args.quick else args.rounds
    memory = {case: case_memory(*case) for case in cases}
    info = {"threads_numba": numba.get_num_threads()}
    if not args.no_mitsuba:
        import drjit as dr

        from vdinv.mitsuba_env import mitsuba

        info.update(mitsuba_variant=mitsuba().variant(), threads_drjit=dr.thread_count())
    if not args.json:
        print("| bars | views | pixels/view | ms forward+grad (median, min) | ms Mitsuba (median, min) | ratio |\n"
              "|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for bars, views, pixels in cases:
        prob = problem(bars, views, pixels, rng)
        h, c = rng.uniform(0, K_H, (bars, bars)), rng.uniform(0, 1, (bars, bars, 3))
        prob.loss_grad(h, c, STEP)
        step = None if args.no_mitsuba or bars * bars > MITSUBA_MAX_BARS else mitsuba_step(prob, h, c)
        ours, theirs = [], []
        for k in range(rounds):
            time.sleep(SETTLE_SECONDS if step is not None else 0.0)
            ours.append(analytic_burst(prob, h, c, BURST_SECONDS))
            if step is not None:
                t = time.perf_counter()
                step(k + 1)
                theirs.append(1e3 * (time.perf_counter() - t))
        ms, ms_mi = float(np.median(ours)), float(np.median(theirs)) if theirs else None
        row = {"case": f"{bars}x{bars} bars, {views} views of {pixels}x{pixels}", "bars": bars * bars, "views": views,
               "pixels": views * pixels * pixels, "ms_forward_grad": round(ms, 2),
               "ms_forward_grad_min": round(min(ours), 2), "ms_mitsuba": None if ms_mi is None else round(ms_mi, 1),
               "ms_mitsuba_min": round(min(theirs), 1) if theirs else None,
               "ratio": None if ms_mi is None else round(ms_mi / ms, 1), "rounds": rounds,
               "peak_rss_mib": round(memory[bars, views, pixels], 1), **info,
               "load_average": round(os.getloadavg()[0], 2)}
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            mi_cells = "| - | - |" if ms_mi is None else f"| {ms_mi:.0f}, {min(theirs):.0f} | {ms_mi / ms:.0f}x |"
            print(f"| {bars}x{bars} | {views} | {pixels}x{pixels} | {ms:.2f}, {min(ours):.2f} {mi_cells}", flush=True)
        del prob, step


if __name__ == "__main__":
    main()
