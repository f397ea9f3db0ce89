"""Image files: linear float32 EXR (OpenEXR) with metadata, and sRGB-encoded 8-bit PNG previews."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vdinv.errors import InputError
from vdinv.io import atomic_write, existing_file


def write_exr(path: str | Path, image: np.ndarray, metadata: dict[str, str | int | float] | None = None) -> Path:
    """Write linear RGB (h, w, 3) or a single channel (h, w) as float32 EXR, ZIP-compressed.

    ``metadata`` becomes string, int or float header attributes (scene, view, spp, variant, seed...).
    """
    import OpenEXR

    data = np.ascontiguousarray(image, dtype=np.float32)
    channels = {"RGB": data} if data.ndim == 3 else {"Y": data}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update({k: v for k, v in (metadata or {}).items()})

    def write(tmp: Path) -> None:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))

    return atomic_write(path, write)


def read_exr(path: str | Path) -> np.ndarray:
    """Linear RGB (h, w, 3) float64 from an EXR (see :func:`read_exr_rgba`)."""
    return read_exr_rgba(path)[0]


def read_exr_rgba(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Linear RGB (h, w, 3) float64 from an EXR with an RGB or RGBA layer, R, G, B channels or a Y
    channel alone (grey), and its alpha (h, w) if it has one (else ``None``). OpenEXR's colours are
    premultiplied by alpha."""
    import OpenEXR

    try:
        with OpenEXR.File(str(existing_file(path))) as f:
            channels = f.channels()
            if "RGB" in channels:
                return np.asarray(channels["RGB"].pixels, dtype=np.float64)[..., :3], None
            if "RGBA" in channels:
                rgba = np.asarray(channels["RGBA"].pixels, dtype=np.float64)
                return rgba[..., :3], rgba[..., 3]
            alpha = np.asarray(channels["A"].pixels, dtype=np.float64) if "A" in channels else None
            if set(channels) in ({"Y"}, {"Y", "A"}):  # luminance alone: a grey image
                return np.repeat(np.asarray(channels["Y"].pixels, dtype=np.float64)[..., None], 3, axis=-1), alpha
            if not {"R", "G", "B"} <= set(channels):
                layered = set(channels) - {"R", "G", "B", "A", "Y"}  # OpenEXR names a layer's channels by the layer
                raise InputError(str(path), f"an EXR needs R, G and B channels (or Y alone, with or without A), and "
                                            f"this one has {', '.join(sorted(channels)) or 'none'}"
                                            + (" (layers or channels of other names are not read: give the colour "
                                               "as the top-level R, G and B)" if layered else ""))
            return np.stack([np.asarray(channels[c].pixels, dtype=np.float64) for c in "RGB"], -1), alpha
    except (KeyError, RuntimeError, OSError) as err:
        raise InputError(str(path), f"cannot read RGB from this EXR ({err})") from None


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] to 8-bit sRGB-encoded values (colour-science's sRGB transfer function)."""
    import colour

    encoded = colour.cctf_encoding(np.clip(linear, 0.0, 1.0), function="sRGB")
    return np.round(np.clip(encoded, 0.0, 1.0) * 255.0).astype(np.uint8)


def write_png(path: str | Path, linear: np.ndarray) -> Path:
    """A preview PNG of linear RGB (h, w, 3), sRGB-encoded."""
    from PIL import Image

    pixels = to_srgb8(linear)
    return atomic_write(path, lambda tmp: Image.fromarray(pixels).save(tmp, format="PNG"))


def write_view(stem: str | Path, linear: np.ndarray, metadata: dict | None = None) -> None:
    """``stem.exr`` (linear float32) and ``stem.png`` (sRGB preview)."""
    stem = Path(stem)
    write_exr(stem.with_suffix(".exr"), linear, metadata)
    write_png(stem.with_suffix(".png"), linear)
