"""How much signal fine-tuning's two height gradients carry on a real design, and what they cost.

    python bench/height_gradients.py [--spp 8 32 128] [--scene SCENE.toml] [--design DESIGN.npz] [--json]
                                     [--lower-ridges [--fd-spp 256]]

On the Figure 1 scene (or ``--scene``; PolyJet profile, surface tier) and its analytic design
(``--design``, or designed here by the scene's own ``[design]`` run, about 45 s for Figure 1), each ``spp`` takes two
fine-tuning steps with independent seeds, at the design's own colours. Each step gives the height
gradient of Mitsuba's ``direct_projective`` (``finetune.height_gradient = "projective"``) and the
one through the analytic model's visibility Jacobian from the same image gradients (``"analytic"``).
Reported per ``spp``:

- ``agreement_projective`` / ``agreement_analytic``: the cosine between the two seeds' gradients.
  Near 1, a step follows the loss; near 0, it is a random walk;
- ``projective_vs_analytic``: the cosine between the two methods' mean gradients;
- ``top_share_projective`` / ``top_share_analytic``: the share of a method's mean gradient's
  squared norm held by the 1% of bars where it is largest (0.01 if it were even; near 1, a
  heavy tail of a few bars);
- ``s_colour_step``: one colour-only step (the baseline, the same run), and the ratios of the
  projective height pass and of the analytic one to it (``ratio_projective``, ``ratio_analytic``);
  the projective pass is timed as a step with heights less the colour step of the same seed, so at
  8 spp, where the two are close, noise moves it most.

``--lower-ridges`` instead compares, along the direction that lowers every bar taller than 3/4 of
``grid.max_height_mm`` (3 mm on Figure 1),
central differences of the loss (+-0.1 mm, ``--fd-spp`` samples per pixel, default 256, two seeds)
with the derivative each estimator gives at the first ``spp`` (two seeds), each row printed as it
is measured: the analytic Jacobian, ``direct_projective`` as fine-tuning
runs it (``sppi = 0``), with its shadow samples (``sppi = spp``), and ``prb_projective`` (every
bounce's visibility; about 250 s a step at 32 spp).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vdinv.check_stage import check, settings_for
from vdinv.design_stage import design as run_design
from vdinv.designs import load
from vdinv.finetune import DifferentiableScene
from vdinv.finetune_stage import analytic_height_grad
from vdinv.printers import load_printer
from vdinv.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
PRINTER = "polyjet-j850"


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a.ravel(), b.ravel()) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-300))


def top_share(g: np.ndarray, fraction: float = 0.01) -> float:
    """The share of ``sum(g**2)`` held by the largest ``fraction`` of the entries (at least one)."""
    sq = np.sort(np.ravel(g) ** 2)[::-1]
    return float(sq[:max(1, int(fraction * sq.size))].sum() / (sq.sum() + 1e-300))


def lower_ridges(scene, printer, d, colors, white, spp: int, fd_spp: int) -> Iterator[dict]:
    """The ``--lower-ridges`` records (see the module docstring), each as it is measured: central
    differences at ``fd_spp`` samples per pixel first."""
    from vdinv.materials import SURFACE_DEPTH
    from vdinv.mitsuba_env import mitsuba

    mi = mitsuba()
    u = -(d.heights > 0.75 * scene.grid.max_height_mm).astype(float)
    fine = DifferentiableScene(scene, printer, spp=fd_spp, white=white, loss=scene.finetune.loss)
    eps = 0.1
    fd = [(fine.step(d.heights + eps * u, colors, s, with_heights=False).loss
           - fine.step(d.heights - eps * u, colors, s, with_heights=False).loss) / (2 * eps) for s in (11, 12)]
    yield {"estimator": f"central differences ({fd_spp} spp)", "along": [round(v, 5) for v in fd]}
    projective = {"type": "direct_projective", "sppc": spp, "sppp": spp, "hide_emitters": True}
    estimators = {"direct_projective (sppi = 0, fine-tuning's)": {**projective, "sppi": 0},
                  "direct_projective (sppi = spp)": {**projective, "sppi": spp},
                  "prb_projective": {**projective, "type": "prb_projective", "sppi": spp, "max_depth": SURFACE_DEPTH}}
    for k, (name, spec) in enumerate(estimators.items()):
        diff = DifferentiableScene(scene, printer, spp=spp, white=white, loss=scene.finetune.loss)
        diff.projective = mi.load_dict(spec)
        along, analytic, started = [], [], time.perf_counter()
        for seed in (1, 2):
            step = diff.step(d.heights, colors, seed, with_heights=True)
            along.append(round(float((step.grad_heights * u).sum()), 5))
            if k == 0:  # the analytic Jacobian of fine-tuning's own image gradients, once
                grad = analytic_height_grad(scene, printer, d.heights, colors, step.image_grads)
                analytic.append(round(float((grad * u).sum()), 5))
        yield {"estimator": name, "along": along, "s_step": round((time.perf_counter() - started) / 2, 1)}
        if k == 0:
            yield {"estimator": "analytic Jacobian (the default)", "along": analytic}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spp", type=int, nargs="+", default=[8, 32, 128],
                   help="samples per pixel of the steps compared, one row each (with --lower-ridges: the first)")
    p.add_argument("--fd-spp", type=int, default=256, help="samples per pixel of --lower-ridges' central differences")
    p.add_argument("--scene", type=Path, default=ROOT / "scenes" / "figure1-rgb.toml",
                   help="scene file (default: Figure 1)")
    p.add_argument("--design", type=Path, default=None, help="design.npz (default: design the scene here)")
    p.add_argument("--json", action="store_true", help="one JSON object per spp")
    p.add_argument("--lower-ridges", action="store_true",
                   help="compare the estimators with central differences along 'lower the ridges' instead")
    args = p.parse_args()
    scene = load_scene(args.scene)
    printer = load_printer(PRINTER)
    work = Path(tempfile.mkdtemp(prefix="vdinv-height-grads-"))
    d = load(args.design) if args.design else run_design(scene, work / "design", progress=False)[0]
    before = check(scene, d, printer, settings_for(scene, tier="surface"), work / "check", progress=False)
    white = [np.asarray(v["white_level"]) for v in before["views"]]
    colors = np.clip(d.render_colors, 0.0, 1.0)
    if args.lower_ridges:
        for row in lower_ridges(scene, printer, d, colors, white, args.spp[0], args.fd_spp):
            print(json.dumps(row), flush=True)
        return
    if not args.json:
        print("| spp | agreement projective | agreement analytic | projective vs analytic | top 1% share projective "
              "| top 1% share analytic | s colour step | projective / colour | analytic / colour |\n"
              "|---|---|---|---|---|---|---|---|---|")
    for spp in args.spp:
        diff = DifferentiableScene(scene, printer, spp=spp, white=white, loss=scene.finetune.loss)
        warm = diff.step(d.heights, colors, 0, with_heights=True)  # compiles both integrators' kernels
        analytic_height_grad(scene, printer, d.heights, colors, warm.image_grads)  # and loads the analytic ones
        projective, analytic, colour_s, projective_s, analytic_s = [], [], [], [], []
        for seed in (1, 2):
            t = time.perf_counter()
            diff.step(d.heights, colors, seed, with_heights=False)
            colour_s.append(time.perf_counter() - t)
            t = time.perf_counter()
            step = diff.step(d.heights, colors, seed, with_heights=True)
            projective_s.append(time.perf_counter() - t - colour_s[-1])
            t = time.perf_counter()
            analytic.append(analytic_height_grad(scene, printer, d.heights, colors, step.image_grads))
            analytic_s.append(time.perf_counter() - t)
            projective.append(step.grad_heights)
        row = {"spp": spp, "agreement_projective": round(cosine(*projective), 3),
               "agreement_analytic": round(cosine(*analytic), 3),
               "projective_vs_analytic": round(cosine(sum(projective), sum(analytic)), 3),
               "top_share_projective": round(top_share(sum(projective)), 3),
               "top_share_analytic": round(top_share(sum(analytic)), 3),
               "s_colour_step": round(min(colour_s), 2),
               "ratio_projective": round(min(projective_s) / min(colour_s), 2),
               "ratio_analytic": round(min(analytic_s) / min(colour_s), 3)}
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(f"| {spp} | {row['agreement_projective']} | {row['agreement_analytic']} | "
                  f"{row['projective_vs_analytic']} | {row['top_share_projective']} | {row['top_share_analytic']} | "
                  f"{row['s_colour_step']} | {row['ratio_projective']} | "
                  f"{row['ratio_analytic']} |", flush=True)


if __name__ == "__main__":
    main()
