"""Draw the two target images of scenes/two-images.toml (nothing downloaded).

    python scenes/images/generate.py

Writes ``sun.png`` (a yellow disc with rays on sky blue) and ``waves.png`` (teal and white waves),
128 x 128, sRGB-encoded.
"""

from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).parent
N = 128


def sun() -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N] + 0.5 - N / 2
    r, angle = np.hypot(x, y), np.arctan2(y, x)
    img = np.empty((N, N, 3))
    img[:] = (0.45, 0.70, 0.95)
    rays = (np.cos(12 * angle) > 0.3) & (r < 0.45 * N)
    img[rays] = (1.0, 0.85, 0.35)
    img[r < 0.25 * N] = (1.0, 0.80, 0.10)
    return img


def waves() -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N] + 0.5
    crest = np.sin(2 * np.pi * x / 48.0) * 8.0
    band = (np.floor((y + crest) / 21.0) % 2).astype(bool)
    img = np.where(band[..., None], (0.95, 0.97, 0.97), (0.05, 0.55, 0.55))
    return img


if __name__ == "__main__":
    for name, img in (("sun", sun()), ("waves", waves())):
        Image.fromarray(np.round(img * 255).astype(np.uint8)).save(HERE / f"{name}.png")
