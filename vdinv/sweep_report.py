"""A sweep's summary (:mod:`vdinv.sweep`): ``DIR/summary.json``, ``DIR/summary.md``,
``DIR/index.html`` and one heat map per quantity, ``DIR/heatmap_<quantity>.png``; ``summary.json``
is written last, and a previous sweep's is withdrawn before any job runs.

The heat maps and their tables put each configuration (the values of the axes that vary across
the jobs: grid keys, tiers, seeds, printer) against each scene, like the seed's ablation table.
Failed jobs leave their cells empty. The jobs table links each job's own report
(``jobs/<id>/index.html``, from the run's report stage). Figures: matplotlib, Agg.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from vdinv.documents import Cell, Code, Heading, Picture, Pictures, Table, Text, format_number, to_html, to_markdown
from vdinv.io import withdraw, write_json, write_text
from vdinv.plots import DELTA_E_CMAP, new_figure, save_figure

STATUSES = ("done", "skipped", "failed")
QUANTITIES = (("analytic_mean_delta_e", "mean CIEDE2000, target vs analytic"),
              ("analytic_worst_view_delta_e", "worst-view CIEDE2000, target vs analytic"),
              ("render_mean_delta_e", "mean CIEDE2000, target vs Mitsuba render"),
              ("render_worst_view_delta_e", "worst-view CIEDE2000, target vs Mitsuba render"),
              ("seconds", "seconds per job"),
              ("peak_rss_mb", "peak RSS of the worker (MB)"))


# ---- the grid -----------------------------------------------------------------------------------

def quantity(record: dict, name: str) -> float | None:
    """One of :data:`QUANTITIES` of a job's record; None for a failed job or what it lacks."""
    if record["status"] == "failed":
        return None
    return record["metrics"][name] if name in record["metrics"] else record[name]


def _axes(record: dict) -> dict:
    return {**record["overrides"], "printer": record["printer"]}


def varying_axes(records: list[dict]) -> list[str]:
    """The axes whose values differ between the jobs of one scene, in the sweep's order (a value
    that differs only from scene to scene, such as each scene's own printer in a suite, is a
    property of the scene, not an axis)."""
    keys = list(dict.fromkeys(k for r in records for k in _axes(r)))
    seen: dict[tuple[str, str], set] = {}
    for r in records:
        for k in keys:
            seen.setdefault((k, r["scene"]), set()).add(json.dumps(_axes(r).get(k)))
    return [k for k in keys if any(len(values) > 1 for (key, _), values in seen.items() if key == k)]


def configuration(record: dict, axes: list[str]) -> str:
    """A job's configuration as its values of ``axes`` (``default`` when none vary)."""
    values = _axes(record)
    return ", ".join(f"{k}={json.dumps(values[k]) if not isinstance(values[k], str) else values[k]}"
                     for k in axes if k in values) or "default"


def pivot(records: list[dict], name: str) -> tuple[list[str], list[str], np.ndarray]:
    """Configurations (rows), scenes (columns) and the quantity ``name`` (NaN where missing)."""
    axes = varying_axes(records)
    rows = list(dict.fromkeys(configuration(r, axes) for r in records))
    cols = list(dict.fromkeys(r["scene"] for r in records))
    values = np.full((len(rows), len(cols)), np.nan)
    for r in records:
        value = quantity(r, name)
        if value is not None:
            values[rows.index(configuration(r, axes)), cols.index(r["scene"])] = value
    return rows, cols, values


def heat_map(path: Path, title: str, rows: list[str], cols: list[str], values: np.ndarray) -> None:
    """The grid as a heat map, each cell labelled with its value (empty where NaN)."""
    fig = new_figure(2.0 + 0.07 * max(map(len, rows)) + 1.1 * len(cols), 1.4 + 0.45 * len(rows))
    ax = fig.subplots()
    finite = values[np.isfinite(values)]
    lo, hi = (0.0, float(finite.max()) if finite.size else 1.0)
    image = ax.imshow(np.ma.masked_invalid(values), cmap=DELTA_E_CMAP, vmin=lo, vmax=hi or 1.0, aspect="auto")
    for (i, j), v in np.ndenumerate(values):
        if np.isfinite(v):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=8,
                    color="white" if v < lo + 0.6 * (hi - lo) else "black")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=8, parse_math=False)  # values as written
    ax.set_yticks(range(len(rows)), rows, fontsize=8, parse_math=False)
    ax.set_title(title, fontsize=9, parse_math=False)
    fig.colorbar(image, ax=ax, shrink=0.9)
    save_figure(fig, path)


# ---- the documents ------------------------------------------------------------------------------

JOB_HEADER = ("job", "scene", "configuration", "printer", "tier", "seed", "status", "seconds", "peak RSS (MB)",
              "analytic mean", "analytic worst view", "render mean", "render worst view", "verdict", "error")


def _verdict(record: dict) -> str:
    if record["printable"] is False:
        return "unprintable"
    return "not checked" if record["pass"] is None else ("pass" if record["pass"] else "FAIL")


def job_rows(records: list[dict], out: Path) -> list[tuple[Cell, ...]]:
    """The jobs table: one row per job, its id linking its run report when it has one."""
    axes = varying_axes(records)
    rows = []
    for r in records:
        report = f"jobs/{r['id']}/index.html"
        m = r["metrics"]
        rows.append(((r["id"], report) if (out / report).is_file() else r["id"], r["scene"], configuration(r, axes),
                     r["printer"], r["tier"], str(r["seed"]), r["status"], format_number(r["seconds"]),
                     format_number(r["peak_rss_mb"]), format_number(m["analytic_mean_delta_e"]),
                     format_number(m["analytic_worst_view_delta_e"]), format_number(m["render_mean_delta_e"]),
                     format_number(m["render_worst_view_delta_e"]), _verdict(r), r["error"] or ""))
    return rows


def grid_rows(rows: list[str], values: np.ndarray) -> list[tuple[Cell, ...]]:
    return [(label, *(format_number(None if np.isnan(v) else float(v)) for v in line))
            for label, line in zip(rows, values)]


def _intro(records: list[dict], command: str, seconds: float, backend: str) -> list[str]:
    counts = Counter(r["status"] for r in records)
    scopes = sorted({r["peak_rss_scope"] for r in records if r["peak_rss_scope"]})
    jobs = f"{len(records)} job{'s' if len(records) != 1 else ''}"
    return [f"Produced on {backend} in {seconds:.0f} s by the command below: {jobs}, "
            + ", ".join(f"{counts[s]} {s}" for s in STATUSES) + " (skipped: complete from an earlier run).",
            "CIEDE2000: means over each view's object pixels; mean over views and worst view. Analytic: "
            "design/metrics.json; render: the last Mitsuba check (finetune/after, else check). Peak RSS: the "
            "worker process's resident-set high-water mark while it ran the job"
            + ("" if scopes in ([], ["job"]) else f" (scope: {', '.join(scopes)}; see vdinv.sweep)") + "."]


def withdraw_summary(out: Path) -> None:
    """Remove a previous sweep's summary (``summary.json`` first, then ``summary.md``, ``index.html``
    and the heat maps) from ``out`` before jobs run, so that a sweep stopped half-way leaves no
    summary of another one."""
    withdraw(Path(out) / "summary.json", "summary.md", "index.html", "heatmap_*.png")


def write_summary(out: Path, records: list[dict], *, command: str, seconds: float, backend: str) -> None:
    """The heat maps, ``summary.md``, ``index.html`` and, last, ``summary.json`` in ``out``."""
    out = Path(out)
    withdraw_summary(out)
    first, *rest = _intro(records, command, seconds, backend)
    blocks = [Text(first), Code((command,)), *map(Text, rest), Heading("Heat maps")]
    for name, title in QUANTITIES:
        rows, cols, values = pivot(records, name)
        if not np.isfinite(values).any():
            continue
        figure = f"heatmap_{name}.png"
        heat_map(out / figure, title, rows, cols, values)
        blocks += [Heading(title, 3), Table(("configuration", *cols), tuple(grid_rows(rows, values))),
                   Pictures((Picture(figure, title, True),), kind="wide")]
    blocks += [Heading("Jobs"), Table(JOB_HEADER, tuple(job_rows(records, out)))]
    write_text(out / "summary.md", to_markdown("vdinv sweep", blocks))
    write_text(out / "index.html", to_html("vdinv sweep", blocks))
    write_json(out / "summary.json", {"command": command, "backend": backend, "seconds": seconds,
                                      "counts": {s: sum(r["status"] == s for r in records) for s in STATUSES},
                                      "jobs": records})
