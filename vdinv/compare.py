"""Two runs side by side, for papers: with and without fine-tuning, two printers, two settings.

``compare(a, b, out)`` takes from each run folder the check that gives its verdict
(:func:`vdinv.report.verdict_check`: the fine-tuned design's, else the analytic design's); given a
check folder instead (one holding ``check.json``, such as ``RUN/check``), it takes that check, so
``compare(RUN / "check", RUN / "finetune/after", out)`` shows what fine-tuning changed. It writes,
from the saved results only (atomically), into ``out``:

- ``compare.png``: per view (a row each) A's render | B's render (the sRGB previews) | A's and B's
  CIEDE2000 against the target (heat maps on one scale, :func:`vdinv.plots.delta_e_scale` of both
  sides' 95th percentiles, one colour bar);
- ``compare.md`` and ``compare.json``: per view the mean CIEDE2000 over the object's pixels of A and
  B against the target and the difference B - A, then the means over the views::

    {"a": {"path": ..., "check": folder, "pass": bool, "scene": ..., "tier": ..., "spp": n,
           "printer": ...}, "b": {...},   (absolute paths; what the check.json says)
     "views": [{"index": i, "a_mean_delta_e": x, "b_mean_delta_e": x, "difference": x}],
     "overall": {"a_mean_delta_e": x, "b_mean_delta_e": x, "difference": x}}

Both must be checks of the same cameras and targets: their ``check.json``'s ``views_key``
(:func:`vdinv.check_stage.views_key`) must agree, and where one of them predates that key, both
must have as many views, each of the same size in pixels (:class:`vdinv.errors.InputError`
otherwise). Designs, printers, tiers and samples per pixel may differ: they are what is compared,
and the page says each side's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv.errors import InputError
from vdinv.io import file_set, withdraw
from vdinv.documents import Picture, Pictures, Table, Text, format_number, to_markdown
from vdinv.plots import colour_bar, delta_e_scale, new_figure, png_writer, read_delta_e, read_mask, read_png, show_delta_e
from vdinv.check_stage import read_check
from vdinv.report import load_run, render_mean, verdict_check


@dataclass(frozen=True)
class Side:
    """One side of the comparison: the path as given, its check folder and that ``check.json``."""

    path: Path
    folder: Path
    check: dict

    def mean(self, i: int) -> float:
        """View ``i``'s mean CIEDE2000, target vs render, over the object's pixels."""
        return render_mean(self.check, i)


def side(path: Path) -> Side:
    """A check folder as it is, or a run folder's verdict check."""
    path = Path(path)
    folder, check = path, read_check(path / "check.json") if path.is_dir() else None
    if check is None:
        name, check = verdict_check(load_run(path))
        if check is None:
            raise InputError(str(path), "has no fidelity check (finetune/after/check.json or check/check.json) to "
                                        "compare")
        folder = path / name
    return Side(path, folder, check)


SIDE_KEYS = ("scene", "tier", "spp", "printer")  # what compare.json and compare.md say of each check


def table(a: Side, b: Side) -> dict:
    """``compare.json`` (see the module docstring)."""
    def about(s: Side) -> dict:
        return {"path": str(s.path.resolve()), "check": str(s.folder.resolve()), "pass": s.check["pass"],
                **{k: s.check.get(k) for k in SIDE_KEYS}}

    views = [{"index": i, "a_mean_delta_e": a.mean(i), "b_mean_delta_e": b.mean(i), "difference": b.mean(i) - a.mean(i)}
             for i in range(len(a.check["views"]))]
    overall = {k: float(np.mean([v[k] for v in views])) for k in ("a_mean_delta_e", "b_mean_delta_e", "difference")}
    return {"a": about(a), "b": about(b), "views": views, "overall": overall}


def figure(a: Side, b: Side, renders: list[tuple[np.ndarray, np.ndarray]]):
    """``compare.png``'s figure: per view A's and B's ``renders`` (sRGB previews), then their
    CIEDE2000 maps vs the target."""
    n = len(a.check["views"])
    top = delta_e_scale([v["target_vs_render"]["p95"] for s in (a, b) for v in s.check["views"]])
    fig = new_figure(10.5, 2.6 * n + 0.5)
    axes = fig.subplots(n, 4, squeeze=False)
    for i, row in enumerate(axes):
        for ax, s, name, png in zip(row[:2], (a, b), "AB", renders[i]):
            ax.imshow(png, interpolation="nearest")
            ax.set_title(f"{name}: render, view {i}", fontsize=8)
            ax.set_axis_off()
        for ax, s, name, png in zip(row[2:], (a, b), "AB", renders[i]):
            image = show_delta_e(ax, read_delta_e(s.folder / "views" / f"view_{i}_delta_e.exr", png.shape[:2]),
                                 f"{name}: CIEDE2000 vs target, view {i}\nmean {s.mean(i):.2f} over the object",
                                 read_mask(s.folder / "views", i), top)
    colour_bar(fig, image, axes[:, 2:])
    fig.suptitle(f"A: {a.folder}\nB: {b.folder}", fontsize=8, parse_math=False)  # paths: a $ is a $
    return fig


def markdown(result: dict) -> str:
    """``compare.md``: which checks, the per-view table and the figure."""
    def verdict(s: dict) -> str:
        known = [f"{s['tier']} tier" if s.get("tier") else None, f"{s['spp']} spp" if s.get("spp") else None,
                 s.get("printer")]
        return ", ".join(["PASS" if s["pass"] else "FAIL", *(k for k in known if k)])

    rows = [(str(v["index"]), *(format_number(v[k]) for k in ("a_mean_delta_e", "b_mean_delta_e")),
             f"{v['difference']:+.2f}") for v in result["views"]]
    o = result["overall"]
    rows.append(("mean", format_number(o["a_mean_delta_e"]), format_number(o["b_mean_delta_e"]),
                 f"{o['difference']:+.2f}"))
    blocks = [Text(f"A: {result['a']['check']} (fidelity check {verdict(result['a'])})"),
              Text(f"B: {result['b']['check']} (fidelity check {verdict(result['b'])})"),
              Text("Mean CIEDE2000 of the Mitsuba render against the target over the object's pixels; "
                   "negative differences: B is closer to the target."),
              Table(("view", "A", "B", "B - A"), tuple(rows)),
              Pictures((Picture("compare.png", "A and B: renders and CIEDE2000 heat maps", True),), "wide")]
    return to_markdown("Comparison of two runs", blocks)


def compare(run_a: Path, run_b: Path, out: Path) -> dict:
    """Write ``compare.png``, ``compare.md`` and ``compare.json`` into ``out``; returns the JSON."""
    a, b = side(run_a), side(run_b)
    ka, kb = a.check.get("views_key"), b.check.get("views_key")
    if ka is not None and kb is not None and ka != kb:
        raise InputError(str(run_b), f"was checked against other cameras or targets than {run_a} (scene "
                                     f"{b.check.get('scene')!r} against {a.check.get('scene')!r}): only checks of the "
                                     "same views compare")
    na, nb = len(a.check["views"]), len(b.check["views"])
    if na != nb:
        raise InputError(str(run_b), f"has {nb} views and {run_a} has {na}: only runs with the same views compare")
    renders = [tuple(read_png(s.folder / "views" / f"view_{i}_render.png") for s in (a, b)) for i in range(na)]
    for i, (ra, rb) in enumerate(renders):
        if ra.shape != rb.shape:
            raise InputError(str(run_b), f"view {i} is {rb.shape[1]} x {rb.shape[0]} pixels and {run_a}'s is "
                                         f"{ra.shape[1]} x {ra.shape[0]}: only runs with the same views compare")
    result = table(a, b)
    out = Path(out)
    withdraw(out / "compare.json")
    fig = figure(a, b, renders)
    with file_set() as stage:  # the figure, the page that shows it, then the summary
        stage(out / "compare.png", png_writer(fig))
        stage(out / "compare.md", lambda tmp: tmp.write_text(markdown(result), encoding="utf-8"))
        stage(out / "compare.json", lambda tmp: tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8"))
    return result
