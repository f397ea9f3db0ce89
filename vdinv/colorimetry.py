"""Perceptual scoring: linear RGB (Rec. 709 primaries, D65) to CIELAB and CIEDE2000, with colour-science.

Inputs are linear, not sRGB-encoded: the conversion applies no transfer function
(``apply_cctf_decoding=False``), so linear white gives L* = 100 and linear 0.18 gives L* = 49.5.
"""

from __future__ import annotations

import numpy as np

STAT_KEYS = ("mean", "median", "p95", "max", "frac_over_3")


def linear_rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIELAB (..., 3) of linear sRGB-primaries values (..., 3), D65 white, 2 degree observer."""
    import colour

    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    xyz = colour.RGB_to_XYZ(rgb, colour.RGB_COLOURSPACES["sRGB"], illuminant=d65, apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, d65)


def delta_e_2000(reference_rgb: np.ndarray, test_rgb: np.ndarray) -> np.ndarray:
    """Per-pixel CIEDE2000 between two linear-RGB images (reference first: the formula is not symmetric)."""
    import colour

    return colour.delta_E(linear_rgb_to_lab(reference_rgb), linear_rgb_to_lab(test_rgb), method="CIE 2000")


def overall(view_means: list[float]) -> dict[str, float]:
    """The summary over views of their mean CIEDE2000s: their mean and the worst (largest)."""
    return {"mean_delta_e_2000": float(np.mean(view_means)), "worst_view_mean_delta_e_2000": float(np.max(view_means))}


def statistics(delta_e: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float]:
    """Mean, median, 95th percentile, max and share above 3 of a CIEDE2000 map over ``mask``."""
    values = delta_e[mask] if mask is not None else delta_e.ravel()
    if values.size == 0:
        return {k: float("nan") for k in STAT_KEYS}
    return {"mean": float(values.mean()), "median": float(np.median(values)), "p95": float(np.percentile(values, 95)),
            "max": float(values.max()), "frac_over_3": float((values > 3.0).mean())}
