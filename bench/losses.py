"""The perceptual losses with their gradients: compiled passes against colour-science, same run.

Each case is one evaluation of the loss and its gradient w.r.t. the linear-RGB images of several
views of random colours (the size of the Figure 1 and Figure 6 designs' images: 3 views of
128x128). The baseline takes every value from colour-science (``linear_rgb_to_lab`` and
``delta_E``) and the gradient by central differences of the whole score in each RGB channel: what
one would write with the library alone. As a check it prints how far the two gradients are apart
per pixel (relative to the pixel's largest component): the median, and the share of pixels over
1e-3, which sit where CIEDE2000 itself jumps (hue differences of 180 degrees). The compiled passes
run on numba's threads (their count is in each row), the baseline in numpy on one.

    python bench/losses.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
from functools import partial

import numba
import numpy as np
from _timing import timings

from vdinv.colorimetry import linear_rgb_to_lab
from vdinv.losses import weighted_loss

CASES = [(3, 128), (3, 256)]
REPEATS = 10  # best of
STEP = 1e-6  # the baseline's central-difference step in linear RGB


def baseline(name: str, images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """The loss ``name`` and its gradient from colour-science's functions alone."""
    count = sum(t.size // 3 for t in targets)

    import colour

    def per_pixel(img, lab_target):
        lab = linear_rgb_to_lab(img)
        if name == "de2000":
            return colour.delta_E(lab_target, lab, method="CIE 2000") / 100.0
        return np.sum((lab - lab_target) ** 2, axis=-1) / 1e4

    loss, grads = 0.0, []
    for img, tgt in zip(images, targets):
        lab_target = linear_rgb_to_lab(tgt)  # once per target, as one would write it
        loss += float(per_pixel(img, lab_target).sum())
        grad = np.empty_like(img)
        for k in range(3):
            e = np.zeros(3)
            e[k] = STEP
            grad[..., k] = (per_pixel(img + e, lab_target) - per_pixel(img - e, lab_target)) / (2 * STEP)
        grads.append(grad / count)
    return loss / count, grads


def best_ms(f) -> float:
    return 1e3 * min(timings(lambda k: f(), REPEATS))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    p.add_argument("--quick", action="store_true", help="one view of 16x16 per loss (checks that the bench runs)")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    if not args.json:
        print("| loss | views | pixels/view | ms compiled | ms colour-science | ratio |\n|---|---|---|---|---|---|")
    for name in ("de2000", "lab"):
        compiled = partial(weighted_loss, name)
        for views, px in [(1, 16)] if args.quick else CASES:
            images = [rng.uniform(0.02, 1, (px, px, 3)) for _ in range(views)]
            targets = [rng.uniform(0.02, 1, (px, px, 3)) for _ in range(views)]
            compiled(images, targets)  # compiles
            ms, ms_ref = best_ms(lambda: compiled(images, targets)), best_ms(lambda: baseline(name, images, targets))
            (value, grads), (ref_value, ref_grads) = compiled(images, targets), baseline(name, images, targets)
            ours = np.concatenate([g.reshape(-1, 3) for g in grads])
            ref = np.concatenate([g.reshape(-1, 3) for g in ref_grads])
            relative = np.abs(ours - ref).max(1) / np.maximum(np.abs(ref).max(1), 1e-30)
            row = {"case": f"{name}, {views} views of {px}x{px}", "loss": name, "views": views,
                   "pixels": views * px * px, "ms_compiled": round(ms, 2), "ms_colour_science": round(ms_ref, 1),
                   "ratio": round(ms_ref / ms, 1), "loss_relative_difference": abs(value - ref_value) / ref_value,
                   "gradient_median_relative_difference": float(np.median(relative)),
                   "gradient_share_over_1e-3": float(np.mean(relative > 1e-3)), "threads_numba": numba.get_num_threads()}
            if args.json:
                print(json.dumps(row))
            else:
                print(f"| {name} | {views} | {px}x{px} | {ms:.1f} | {ms_ref:.0f} | {ms_ref / ms:.0f}x |")


if __name__ == "__main__":
    main()
