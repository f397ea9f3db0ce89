"""Figures shared by reports, comparisons and sweeps (matplotlib on the Agg canvas, no pyplot
state): CIEDE2000 heat maps on the fixed scale ``[0, DELTA_E_MAX]`` so that figures compare across
views and runs, and the files they are drawn from: CIEDE2000 maps (EXR, one linear float32 channel
``Y``, CIEDE2000 units), PNG previews (sRGB-encoded 8-bit) and object masks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vdinv.errors import InputError
from vdinv.io import atomic_write, existing_file

DELTA_E_MAX = 10.0  # top of the heat maps' colour scale, CIEDE2000 (> 5 reads as another colour)
DELTA_E_CMAP = "inferno"


def read_delta_e(path: Path) -> np.ndarray:
    """A one-channel CIEDE2000 map (h, w) float64 from ``path`` (EXR channel ``Y``)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(existing_file(path))) as f:
            return np.asarray(f.channels()["Y"].pixels, dtype=np.float64)
    except (KeyError, RuntimeError, OSError) as err:
        raise InputError(str(path), f"cannot read a one-channel CIEDE2000 map from this EXR ({err})") from None


def read_png(path: Path) -> np.ndarray:
    """An image preview (h, w, 3) uint8, sRGB-encoded, as saved."""
    from PIL import Image

    try:
        with Image.open(existing_file(path)) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, Image.DecompressionBombError) as err:  # PIL's damaged-file error names no file
        raise InputError(str(path), f"cannot read this PNG ({err})") from None


def read_mask(views: Path, i: int) -> np.ndarray | None:
    """View ``i``'s object pixels (h, w) bool from a check's ``views/view_{i}_mask.png``; None for
    checks written before the mask existed."""
    path = views / f"view_{i}_mask.png"
    return read_png(path)[..., 0] > 127 if path.is_file() else None


def show_delta_e(ax, delta_e: np.ndarray, title: str, mask: np.ndarray | None = None):
    """Draw a CIEDE2000 map on ``ax`` on the fixed scale, pixels outside ``mask`` (the object's, when
    given) in light grey; returns the image for a colour bar."""
    from matplotlib import colormaps

    cmap = colormaps[DELTA_E_CMAP].with_extremes(bad="lightgrey")
    shown = delta_e if mask is None else np.ma.masked_where(~mask, delta_e)
    image = ax.imshow(shown, cmap=cmap, vmin=0.0, vmax=DELTA_E_MAX, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()
    return image


def colour_bar(fig, image, axes) -> None:
    """One CIEDE2000 colour bar beside ``axes``, open-ended above :data:`DELTA_E_MAX`."""
    fig.colorbar(image, ax=axes, label="CIEDE2000", extend="max", shrink=0.9)


def new_figure(width_in: float, height_in: float):
    """A matplotlib figure on the Agg canvas (no pyplot state), constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` as PNG (100 dpi), atomically."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
