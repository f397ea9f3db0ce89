"""Printable files of a design: the closed coloured mesh in the formats printers and viewers take.

Heights are snapped to the printer's layers and the plate is the printer's base thickness; a
design the printer cannot make (larger than the build volume, taller than its maximum, bars under
its minimum feature) is refused before anything is written, and every file is written atomically.

Colour encodings, as each format expects: PLY face colours are 8-bit sRGB-encoded; GLB (glTF 2.0)
vertex colours are linear, so the mesh is unwelded (three vertices per triangle) to keep one
colour per face.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vdinv.designs import Design
from vdinv.errors import InputError
from vdinv.io import atomic_write
from vdinv.mesh import BarMesh, build_mesh
from vdinv.printability import check, snap_heights
from vdinv.printers import Printer

FORMATS = ("ply", "glb")


def printable_mesh(design: Design, printer: Printer) -> BarMesh:
    """The mesh the printer gets, or an error naming the first fatal printability finding."""
    fatal = [f for f in check(design, printer) if f.fatal]
    if fatal:
        raise InputError(fatal[0].check, f"{fatal[0].message} (printer {printer.name})")
    base = printer.palette.get("white", (1.0, 1.0, 1.0))
    return build_mesh(snap_heights(design.heights, printer.layer_height_mm), design.render_colors, design.pitch_mm,
                      base_thickness_mm=printer.base_thickness_mm, base_color=base)


def _ply(mesh: BarMesh, path: Path) -> None:
    tm = mesh.trimesh()  # face colours 8-bit sRGB-encoded
    path.write_bytes(tm.export(file_type="ply"))


def _glb(mesh: BarMesh, path: Path) -> None:
    import trimesh

    vertices = mesh.vertices[mesh.faces].reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    linear8 = np.round(np.clip(mesh.face_colors, 0, 1) * 255).astype(np.uint8)
    colours = np.concatenate([np.repeat(linear8, 3, axis=0), np.full((len(vertices), 1), 255, np.uint8)], axis=1)
    tm = trimesh.Trimesh(vertices, faces, vertex_colors=colours, process=False)
    path.write_bytes(tm.export(file_type="glb"))


WRITERS = {"ply": _ply, "glb": _glb}


def export(design: Design, printer: Printer, fmt: str, out: Path) -> Path:
    """Write ``out/design.<fmt>``; returns its path."""
    if fmt not in WRITERS:
        raise InputError("--format", f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    mesh = printable_mesh(design, printer)
    return atomic_write(out / f"design.{fmt}", lambda tmp: WRITERS[fmt](mesh, tmp))
