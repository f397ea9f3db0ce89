"""Can this printer make this design? Layer snapping, height, build volume, feature size, gamut.

Pure functions on a :class:`vdinv.designs.Design` and a :class:`vdinv.printers.Printer`; the
``vdinv printability`` command prints the findings and exits 1 when any is fatal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdinv.colorimetry import statistics
from vdinv.designs import Design
from vdinv.errors import check_number
from vdinv.gamut import distance_to_gamut
from vdinv.printers import Printer


EDGE_SHIFT_WARN = 0.1  # edges that move by more than this share of the bar pitch deserve a look
# (a height that moves by that much moves a shadow line across the bars by about as much at 45 degrees)
FIT_TOLERANCE_MM = 1e-6  # sizes within this of the build volume fit: 875 bars of 0.56 mm are 490 mm, not 490 + 6e-14
HEIGHT_RESOLUTION_MM = 1e-4  # a printer without layers: bars closer than float32 resolves (3MF, PLY and GLB
# store float32) would give walls of zero area; 0.1 micron steps stay distinct in float32 up to 500 mm (3e-5 mm there)
GAMUT_WARN_DELTA_E = 3.0  # a design colour farther than this from the printer's gamut is visibly lost


@dataclass(frozen=True)
class Finding:
    """One result: which check, what was found, whether it makes the design unprintable
    (``fatal``), and whether it prints but visibly differs from the design (``warn``)."""

    check: str
    message: str
    fatal: bool
    warn: bool = False

    @property
    def label(self) -> str:
        """``PROBLEM``, ``warn`` or ``ok``, as the command and the report show it."""
        return "PROBLEM" if self.fatal else "warn" if self.warn else "ok"


def snap_heights(heights: np.ndarray, layer_mm: float, max_mm: float = np.inf) -> np.ndarray:
    """Heights (mm) rounded to whole layers, or for a printer without layers to
    :data:`HEIGHT_RESOLUTION_MM`; a height within ``max_mm`` stays within it, rounded down to the
    last whole layer below ``max_mm`` if need be."""
    step = layer_mm if layer_mm > 0 else HEIGHT_RESOLUTION_MM
    snapped = np.round(heights / step) * step
    top = np.floor(max_mm / step + 1e-9) * step
    return np.where(heights <= max_mm, np.minimum(snapped, top), snapped)


def printed_heights(heights: np.ndarray, printer: Printer, max_mm: float | None = None) -> np.ndarray:
    """The heights (mm) ``printer`` prints: :func:`snap_heights` to its layers and within its
    maximum height, and within ``max_mm`` (mm) too when given."""
    top = printer.max_height_mm if max_mm is None else min(max_mm, printer.max_height_mm)
    return snap_heights(heights, printer.layer_height_mm, top)


def widest_border_mm(design: Design, printer: Printer) -> float:
    """The widest frame (mm) around the grid with which the print still fits the build volume,
    turned either way on the plate; negative when not even the grid alone fits (the frame never
    changes the height, which is checked on its own)."""
    ny, nx = design.heights.shape
    grid = np.array([nx, ny]) * design.pitch_mm
    x, y = printer.build_volume_mm[:2]
    widest = float(max(min(x - grid[0], y - grid[1]), min(x - grid[1], y - grid[0])) / 2)
    return 0.0 if abs(widest) < FIT_TOLERANCE_MM else widest


def check(design: Design, printer: Printer, *, border_mm: float = 0.0, gamut: bool = True) -> list[Finding]:
    """Every check, in a fixed order; ``border_mm`` is the width of a frame around the grid (mm).
    ``gamut=False`` leaves out the gamut finding, which is never fatal and the slowest (the export's
    refusal needs only the fatal ones)."""
    border_mm = check_number("border_mm", border_mm, 0.0)
    ny, nx = design.heights.shape
    p = design.pitch_mm
    snapped = printed_heights(design.heights, printer)  # what the printer makes, and the mesh holds
    size = np.array([nx * p + 2 * border_mm, ny * p + 2 * border_mm, snapped.max() + printer.base_thickness_mm])
    volume = np.asarray(printer.build_volume_mm)
    room = volume + FIT_TOLERANCE_MM
    fits = bool(np.all(size <= room) or np.all(size[[1, 0, 2]] <= room))
    widest = widest_border_mm(design, printer)
    frame = ("" if border_mm == 0 or fits or widest < 0 or size[2] > volume[2]
             else f"; a frame fits up to {widest:.2f} mm wide")
    too_tall = design.heights.max() > printer.max_height_mm  # first: a bar too tall is also a print too tall
    findings = [Finding("height", f"tallest bar {design.heights.max():.3f} mm, printer maximum "
                        f"{printer.max_height_mm:g} mm", bool(too_tall))]
    findings.append(Finding("build volume", f"{size[0]:.3f} x {size[1]:.3f} x {size[2]:.3f} mm in "  # to the micron
                            f"{volume[0]:g} x {volume[1]:g} x {volume[2]:g} mm: {'fits' if fits else 'does not fit'}"
                            + frame, not fits))
    narrow = p < printer.min_feature_mm
    findings.append(Finding("feature size", f"bar pitch {p:g} mm, minimum feature {printer.min_feature_mm:g} mm",
                            bool(narrow)))
    if border_mm > 0:
        findings.append(Finding("border", f"frame {border_mm:g} mm wide, minimum feature {printer.min_feature_mm:g} mm"
                                + (f": give 0 (no frame) or {printer.min_feature_mm:g} to {widest:.2f} mm"
                                   if border_mm < printer.min_feature_mm and widest >= printer.min_feature_mm else ""),
                                bool(border_mm < printer.min_feature_mm)))
    if printer.xy_addressability_mm > 0:
        voxels = p / printer.xy_addressability_mm
        whole = abs(voxels - round(voxels)) < 1e-6
        shift = 0.0 if whole else printer.xy_addressability_mm / 2
        visible = shift > EDGE_SHIFT_WARN * p
        findings.append(Finding("addressability", f"a bar is {voxels:.2f} printer pixels wide"
                                + ("" if whole else f"; edges move by up to {shift:.4f} mm"
                                   + (f", {100 * shift / p:.0f}% of a bar" if visible else "")), False, visible))
    moved = float(np.abs(snapped - design.heights).max())
    vanished = int(np.count_nonzero((design.heights > 0) & (snapped == 0)))
    visible = moved > EDGE_SHIFT_WARN * p
    layers = (f"{printer.layer_height_mm:g} mm layers" if printer.layer_height_mm > 0
              else f"{HEIGHT_RESOLUTION_MM * 1e3:g} micron steps (no layers)")
    findings.append(Finding("layers", f"heights snap to {layers}, moving by up to "
                            f"{moved:.4f} mm" + (f", {100 * moved / p:.0f}% of a bar" if visible else "")
                            + (f"; {vanished} bar{'s' * (vanished != 1)} lower than half a layer vanish"
                               if vanished else ""), False, visible or vanished > 0))
    if not gamut:
        return findings
    s = statistics(distance_to_gamut(design.render_colors.reshape(-1, 3), printer.primaries))
    findings.append(Finding("gamut", f"CIEDE2000 to the nearest printable colour: mean {s['mean']:.2f}, "
                            f"max {s['max']:.2f}, {100 * s['frac_over_3']:.0f}% above {GAMUT_WARN_DELTA_E:g}", False,
                            s["max"] > GAMUT_WARN_DELTA_E))
    return findings
