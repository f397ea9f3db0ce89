"""Figures shared by reports, comparisons and sweeps (matplotlib on the Agg canvas, no pyplot
state): CIEDE2000 heat maps on one of a few fixed scales ``[0, top]`` (:data:`DELTA_E_SCALES`), the
same for every figure of a report or comparison, so that figures compare across views and runs
whose scale is the same, and the files they are drawn from: CIEDE2000 maps (EXR, one linear float32 channel
``Y``, CIEDE2000 units), PNG previews (sRGB-encoded 8-bit) and object masks."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from vdinv.errors import InputError
from vdinv.io import atomic_write, existing_file

DELTA_E_SCALES = (10.0, 20.0, 40.0)  # tops of the heat maps' colour scales, CIEDE2000 (> 5 reads as another colour)
DELTA_E_CMAP = "inferno"


def read_delta_e(path: Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A one-channel CIEDE2000 map (h, w) float64 from ``path`` (EXR channel ``Y``): finite and
    at least 0 everywhere, and ``shape`` (h, w) pixels where given (its view's)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(existing_file(path))) as f:
            channels = f.channels()
            if "Y" not in channels:
                raise InputError(str(path), f"holds the channels {', '.join(sorted(channels))}, not the one channel "
                                            "Y of a CIEDE2000 map")
            delta_e = np.asarray(channels["Y"].pixels, dtype=np.float64)
    except (RuntimeError, OSError) as err:
        raise InputError(str(path), f"cannot read a one-channel CIEDE2000 map from this EXR ({err})") from None
    if delta_e.size and not (np.isfinite(delta_e).all() and delta_e.min() >= 0.0):
        raise InputError(str(path), "holds values that are no CIEDE2000 (NaN, infinite or negative): the check's "
                                    "files are damaged")
    if shape is not None and delta_e.shape != tuple(shape):
        raise InputError(str(path), f"is {delta_e.shape[-1]} x {delta_e.shape[0]} pixels, and its view's render "
                                    f"{shape[1]} x {shape[0]}: the check's files are damaged")
    return delta_e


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


def delta_e_scale(p95s) -> float:
    """The top of the colour scale for a set of heat maps whose 95th percentiles (CIEDE2000) are
    ``p95s``: the smallest of :data:`DELTA_E_SCALES` at or above the largest, else the largest scale."""
    top = max(p95s, default=0.0)
    return next((s for s in DELTA_E_SCALES if s >= top), DELTA_E_SCALES[-1])


def show_delta_e(ax, delta_e: np.ndarray, title: str, mask: np.ndarray | None = None, top: float = DELTA_E_SCALES[0]):
    """Draw a CIEDE2000 map on ``ax`` on the scale ``[0, top]``, pixels outside ``mask`` (the
    object's, when given) in light grey; returns the image for a colour bar."""
    from matplotlib import colormaps

    cmap = colormaps[DELTA_E_CMAP].with_extremes(bad="lightgrey")
    shown = delta_e if mask is None else np.ma.masked_where(~mask, delta_e)
    image = ax.imshow(shown, cmap=cmap, vmin=0.0, vmax=top, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()
    return image


def colour_bar(fig, image, axes) -> None:
    """One CIEDE2000 colour bar beside ``axes``, open-ended above the top of its scale."""
    fig.colorbar(image, ax=axes, label="CIEDE2000", extend="max", shrink=0.9)


def new_figure(width_in: float, height_in: float):
    """A matplotlib figure on the Agg canvas (no pyplot state), constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_writer(fig) -> Callable[[Path], None]:
    """A function that writes ``fig`` as PNG (100 dpi) to the path it is given (for :mod:`vdinv.io`'s staging)."""
    return lambda tmp: fig.savefig(tmp, dpi=100, format="png")


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` as PNG (100 dpi), atomically."""
    return atomic_write(path, png_writer(fig))


def loss_axis(ax, loss, name: str | None, **labels) -> None:
    """An axis for a loss curve of the loss ``name`` (:data:`vdinv.losses.LOSSES`; None: unnamed):
    its label says what the loss measures (background pixels count too: the de2000 loss is not a
    view's score over its object); a log scale only where the curve spans more than a decade and
    stays positive, with plain tick labels."""
    from matplotlib.ticker import ScalarFormatter

    from vdinv.losses import LOSSES

    values = np.asarray(loss, dtype=float)
    log = values.size > 0 and values.min() > 0 and values.max() > 10 * values.min()
    ax.set(ylabel="loss" if name is None else LOSSES[name].axis_label if name in LOSSES else f"loss ({name})",
           yscale="log" if log else "linear", **labels)
    if log:
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(ScalarFormatter())
