"""2D design as an optimisation problem: the strip model with an MSE loss against target rays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdinv.errors import InputError
from vdinv.losses import mse
from vdinv.steps import Step
from vdinv.strips import StripScene, render, render_grad


@dataclass(frozen=True)
class StripProblem:
    """Targets (one (m, C) linear-RGB array per camera of ``scene``) for the strip model."""

    scene: StripScene
    targets: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        if len(self.targets) != len(self.scene.cameras):
            raise InputError("targets", f"expected one target per camera ({len(self.scene.cameras)}), got {len(self.targets)}")
        for i, (cam, tgt) in enumerate(zip(self.scene.cameras, self.targets)):
            if np.shape(tgt) != (cam.rays.count, self.scene.channels):
                raise InputError(f"targets[{i}]", f"expected shape {(cam.rays.count, self.scene.channels)}, got {np.shape(tgt)}")

    @property
    def max_height_mm(self) -> float:
        return self.scene.max_height_mm

    def loss(self, heights: np.ndarray, colors: np.ndarray, step: Step) -> float:
        """MSE over all cameras' rays, without gradients."""
        images, _ = render(heights, colors, self.scene, step)
        return mse(images, list(self.targets))[0]

    def loss_grad(self, heights: np.ndarray, colors: np.ndarray, step: Step, *, sample: int = 0
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """MSE over all cameras' rays and its gradients; ``sample`` is unused (each ray is fixed)."""
        images, tape = render(heights, colors, self.scene, step)
        loss, grads = mse(images, list(self.targets))
        gh, gc = render_grad(tape, grads)
        return loss, gh, gc
