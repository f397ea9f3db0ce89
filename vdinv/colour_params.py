"""The optimiser's colour variables and the colours (linear RGB) they stand for.

Each colour (of a bar, or of a bar's face) has a vector of variables, the last axis of the
variables' array; a :class:`ColorModel` turns them into colours and pulls colour gradients back.

- :data:`RGB`: the variables are the colours themselves; projection clips them to [0, 1].
- :class:`PaletteMix` (gamut mode): the variables are unconstrained logits over a printer palette's
  k primaries, and the colour is ``softmax(logits) @ primaries``: a convex mix of the palette, so
  printable by construction (and in [0, 1] without projection).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


def mix_weights(logits: np.ndarray) -> np.ndarray:
    """The convex weights (..., k) of logits (..., k): softmax over the last axis."""
    e = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def to_colors(logits: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """The colours (..., 3), linear RGB, of logits (..., k) over ``primaries`` (k, 3), linear RGB."""
    return mix_weights(logits) @ primaries


def logits_grad(logits: np.ndarray, primaries: np.ndarray, color_grad: np.ndarray) -> np.ndarray:
    """The gradient w.r.t. logits (..., k) of a loss whose gradient w.r.t. the colours
    ``to_colors(logits, primaries)`` is ``color_grad`` (..., 3): the chain rule through the softmax."""
    w = mix_weights(logits)
    gw = color_grad @ primaries.T
    return w * (gw - np.sum(w * gw, axis=-1, keepdims=True))


class ColorModel(Protocol):
    """How colour variables (..., n) become colours (..., 3), linear RGB."""

    def colors(self, variables: np.ndarray) -> np.ndarray:
        """The colours (linear RGB) of the variables."""

    def grad(self, variables: np.ndarray, color_grad: np.ndarray) -> np.ndarray:
        """The gradient w.r.t. the variables from the gradient w.r.t. their colours."""

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        """The variables of the uniform start, for colours of leading shape ``shape``."""

    def draw(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        """Random variables for colours of leading shape ``shape``."""

    def project(self, variables: np.ndarray) -> np.ndarray:
        """The nearest variables whose colours lie in [0, 1] (the ``clamp`` technique)."""


@dataclass(frozen=True)
class DirectColors:
    """The variables are the colours (linear RGB): uniform start mid grey 0.5, random draws uniform
    in [0, 1] per channel, projection by clipping to [0, 1]."""

    def colors(self, variables: np.ndarray) -> np.ndarray:
        return variables

    def grad(self, variables: np.ndarray, color_grad: np.ndarray) -> np.ndarray:
        return color_grad

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.full(shape + (3,), 0.5)

    def draw(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(0.0, 1.0, shape + (3,))

    def project(self, variables: np.ndarray) -> np.ndarray:
        return np.clip(variables, 0.0, 1.0)


RGB = DirectColors()


@dataclass(frozen=True, eq=False)
class PaletteMix:
    """Gamut mode: the variables are logits over ``primaries`` (k, 3), linear RGB. Uniform start:
    zero logits (equal weights); random draws: mixes uniform over the simplex of weights (logits are
    logs of unit exponential draws, so the weights are Dirichlet(1, ..., 1)); every logit vector is
    valid, so projection leaves them as they are."""

    primaries: np.ndarray

    def colors(self, variables: np.ndarray) -> np.ndarray:
        return to_colors(variables, self.primaries)

    def grad(self, variables: np.ndarray, color_grad: np.ndarray) -> np.ndarray:
        return logits_grad(variables, self.primaries, color_grad)

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.zeros(shape + (len(self.primaries),))

    def draw(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        return np.log(rng.standard_exponential(shape + (len(self.primaries),)))

    def project(self, variables: np.ndarray) -> np.ndarray:
        return variables
