"""Image losses with their gradients, selected by name."""

from __future__ import annotations

import numpy as np


def mse(images: list[np.ndarray], targets: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Mean squared error over every ray (pixel) and channel of every camera, and its gradient.

    ``images`` and ``targets``: lists of arrays of equal shapes, linear RGB (or any encoding both
    share). The mean runs over all cameras' rays together, so each ray counts equally.
    """
    count = sum(t.size for t in targets)
    diffs = [img - tgt for img, tgt in zip(images, targets)]
    loss = sum(float(np.vdot(d, d)) for d in diffs) / count
    return loss, [d * (2.0 / count) for d in diffs]
