"""The ablation's outputs: ``ablation.json``, ``ablation.md`` and one figure per row.

Figures are drawn from the finished cells only (matplotlib, Agg); display colours are the linear
RGB values encoded to sRGB.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vdinv.ablation import CONFIGS, ROWS, SEED_TABLE, AblationSetup, CellResult, row_problem, top_conflict_bound
from vdinv.config import to_mapping
from vdinv.io import atomic_write, withdraw, write_json, write_text
from vdinv.optimize import INITS
from vdinv.steps import Step
from vdinv.strips import render


def to_display(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] to sRGB-encoded values for display."""
    import colour

    return np.clip(colour.cctf_encoding(np.clip(linear, 0.0, 1.0), function="sRGB"), 0.0, 1.0)


def _row_of(result: CellResult) -> tuple[str, str]:
    return result.record["left"], result.record["right"]


def best_of_row(results: list[CellResult], row: tuple[str, str]) -> CellResult:
    return min((r for r in results if _row_of(r) == row), key=lambda r: r.record["loss"])


def row_figure(path: Path, setup: AblationSetup, best: CellResult) -> None:
    """Strip profile of the row's best design, and what each camera sees against its target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problem = row_problem(_row_of(best), setup)
    images, _ = render(best.heights, best.colors, problem.scene, Step(name="hard"))
    n = best.heights.size
    w = setup.total_width_mm / n
    fig, axes = plt.subplots(3, 1, figsize=(8, 5.6), gridspec_kw={"height_ratios": [3, 1, 1]})
    ax = axes[0]
    ax.bar(np.arange(n) * w, best.heights, width=w, align="edge", color=to_display(best.colors),
           edgecolor="0.4", linewidth=0.3)
    ax.set_xlim(0, setup.total_width_mm)
    ax.set_ylim(0, setup.max_height_mm * 1.02)
    ax.set_facecolor("0.85")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("height (mm)")
    rec = best.record
    ax.set_title(f"{rec['left']} | {rec['right']}: best {rec['config']} ({rec['init']} init), loss {rec['loss']:.4f}")
    for ax, cam, img, tgt in zip(axes[1:], problem.scene.cameras, images, problem.targets):
        ax.imshow(to_display(np.stack([img, tgt])), aspect="auto", interpolation="nearest",
                  extent=(cam.rays.edges[0], cam.rays.edges[-1], 1, -1))
        ax.set_yticks([-0.5, 0.5], ["sees", "target"])
        ax.set_xlabel(f"{cam.side} camera ({cam.elevation_deg:g} deg): ray height on its reference line (mm)")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def _fmt(value: float | None) -> str:
    return "?" if value is None else f"{value:.4g}"


def markdown(setup: AblationSetup, results: list[CellResult], figures: dict, command: str) -> str:
    """The report: our grid beside the seed's, best per row, and what each column does."""
    recs = [r.record for r in results]
    lookup = {(r["left"], r["right"], r["init"], r["config"]): r for r in recs}
    lines = ["# The seed's 2D ablation, reproduced", "",
             f"Produced by `{command}`. Loss: MSE over both cameras' rays and the 3 linear-RGB channels, of the final",
             "design projected onto the bounds (heights in [0, k_h], colours in [0, 1]), hard step at ray centres.",
             "`seed` is the seed's number for the same cell (`?` where its table lost the cell).", "",
             "## Setup (what the seed leaves open)", "",
             f"- {setup.strips} strips of {setup.total_width_mm / setup.strips:g} mm ({setup.total_width_mm:g} mm row), "
             f"heights in [0, {setup.max_height_mm:g}] mm, one linear-RGB colour per strip; black base and background.",
             f"- Cameras: left at {setup.elevation_left_deg:g} deg and right at {setup.elevation_right_deg:g} deg elevation, "
             f"orthographic, {setup.rays} rays each, covering the whole row (rays above the design see the background).",
             f"- Targets: black (0,0,0), green (0,1,0), red (1,0,0); `random`: {setup.bands} bands of equal ray count, each "
             f"a uniform random RGB colour (seed {setup.target_seed}); `stripes`: {setup.bands} bands alternating "
             f"{', '.join(str(tuple(c)) for c in setup.stripe_colors)}.",
             f"- Optimiser: {setup.optimizer.method}, {setup.optimizer.steps} steps, lr {setup.optimizer.lr_height_mm:g} mm "
             f"and {setup.optimizer.lr_color:g} per step with cosine decay to {setup.optimizer.lr_final_fraction:g}; "
             f"training step `{setup.optimizer.train_step.name}` (logistic, annealed from "
             f"{setup.optimizer.smooth_tau_start_mm:g} to {setup.optimizer.smooth_tau_end_mm:g} mm, under `smooth`).",
             f"- `uniform` init: all heights {setup.max_height_mm / 2:g} mm, grey 0.5; `random`: uniform heights and colours. "
             f"`subdivide` starts from {setup.strips // 2 ** setup.optimizer.subdivide_levels} strips and splits "
             f"{setup.optimizer.subdivide_levels} times.",
             "- `smooth` is the annealed step sharpness; the height-smoothness penalty is the separate option `heightsmooth`.",
             "", "Full settings:", "", "```json", json.dumps(to_mapping(setup), indent=2), "```", ""]
    for init in INITS:
        lines += [f"## {init} initial configuration", "",
                  "| left | right | " + " | ".join(CONFIGS) + " |", "|---|---|" + "---|" * len(CONFIGS)]
        for row in ROWS:
            cells = [f"{lookup[row + (init, c)]['loss']:.4f} (seed {_fmt(lookup[row + (init, c)]['seed_loss'])})"
                     for c in CONFIGS]
            lines.append(f"| {row[0]} | {row[1]} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Best per row", "",
              "| left | right | ours | our best cell | seed's best | reached | lower bound | figure |", "|---|---|---|---|---|---|---|---|"]
    for row in ROWS:
        mine = best_of_row(results, row).record
        seed_best = min(v for v in SEED_TABLE[row] if v is not None)
        bound = top_conflict_bound(row, setup)
        reached = "yes" if mine["loss"] <= seed_best else "no"
        lines.append(f"| {row[0]} | {row[1]} | {mine['loss']:.4f} | {mine['config']}, {mine['init']} | {_fmt(seed_best)} | "
                     f"{reached} | {_fmt(bound) if bound is not None else '-'} | [figure]({figures[row]}) |")
    lines += ["", _bound_text(setup, results), "", "## What each column does, and why", "", _column_text(results), "",
              f"Time: {sum(r['seconds'] for r in recs):.0f} s of optimisation over {len(recs)} cells "
              f"({np.mean([r['seconds'] for r in recs]):.2f} s per cell on average).", ""]
    return "\n".join(lines)


def _bound_text(setup: AblationSetup, results: list[CellResult]) -> str:
    row = ROWS[0]
    bound = top_conflict_bound(row, setup)
    plain = [r.record for r in results if _row_of(r) == row and r.record["config"] == "plain"]
    free = min(r["loss_unprojected"] for r in plain)
    spans = [r["height_range_mm"] for r in plain]
    return (f"**Why the seed's 0 for black | green is out of reach.** Every strip of maximal height shows its top to both "
            f"cameras over at least `tan(el) * w` of ray height, so at least that many rays of each camera see one "
            f"colour that cannot be both black and green; the best compromise leaves a loss of at least {bound:.5f} "
            f"here (`top_conflict_bound`), whatever the design. The seed's zeros fit an unconstrained optimum instead: "
            f"our `plain` runs reach a loss of {free:.2g} before projection, with heights spanning "
            + ", ".join(f"[{lo:.1f}, {hi:.1f}] mm" for lo, hi in spans)
            + ", which no printer makes. Bounds (barrier, clamp, projection) are what make the problem hard.")


PAIRED_STEPS = (("plain", "barrier"), ("plain", "clamp"), ("barrier", "subdivide+barrier"),
                ("clamp", "subdivide+clamp"), ("subdivide+barrier", "subdivide+barrier+perturb"),
                ("subdivide+barrier+perturb", "subdivide+barrier+perturb+smooth"))


def _column_text(results: list[CellResult]) -> str:
    recs = [r.record for r in results]
    mean = {c: np.mean([r["loss"] for r in recs if r["config"] == c]) for c in CONFIGS}
    wins = {c: sum(best_of_row(results, row).record["config"] == c for row in ROWS) for c in CONFIGS}
    table = ["| config | mean loss over rows and inits | rows it wins |", "|---|---|---|"]
    table += [f"| {c} | {mean[c]:.4f} | {wins[c]} |" for c in CONFIGS]
    gap = np.mean([r["loss"] - r["loss_unprojected"] for r in recs if r["config"] == "plain"])
    lookup = {(r["left"], r["right"], r["init"], r["config"]): r["loss"] for r in recs}
    pairs = ["| change | lowers the loss in (row, init) pairs | mean change |", "|---|---|---|"]
    for before, after in PAIRED_STEPS:
        deltas = [lookup[row + (init, after)] - lookup[row + (init, before)] for row in ROWS for init in INITS]
        pairs.append(f"| {before} -> {after} | {sum(d < 0 for d in deltas)} of {len(deltas)} | {np.mean(deltas):+.4f} |")
    text = [
        "\n".join(table), "", "Each technique added to its predecessor, cell by cell:", "", "\n".join(pairs), "",
        f"- **plain**: heights and colours leave their bounds freely; projecting the result back costs {gap:.4f} on average. "
        "Strips hidden from both cameras (behind a taller neighbour in each view) get exactly zero gradient: the running "
        "maximum passes its gradient only to the arg-max strip.",
        "- **barrier** (quadratic penalty outside the bounds) and **clamp** (projection after each step) keep the design "
        "printable while optimising, so no loss is lost at the end; clamp is exact, barrier leaves small violations.",
        "- **subdivide** optimises a few wide strips first, where every strip is seen by many rays and the loss is smoother, "
        "then refines; a split leaves the image unchanged, so each level starts where the previous one ended.",
        "- **perturb** (basin hopping) re-draws random and hidden strips and keeps the jump only if it wins after a short "
        "polish: it moves designs off plateaus where hidden strips receive no gradient.",
        "- **smooth** (annealed step sharpness) trains with a wide logistic step first: every boundary then influences rays "
        "far from it, hidden strips get gradient through the soft steps, and the sharpening ends on the true model.",
        "- Single cells are noisy: the landscape is full of plateaus and local minima, so one run per cell ranks the "
        "techniques only roughly; the paired table above is the fairer reading.",
        "- The seed's sizes and targets are unknown, so its numbers compare with ours in order of magnitude only, "
        "not cell by cell.",
    ]
    return "\n".join(text)


def withdraw_report(out: Path) -> None:
    """Remove an earlier report from ``out`` (``ablation.json`` first), so that a run stopped
    half-way leaves no report of another setup beside its cells."""
    withdraw(Path(out) / "ablation.json", "ablation.md", "row_*.png")


def write_report(out: Path, setup: AblationSetup, results: list[CellResult], command: str) -> None:
    """One ``row_{i}_{left}-{right}.png`` per row, ``ablation.md`` and, last, ``ablation.json`` in
    ``out``, after the earlier report is withdrawn."""
    out.mkdir(parents=True, exist_ok=True)
    withdraw_report(out)
    figures = {}
    for i, row in enumerate(ROWS):
        name = f"row_{i}_{row[0]}-{row[1]}.png"
        row_figure(out / name, setup, best_of_row(results, row))
        figures[row] = name
    write_text(out / "ablation.md", markdown(setup, results, figures, command))
    write_json(out / "ablation.json", [r.record for r in results])
