"""Reports as documents: blocks that both renderers share, rendered to GitHub-flavoured Markdown
(``report.md``, ``summary.md``) and to one static HTML page (``index.html``: CSS inline, images
and links relative, no external resources). Images are PNG files, sRGB-encoded, shown by path."""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from urllib.parse import quote

Cell = str | tuple[str, str]  # a table cell: text, or (text, relative link)


@dataclass(frozen=True)
class Heading:
    """A section title; level 2 or 3 (the page title is level 1)."""

    text: str
    level: int = 2


@dataclass(frozen=True)
class Text:
    """A paragraph; ``tone`` colours it (``pass``, ``fail``) or marks a note."""

    text: str
    tone: str = ""  # "", "pass", "fail" or "note"


@dataclass(frozen=True)
class Table:
    """A table of cells: text, or (text, link) for a relative link."""

    header: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]


@dataclass(frozen=True)
class Picture:
    """An image file (PNG, sRGB-encoded) by its path relative to the report, POSIX, and whether it exists."""

    src: str
    caption: str
    present: bool


@dataclass(frozen=True)
class Pictures:
    """Images side by side, with captions."""

    items: tuple[Picture, ...]
    kind: str = "view"  # "view" (small, pixel-exact), "gallery" or "wide" (figures at their size)


@dataclass(frozen=True)
class Code:
    """Shell command lines."""

    lines: tuple[str, ...]


def format_number(x: float | None) -> str:
    """Two decimals, or a dash for a value the run lacks."""
    return "–" if x is None else f"{x:.2f}"


MD_ESCAPES = str.maketrans({"&": "&amp;", "<": "&lt;", ">": "&gt;", "\\": "\\\\", "`": "\\`", "*": "\\*",
                            "[": "\\[", "]": "\\]"})


def md_text(text: str) -> str:
    """``text`` as Markdown shows it literally: no HTML, emphasis, code or links of its own."""
    return text.translate(MD_ESCAPES)


def _md_cell(cell: Cell) -> str:
    return md_text(cell) if isinstance(cell, str) else f"[{md_text(cell[0])}]({quote(cell[1])})"


def _in_row(text: str) -> str:
    """Markdown ``text`` as it can stand in a table row (its ``|`` escaped, on one line)."""
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(header, rows, *, markdown: bool = False) -> str:
    """A GitHub-flavoured Markdown table of :data:`Cell` rows (of Markdown strings with ``markdown``)."""
    def cell(c) -> str:
        return _in_row(c if markdown else _md_cell(c))

    lines = ["| " + " | ".join(_in_row(_md_cell(h)) for h in header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(map(cell, r)) + " |" for r in rows])


def _html_cell(cell: Cell) -> str:
    if isinstance(cell, str):
        return html.escape(cell)
    return f'<a href="{html.escape(quote(cell[1]))}">{html.escape(cell[0])}</a>'


def html_table(header, rows) -> str:
    """An HTML table of :data:`Cell` rows."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_html_cell(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _md_block(block) -> str:
    match block:
        case Heading(text, level):
            return "#" * level + " " + md_text(text)
        case Text(text, tone):
            return f"**{md_text(text)}**" if tone in ("pass", "fail") else md_text(text)
        case Table(header, rows):
            return markdown_table(header, rows)
        case Pictures(items, _):
            return markdown_table([p.caption for p in items],
                                  [[(f"![{md_text(p.caption)}]({quote(p.src)})" if p.present
                                     else f"*missing: {md_text(p.src)}*") for p in items]], markdown=True)
        case Code(lines):  # a fence longer than any run of backticks inside
            fence = "`" * max(3, 1 + max((len(r) for r in re.findall("`+", "\n".join(lines))), default=0))
            return f"{fence}sh\n" + "\n".join(lines) + f"\n{fence}"
    raise TypeError(block)


def to_markdown(title: str, blocks: list) -> str:
    """``report.md``: GitHub-flavoured Markdown, images by relative links."""
    return "\n\n".join([f"# {title}", *map(_md_block, blocks)]) + "\n"


CSS = """
body { font: 15px/1.45 system-ui, sans-serif; color: #222; max-width: 1180px; margin: 2em auto; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: .3em; }
h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin-top: 2em; }
h3 { margin: 1.4em 0 .5em; font-size: 1.05em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .9em; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
.row { display: flex; flex-wrap: wrap; gap: 12px; align-items: flex-start; margin: .4em 0; }
figure { margin: 0; }
figcaption { font-size: .82em; color: #555; text-align: center; max-width: 220px; margin: .2em auto 0; }
.row.view { display: grid; grid-auto-flow: column; grid-auto-columns: minmax(0, 220px); }
.view img { width: 100%; image-rendering: pixelated; border: 1px solid #ccc; background: #eee; }
.view .missing { width: auto; }
.gallery img { width: 180px; border: 1px solid #ccc; }
.wide img { max-width: 100%; }
.wide figcaption { max-width: none; }
.missing { width: 220px; height: 110px; display: flex; align-items: center; justify-content: center;
           border: 1px dashed #b55; color: #a33; font-size: .8em; text-align: center; word-break: break-all;
           padding: 4px; }
.pass { color: #176d2c; font-weight: 600; }
.fail { color: #b0201a; font-weight: 600; }
.note { color: #8a5a00; }
pre { background: #f6f6f6; padding: .8em; overflow-x: auto; font-size: .88em; }
"""

# Marks on <body> whether every image loaded (data-images="ok") or which did not: for a browser check.
LOAD_CHECK = """
window.addEventListener("load", function () {
  var bad = Array.prototype.filter.call(document.images, function (im) { return im.naturalWidth === 0; });
  document.body.setAttribute("data-images", bad.length ? "broken: " +
    bad.map(function (im) { return im.getAttribute("src"); }).join(" ") : "ok");
});
"""


def _html_picture(p: Picture) -> str:
    body = (f'<img src="{html.escape(quote(p.src))}" alt="{html.escape(p.caption)}">' if p.present
            else f'<div class="missing">missing: {html.escape(p.src)}</div>')
    return f"<figure>{body}<figcaption>{html.escape(p.caption)}</figcaption></figure>"


def _html_block(block) -> str:
    e = html.escape
    match block:
        case Heading(text, level):
            return f"<h{level}>{e(text)}</h{level}>"
        case Text(text, tone):
            return f'<p class="{tone}">{e(text)}</p>' if tone else f"<p>{e(text)}</p>"
        case Table(header, rows):
            return html_table(header, rows)
        case Pictures(items, kind):
            return f'<div class="row {kind}">' + "".join(map(_html_picture, items)) + "</div>"
        case Code(lines):
            return "<pre><code>" + e("\n".join(lines)) + "</code></pre>"
    raise TypeError(block)


def to_html(title: str, blocks: list) -> str:
    """``index.html``: one static page, CSS inline, images by relative links, no external resources."""
    return "\n".join(["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
                      f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style>",
                      f"<script>{LOAD_CHECK}</script>", "</head>", "<body>", f"<h1>{html.escape(title)}</h1>",
                      *map(_html_block, blocks), "</body>", "</html>", ""])
